"""Calibration maths: Gaussian samples with their own covariance are calibrated, mis-scaled ones are not."""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.evaluation.calibration import (
    AXIS_EXPECTED,
    CHI3_EXPECTED,
    calibration_by_group,
    calibration_summary,
    chi3_cdf,
    format_calibration,
    is_calibrated,
    mahalanobis,
    plot_reliability,
)


def _covariances(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random anisotropic SPD covariances, sigmas between 5 mm and 80 mm, random orientations."""
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    sig = rng.uniform(0.005, 0.08, (n, 3))
    return np.einsum("nij,nj,nkj->nik", q, sig**2, q)


def _gaussian_errors(rng: np.random.Generator, cov: np.ndarray) -> np.ndarray:
    chol = np.linalg.cholesky(cov)
    return np.einsum("nij,nj->ni", chol, rng.normal(size=cov.shape[:-1]))


def test_gaussian_fractions_are_the_chi_distribution_values() -> None:
    assert CHI3_EXPECTED["within_1sigma"] == pytest.approx(19.87, abs=0.01)
    assert CHI3_EXPECTED["within_2sigma"] == pytest.approx(73.85, abs=0.01)
    assert AXIS_EXPECTED["axis_within_1sigma"] == pytest.approx(68.27, abs=0.01)
    assert AXIS_EXPECTED["axis_within_2sigma"] == pytest.approx(95.45, abs=0.01)
    # against a Monte Carlo of the norm of a 3D standard normal
    d = np.linalg.norm(np.random.default_rng(5).normal(size=(200_000, 3)), axis=-1)
    for k in (0.5, 1.0, 1.5, 2.0, 3.0):
        assert float(chi3_cdf(k)) == pytest.approx(float((d <= k).mean()), abs=0.004)


def test_samples_from_their_own_gaussian_are_calibrated() -> None:
    rng = np.random.default_rng(0)
    n = 4000
    cov = _covariances(rng, n * 17).reshape(n, 17, 3, 3)
    truth = rng.normal(0, 0.5, (n, 17, 3))
    pred = truth + _gaussian_errors(rng, cov.reshape(-1, 3, 3)).reshape(n, 17, 3)
    s = calibration_summary(pred, truth, cov)
    assert s["count"] == n * 17 and s["bad_covariance"] == 0
    assert s["within_1sigma"] == pytest.approx(19.87, abs=1.0)
    assert s["within_2sigma"] == pytest.approx(73.85, abs=1.0)
    assert s["axis_within_1sigma"] == pytest.approx(68.27, abs=1.0)
    assert s["axis_within_2sigma"] == pytest.approx(95.45, abs=0.6)
    assert s["mean_d2_over_3"] == pytest.approx(1.0, abs=0.03)
    assert is_calibrated(s, points=2.0)
    rel = s["reliability"]
    assert np.allclose(rel["observed"], rel["expected"], atol=1.5)


@pytest.mark.parametrize(("scale", "direction"), [(0.5, "over-confident"), (2.0, "under-confident")])
def test_mis_scaled_covariances_fail(scale: float, direction: str) -> None:
    rng = np.random.default_rng(1)
    cov = _covariances(rng, 20_000)
    truth = np.zeros((20_000, 3))
    pred = _gaussian_errors(rng, cov)
    s = calibration_summary(pred, truth, cov * scale)  # the prediction claims `scale` x the true variance
    assert not is_calibrated(s)
    if direction == "over-confident":
        assert s["within_1sigma"] < CHI3_EXPECTED["within_1sigma"] - 5
        assert s["within_2sigma"] < CHI3_EXPECTED["within_2sigma"] - 5
        assert s["mean_d2_over_3"] == pytest.approx(2.0, rel=0.05)
    else:
        assert s["within_1sigma"] > CHI3_EXPECTED["within_1sigma"] + 5
        assert s["within_2sigma"] > CHI3_EXPECTED["within_2sigma"] + 5
        assert s["mean_d2_over_3"] == pytest.approx(0.5, rel=0.05)


def test_wrong_orientation_fails_although_the_sigmas_are_right() -> None:
    """A covariance with the right eigenvalues but its long axis across the true one is not calibrated."""
    rng = np.random.default_rng(2)
    n = 20_000
    true_cov = np.diag([0.002**2, 0.002**2, 0.05**2])
    turned = np.diag([0.05**2, 0.002**2, 0.002**2])
    err = rng.normal(size=(n, 3)) * np.sqrt(np.diag(true_cov))
    s = calibration_summary(err, np.zeros((n, 3)), np.broadcast_to(turned, (n, 3, 3)))
    assert not is_calibrated(s)
    ok = calibration_summary(err, np.zeros((n, 3)), np.broadcast_to(true_cov, (n, 3, 3)))
    assert is_calibrated(ok)


def test_unusable_entries_are_left_out_and_counted() -> None:
    pred = np.zeros((4, 3))
    truth = np.full((4, 3), 0.01)
    cov = np.broadcast_to(np.eye(3) * 1e-4, (4, 3, 3)).copy()
    truth[0] = np.nan  # no truth: not counted at all
    cov[1] = np.nan  # no covariance
    cov[2] = np.diag([1e-4, 0.0, 1e-4])  # singular
    s = calibration_summary(pred, truth, cov)
    assert s["count"] == 1 and s["bad_covariance"] == 2
    d = mahalanobis(pred - truth, cov)
    assert np.isnan(d[:3]).all() and d[3] == pytest.approx(np.sqrt(3.0))
    empty = calibration_summary(pred, truth, cov, mask=np.zeros(4, bool))
    assert empty["count"] == 0 and np.isnan(empty["within_1sigma"]) and not is_calibrated(empty)


def test_by_group_and_outputs(tmp_path) -> None:
    rng = np.random.default_rng(3)
    n = 3000
    cov = _covariances(rng, n)
    truth = np.zeros((n, 3))
    pred = _gaussian_errors(rng, cov)
    views = np.where(np.arange(n) < n // 2, 2, 3)
    pred[views == 3] *= 3.0  # the 3-view group's errors are three times what it claims
    by = calibration_by_group(pred, truth, cov, views)
    assert list(by) == [2, 3]
    assert is_calibrated(by[2]) and not is_calibrated(by[3])
    assert by[2]["count"] == by[3]["count"] == n // 2
    table = format_calibration(by)
    assert "| 2 | 1500 |" in table and "19.9" in table
    png = plot_reliability(by, tmp_path / "reliability.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
