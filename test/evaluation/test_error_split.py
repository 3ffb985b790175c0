"""The translation / shape split of the pose error (evaluation.metrics.translation_shape_mm)."""

from __future__ import annotations

import numpy as np

from rumpl_ros.evaluation.metrics import summarize, translation_shape_mm
from rumpl_ros.skeleton import KPSTAR_INDICES


def _poses(rng: np.random.Generator, n: int = 50) -> np.ndarray:
    return rng.normal(0.0, 0.3, size=(n, 17, 3)) + np.array([1.0, 2.0, 0.9])


def test_a_rigid_offset_is_all_translation() -> None:
    gt = _poses(np.random.default_rng(0))
    pred = gt + np.array([0.03, -0.04, 0.0])  # 50 mm
    translation, shape = translation_shape_mm(pred, gt)
    assert abs(translation - 50.0) < 1e-9
    assert shape < 1e-9


def test_zero_mean_deformation_is_all_shape() -> None:
    gt = _poses(np.random.default_rng(1))
    noise = np.random.default_rng(2).normal(0.0, 0.02, size=gt.shape)
    noise -= noise.mean(axis=1, keepdims=True)  # no net offset per person
    translation, shape = translation_shape_mm(gt + noise, gt)
    assert translation < 1e-9
    assert abs(shape - np.linalg.norm(noise, axis=-1).mean() * 1000.0) < 1e-9


def test_invalid_joints_and_sparse_persons_are_skipped() -> None:
    gt = _poses(np.random.default_rng(3), n=3)
    pred = gt + 0.01
    pred[0, 0] = np.nan  # a NaN joint does not count
    pred[1, 2:] = np.nan  # person 1 keeps 2 joints (< min_joints): skipped
    mask = np.ones(gt.shape[:2], dtype=bool)
    mask[2, 5] = False
    pred[2, 5] += 10.0  # masked out, so its huge error must not show
    translation, shape = translation_shape_mm(pred, gt, mask)
    assert abs(translation - np.sqrt(3) * 10.0) < 1e-6
    assert shape < 1e-6
    assert np.isnan(translation_shape_mm(np.full_like(gt, np.nan), gt)[0])


def test_summarize_reports_the_split_on_kpstar() -> None:
    gt = _poses(np.random.default_rng(4))
    pred = gt.copy()
    pred[:, list(KPSTAR_INDICES)] += np.array([0.0, 0.0, 0.1])
    pred[:, 0] += 5.0  # nose: not a KP* joint, must not change the split
    out = summarize(pred, gt)
    assert abs(out["translation_kpstar_mm"] - 100.0) < 1e-6
    assert out["shape_kpstar_mm"] < 1e-6
