"""``rumpl train-one-view``: fit the one-view refiner of a trained lifter (minutes on a CPU).

A joint that only one camera sees lies near that camera's ray; the views leave its depth
along the ray open. The refiner (docs/model.md, "One-view refiner") reads the whole person's
estimate and moves each such joint along its ray. Everything before it stays frozen; the
checkpoint's uncertainty head is dropped, so refit it on the output with
``rumpl train-uncertainty``. Writes OUT/best.pt and OUT/one_view.json (the one-view joints'
error on validation subjects before and after, by view count).
"""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from rumpl_ros.training.one_view import OneViewFit

    from .fit_options import add_fit_options

    d = OneViewFit()
    p = sub.add_parser("train-one-view", help="fit the one-view refiner of a trained lifter",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="training checkpoint (best.pt of rumpl train, train-prior or train-uncertainty)")
    p.add_argument("--out", default="runs/one_view", help="output folder (best.pt, one_view.json)")
    p.add_argument("--config", default=None,
                   help="training YAML whose pose pools / augmentation / 2D errors to draw from "
                        "(default: the checkpoint's own training config)")
    add_fit_options(p, d, "hidden width of the refiner's two layers")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.model.errors import ModelFileError
    from rumpl_ros.training.one_view import OneViewFit, fit_one_view
    from rumpl_ros.training.train import load_train_config

    from .fit_options import fit_options

    try:
        cfg = OneViewFit(**fit_options(args))
        data_cfg = load_train_config(args.config) if args.config else None
        best = fit_one_view(args.checkpoint, args.out, cfg, data_config=data_cfg)
    except (ValueError, ModelFileError) as exc:
        print(f"rumpl train-one-view: {exc}")
        return 2
    print(f"checkpoint with one-view refiner: {best}")
    print(f"validation before/after: {best.parent / 'one_view.json'}")
    return 0
