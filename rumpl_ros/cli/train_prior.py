"""``rumpl train-prior``: fit the pose-prior refiner of a trained lifter (minutes on a CPU).

The transformer of CHECKPOINT stays frozen; its outputs on freshly drawn synthetic persons
(the checkpoint's own training data settings, or --config) are recorded once, and a
whole-body MLP learns what it leaves on the triangulated joints. Writes OUT/best.pt
(export it with ``rumpl export``) and OUT/prior.json (validation before and after).

With --init-refiner, the fit starts from an earlier fit's refiner instead of a fresh one
(a warm start: more steps on fresh persons, without redoing the earlier ones).

With --refiner-from, nothing is fitted: the refiner of that checkpoint (fitted with
--zero-tri-head, so it never depended on its transformer) is put on CHECKPOINT's
transformer as it is, and the triangulated joints are exactly that model's (the fit
options are then ignored; --max-correction, if given, replaces the donor's bound).
"""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from rumpl_ros.training.prior import PriorTrainConfig

    from .fit_options import add_fit_options

    d = PriorTrainConfig()
    p = sub.add_parser("train-prior", help="fit the pose-prior refiner of a trained lifter", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="training checkpoint (best.pt or last.pt of rumpl train)")
    p.add_argument("--out", default="runs/prior", help="output folder (best.pt, prior.json)")
    p.add_argument("--config", default=None,
                   help="training YAML whose pose pools / augmentation / 2D errors to draw from "
                        "(default: the checkpoint's own training config)")
    add_fit_options(p, d, "hidden width of the refiner MLP")
    p.add_argument("--max-correction", type=float, default=None,
                   help=f"bound of one joint's correction in metres, applied when the model runs (0: none; "
                        f"default {d.max_correction_m:g}; with --refiner-from: the donor's)")
    p.add_argument("--geometry", action="store_true",
                   help="the refiner also reads each triangulated joint's uncertainty shape and ray offset")
    p.add_argument("--yaw", action="store_true",
                   help="the refiner works in the person's horizontal frame (facing +x), not the world axes")
    p.add_argument("--zero-tri-head", action="store_true",
                   help="the transformer leaves triangulated joints at the triangulation; only the refiner moves them")
    p.add_argument("--no-face", action="store_true",
                   help="the refiner leaves the face keypoints (nose, eyes, ears) alone: the synthetic face is a "
                        "rigid offset model, not a detector's")
    p.add_argument("--init-refiner", default=None, metavar="CKPT",
                   help="warm start: begin the fit from this checkpoint's refiner (fitted with --zero-tri-head, "
                        "same --width / --geometry / --yaw); give a new --seed for fresh persons")
    p.add_argument("--refiner-from", default=None, metavar="CKPT",
                   help="graft this checkpoint's refiner (fitted with --zero-tri-head) instead of fitting one")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.model.errors import ModelFileError
    from rumpl_ros.training.prior import PriorTrainConfig, graft_prior, train_prior
    from rumpl_ros.training.train import load_train_config

    from .fit_options import fit_options

    bound = PriorTrainConfig().max_correction_m if args.max_correction is None else args.max_correction
    try:
        cfg = PriorTrainConfig(**fit_options(args), max_correction_m=bound, geometry=args.geometry, yaw=args.yaw,
                               zero_tri_head=args.zero_tri_head, face_corrections=not args.no_face,
                               init_refiner=args.init_refiner)
        data_cfg = load_train_config(args.config) if args.config else None
        if args.refiner_from:
            best = graft_prior(args.checkpoint, args.refiner_from, args.out, data_config=data_cfg, threads=args.threads,
                               max_correction_m=args.max_correction)
        else:
            best = train_prior(args.checkpoint, args.out, cfg, data_config=data_cfg)
    except (ValueError, ModelFileError) as exc:
        print(f"rumpl train-prior: {exc}")
        return 2
    print(f"checkpoint with refiner: {best}")
    print(f"validation before/after: {best.parent / 'prior.json'}")
    return 0
