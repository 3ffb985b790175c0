"""Metrics: hand-checked MPJPE, PCK, PA alignment, masks and coverage."""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.evaluation import mpjpe_mm, pa_align, pck, summarize


def _pose(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, 0.3, (2, 17, 3))


def test_mpjpe_and_pck_on_a_known_offset() -> None:
    gt = _pose()
    pred = gt + np.array([0.03, 0.04, 0.0])  # 50 mm everywhere
    assert mpjpe_mm(pred, gt) == pytest.approx(50.0)
    assert pck(pred, gt, 0.051) == 100.0
    assert pck(pred, gt, 0.049) == 0.0


def test_masked_and_nan_joints_do_not_count() -> None:
    gt = _pose(1)
    pred = gt.copy()
    pred[0, 3] += 10.0
    mask = np.ones((2, 17), bool)
    mask[0, 3] = False
    assert mpjpe_mm(pred, gt, mask) == pytest.approx(0.0)
    pred[0, 3] = np.nan
    assert mpjpe_mm(pred, gt) == pytest.approx(0.0)
    s = summarize(pred, gt)
    assert s["coverage"] == pytest.approx(100 * 33 / 34)
    assert s["pck150_all"] == pytest.approx(100 * 33 / 34)
    assert s["pck150"] == 100.0


def test_procrustes_removes_rotation_scale_translation() -> None:
    gt = _pose(2)
    a = 0.7
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    pred = 1.3 * gt @ R.T + np.array([1.0, -2.0, 0.5])
    assert mpjpe_mm(pred, gt) > 100
    np.testing.assert_allclose(pa_align(pred, gt), gt, atol=1e-9)


def test_shape_mismatch_is_an_error() -> None:
    with pytest.raises(ValueError, match="must both be"):
        mpjpe_mm(np.zeros((1, 17, 3)), np.zeros((1, 16, 3)))
