"""``rumpl train``: train a lifter on synthetic 2D-3D pairs (CPU; resumable)."""

from __future__ import annotations

import argparse

from rumpl_ros import resources

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a lifter on synthetic data", description=__doc__)
    p.add_argument("--config", default=None, help="training YAML (default: the shipped config/train_default.yaml)")
    p.add_argument("--out", default="runs/default", help="output folder: checkpoints, history, learning curve")
    p.add_argument("--steps", type=int, default=None, help="override the number of optimiser steps")
    p.add_argument("--batch-size", type=int, default=None, help="override the batch size")
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--seed", type=int, default=None, help="override the seed")
    p.add_argument("--no-resume", action="store_true", help="start fresh even if OUT/last.pt exists")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="wall-clock budget: validate, checkpoint and stop when it runs out (resume continues)")
    p.add_argument("--device", default=None, help="torch device of the network: cpu, cuda or auto")
    p.add_argument("--data-workers", type=int, default=None, help="override the batch-generating processes")
    p.add_argument("--export-poses", metavar="FILE", default=None,
                   help="only write the config's training/validation pose pools to FILE (.npz) and exit; "
                        "a config's poses_file then trains without the CMU data (e.g. on a rented GPU)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.training.train import load_train_config, train

    config = args.config or resources.config_path("train_default.yaml")
    cfg = load_train_config(config, steps=args.steps, batch_size=args.batch_size, threads=args.threads,
                            seed=args.seed, device=args.device, data_workers=args.data_workers,
                            max_minutes=args.max_minutes)
    if args.export_poses:
        from rumpl_ros.training.train import export_pose_pools

        n_train, n_val = export_pose_pools(cfg, args.export_poses)
        print(f"wrote {args.export_poses}: {n_train} training and {n_val} validation poses")
        return 0
    best = train(cfg, args.out, resume=not args.no_resume)
    print(f"best checkpoint: {best}")
    print(f"learning curve: {best.parent / 'learning_curve.png'}")
    return 0
