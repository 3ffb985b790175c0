"""``rumpl eval-model``'s calibration: per view count, the lifter's error against its predicted covariance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from uncertainty_helpers import export_uncertainty_model

from rumpl_ros.bag.synthetic import builtin_motion
from rumpl_ros.evaluation.calibration import CHI3_EXPECTED
from rumpl_ros.evaluation.synthetic import (
    evaluate_synthetic,
    format_calibration_table,
    format_table,
    plot_calibration,
)
from rumpl_ros.model.runtime import Lifter


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    return np.asarray(builtin_motion(90).joints_world_m, dtype=np.float64)


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Lifter]:
    root = tmp_path_factory.mktemp("models")
    return {"head": Lifter(export_uncertainty_model(root / "head.ts")),
            "plain": Lifter(export_uncertainty_model(root / "plain.ts", uncertainty_width=0))}


def test_calibration_per_view_count(models: dict[str, Lifter], poses: np.ndarray, tmp_path: Path) -> None:
    lifter = models["head"]
    assert lifter.has_uncertainty
    results = evaluate_synthetic(lifter, poses, views=(2, 3), samples=48, seed=1)
    for v in (2, 3):
        cal = results[v]["calibration"]
        # every joint the lifter returns has a usable covariance
        returned = results[v]["lifter"]["coverage"] / 100 * 48 * 17
        assert cal["count"] == pytest.approx(returned, abs=0.5) and cal["bad_covariance"] == 0
        for key in ("within_1sigma", "within_2sigma", "axis_within_1sigma", "axis_within_2sigma",
                    "mean_d2_over_3", "median_sigma_mm"):
            assert np.isfinite(cal[key]), key
        assert 0 <= cal["within_1sigma"] <= cal["within_2sigma"] <= 100
        assert cal["expected_1sigma"] == pytest.approx(CHI3_EXPECTED["within_1sigma"])
        assert 1.0 < cal["median_sigma_mm"] < 1000.0  # an untrained head: centimetres, not metres or microns
        rel = cal["reliability"]
        assert np.all(np.diff(rel["observed"]) >= 0) and len(rel["k"]) == len(rel["expected"])
    table = format_calibration_table(results)
    assert table.count("\n") == 3 and "| 2 |" in table and "| 3 |" in table
    assert "calibration" not in format_table(results)  # the accuracy table is unchanged
    png = tmp_path / "calibration.png"
    assert plot_calibration(results, str(png)) and png.read_bytes()[:4] == b"\x89PNG"


def test_no_calibration_without_an_uncertainty_head(models: dict[str, Lifter], poses: np.ndarray,
                                                    tmp_path: Path) -> None:
    lifter = models["plain"]
    assert not lifter.has_uncertainty
    results = evaluate_synthetic(lifter, poses, views=(2,), samples=16, seed=1)
    assert "calibration" not in results[2] and np.isfinite(results[2]["lifter"]["mpjpe_mm"])
    assert format_calibration_table(results) == ""
    assert not plot_calibration(results, str(tmp_path / "c.png")) and not (tmp_path / "c.png").exists()
