"""``rumpl eval-model --noise-model``: synthetic test data with the MHP error bank instead of the hand-made model."""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros import resources
from rumpl_ros.cli.main import main
from rumpl_ros.datasets import shared_data_dir


def test_view_shift_needs_the_bank(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit, match="--view-shift needs --noise-model bank"):
        main(["eval-model", "--view-shift", "0.01", "--out", str(tmp_path)])
    assert not (tmp_path / "results.json").exists()


def test_bank_test_data_is_softer_than_the_hand_made_model() -> None:
    """The bank without its per-view shift has about 0.6x the hand-made median error but a heavier
    tail (docs/mhp.md), so the 2-view robust triangulation of the same poses and rigs must come out
    better (measured 0.91x); with the calibrated shift added back it must be worse than without."""
    root = shared_data_dir()
    if root is None or not (root / "cmu_mocap").is_dir():
        pytest.skip("CMU mocap data not found (set RUMPL_SHARED_DATA to the shared data folder)")
    from rumpl_ros.evaluation.synthetic import evaluate_synthetic
    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.synth import motion
    from rumpl_ros.synth.error_bank import BankErrorModel, BankSamplerConfig, default_bank_path

    lifter = Lifter(resources.default_model_path())
    motions = motion.load_cmu_corpus(root / "cmu_mocap", subjects=motion.split_subjects().test, target_fps=10)
    poses = np.concatenate([m.joints_world_m for m in motions])

    def tri_kpstar(noise_cfg) -> float:
        res = evaluate_synthetic(lifter, poses, views=(2,), samples=300, seed=5, noise_cfg=noise_cfg)
        return res[2]["triangulation"]["mpjpe_kpstar_mm"]

    handmade = tri_kpstar(None)
    bank = tri_kpstar(BankErrorModel(default_bank_path(), BankSamplerConfig()))
    shifted = tri_kpstar(BankErrorModel(default_bank_path(), BankSamplerConfig(view_shift=0.0109)))
    assert bank < 0.95 * handmade, (bank, handmade)
    assert shifted > bank * 1.1, (shifted, bank)
