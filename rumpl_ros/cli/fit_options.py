"""The options every ``rumpl train-*`` command that fits one part of a trained lifter shares.

``train-prior``, ``train-one-view`` and ``train-uncertainty`` fit on a fixed set of synthetic
persons (``training.train.SampledFit``); their sampling and optimiser options are added here, with
the command's own defaults, and read back as that settings class's keyword arguments.
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_fit_options", "fit_options"]

#: Option destinations that are ``SampledFit`` fields of the same name.
_FIELDS = ("width", "samples", "steps", "batch_size", "lr", "seed", "threads")


def add_fit_options(p: argparse.ArgumentParser, defaults: Any, width_help: str) -> None:
    """``--width --samples --steps --batch-size --lr --seed --threads`` (and ``--truncation-prob`` where the
    settings have it) with the defaults of ``defaults`` (a ``SampledFit``)."""
    p.add_argument("--width", type=int, default=defaults.width, help=width_help)
    p.add_argument("--samples", type=int, default=defaults.samples, help="synthetic persons drawn for the fit")
    p.add_argument("--steps", type=int, default=defaults.steps, help="optimiser steps")
    p.add_argument("--batch-size", type=int, default=defaults.batch_size, help="persons per step")
    p.add_argument("--lr", type=float, default=defaults.lr, help="peak learning rate (cosine decay)")
    p.add_argument("--seed", type=int, default=defaults.seed, help="seed of the samples and the fit")
    if hasattr(defaults, "truncation_prob"):
        p.add_argument("--truncation-prob", type=float, default=defaults.truncation_prob,
                       help="per view, share of persons an image border cuts in the fitting data (people walking "
                            "into or out of a view), 0-1")
    p.add_argument("--threads", type=int, default=defaults.threads,
                   help="torch threads (use 1 on a shared 2-core machine)")


def fit_options(args: argparse.Namespace) -> dict[str, Any]:
    """The options of ``add_fit_options`` as keyword arguments of the settings class."""
    out = {name: getattr(args, name) for name in _FIELDS}
    if hasattr(args, "truncation_prob"):
        out["truncation_prob"] = args.truncation_prob
    return out
