"""``rumpl train-uncertainty``: fit the per-joint uncertainty head of a trained lifter (minutes on a CPU).

The rest of CHECKPOINT's network stays frozen. On freshly drawn synthetic persons (the
checkpoint's own training data settings, or --config; rigs of 1-5 views) the head learns,
per joint, the covariance of the triangulated start from its ray geometry, the covariance of
the network's own estimate, and how to fuse the two (docs/model.md, "Uncertainty"). Writes
OUT/best.pt (export it with ``rumpl export``) and OUT/uncertainty.json (the loss terms on
validation subjects before and after the fit).

With --geometry-only the head's inputs are ignored: only one set of sigmas per joint is
fitted, so the uncertainties come from the ray geometry and the view confidences alone (the
baseline the learned head is measured against).
"""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from rumpl_ros.training.uncertainty import UncertaintyFit

    from .fit_options import add_fit_options

    d = UncertaintyFit()
    p = sub.add_parser("train-uncertainty", help="fit the per-joint uncertainty head of a trained lifter",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="training checkpoint (best.pt of rumpl train or rumpl train-prior)")
    p.add_argument("--out", default="runs/uncertainty", help="output folder (best.pt, uncertainty.json)")
    p.add_argument("--config", default=None,
                   help="training YAML whose pose pools / augmentation / 2D errors to draw from "
                        "(default: the checkpoint's own training config)")
    add_fit_options(p, d, "hidden width of the head's MLP")
    p.add_argument("--nll-weight", type=float, default=d.nll_weight,
                   help="weight of the likelihood terms against the fused error (cm)")
    p.add_argument("--geometry-only", action="store_true",
                   help="fit per-joint constants only: uncertainty from the ray geometry and confidences alone")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.model.errors import ModelFileError
    from rumpl_ros.training.train import load_train_config
    from rumpl_ros.training.uncertainty import UncertaintyFit, fit_uncertainty

    from .fit_options import fit_options

    try:
        cfg = UncertaintyFit(**fit_options(args), nll_weight=args.nll_weight, geometry_only=args.geometry_only)
        data_cfg = load_train_config(args.config) if args.config else None
        best = fit_uncertainty(args.checkpoint, args.out, cfg, data_config=data_cfg)
    except (ValueError, ModelFileError) as exc:
        print(f"rumpl train-uncertainty: {exc}")
        return 2
    print(f"checkpoint with uncertainty head: {best}")
    print(f"validation before/after: {best.parent / 'uncertainty.json'}")
    return 0
