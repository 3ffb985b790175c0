"""The ``rumpl train-*`` commands that fit one part of a lifter share their sampling and optimiser options."""

from __future__ import annotations

import pytest

from rumpl_ros.cli.fit_options import fit_options
from rumpl_ros.cli.main import build_parser
from rumpl_ros.training.one_view import OneViewFit
from rumpl_ros.training.prior import PriorTrainConfig
from rumpl_ros.training.uncertainty import UncertaintyFit

COMMON = ["--width", "24", "--samples", "300", "--steps", "7", "--batch-size", "16", "--lr", "0.01", "--seed", "3",
          "--threads", "1"]


@pytest.mark.parametrize(("command", "settings", "truncation"), [
    ("train-prior", PriorTrainConfig, False),
    ("train-one-view", OneViewFit, True),
    ("train-uncertainty", UncertaintyFit, True),
])
def test_common_options_reach_the_settings(command: str, settings: type, truncation: bool) -> None:
    parser = build_parser()
    defaults = fit_options(parser.parse_args([command, "ckpt.pt"]))
    assert defaults == {k: v for k, v in vars(settings()).items() if k in defaults}  # the settings' own defaults
    extra = ["--truncation-prob", "0.3"] if truncation else []
    cfg = settings(**fit_options(parser.parse_args([command, "ckpt.pt", *COMMON, *extra])))
    assert (cfg.width, cfg.samples, cfg.steps, cfg.batch_size, cfg.lr, cfg.seed, cfg.threads) == (
        24, 300, 7, 16, 0.01, 3, 1)
    assert (cfg.truncation_prob == 0.3) if truncation else not hasattr(cfg, "truncation_prob")


def test_a_prior_fit_needs_two_views_the_others_one() -> None:
    with pytest.raises(ValueError, match="counts >= 2"):
        PriorTrainConfig(views=(1, 2), view_weights=(1.0, 1.0))
    assert OneViewFit(views=(1,), view_weights=(1.0,)).views == (1,)
    with pytest.raises(ValueError, match="must be positive"):
        UncertaintyFit(steps=0)
