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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.model.train import load_train_config, train

    config = args.config or resources.config_path("train_default.yaml")
    cfg = load_train_config(config, steps=args.steps, batch_size=args.batch_size, threads=args.threads,
                            seed=args.seed)
    best = train(cfg, args.out, resume=not args.no_resume)
    print(f"best checkpoint: {best}")
    print(f"learning curve: {best.parent / 'learning_curve.png'}")
    return 0
