"""Calibration of predicted per-joint covariances: do the errors fall inside the predicted regions?

For one joint with error ``e = pred - truth`` (metres, 3-vector) and predicted covariance ``S``
(square metres, same axes), the Mahalanobis distance ``d = sqrt(e^T S^-1 e)`` is, if the
prediction is right (a zero-mean Gaussian error with covariance ``S``), chi-distributed with 3
degrees of freedom. So:

* **3D regions**: the fraction of joints with ``d <= 1`` should be 19.9 % and with ``d <= 2``
  73.9 % (``chi3_cdf``; the 1-sigma *ellipsoid* holds far less than the 1D 68 %);
* **per axis**: along each principal axis of ``S`` (eigenvector ``v_i``, eigenvalue ``l_i``) the
  standardised error ``z_i = v_i . e / sqrt(l_i)`` is a standard normal, so ``|z_i| <= 1`` should
  hold for 68.3 % and ``|z_i| <= 2`` for 95.4 % (the three axes pooled);
* ``mean_d2_over_3``: the mean of ``d^2 / 3``, 1 when the scale is right, above 1 when the
  predicted covariances are too small (over-confident), below 1 when too large;
* **reliability**: for each ``k`` of ``RELIABILITY_K`` the observed fraction ``d <= k`` against the
  expected ``chi3_cdf(k)`` (a calibrated model lies on the diagonal).

Fractions are percentages (0-100). A joint counts where the prediction, the truth and the
covariance are all finite and the covariance is positive definite (``bad_covariance`` counts
the joints with a finite error whose covariance is not).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "AXIS_EXPECTED",
    "CHI3_EXPECTED",
    "RELIABILITY_K",
    "calibration_by_group",
    "calibration_summary",
    "chi3_cdf",
    "format_calibration",
    "is_calibrated",
    "mahalanobis",
    "normal_within",
    "plot_reliability",
    "standardised_axes",
]

#: ``k`` of the reliability curve (Mahalanobis radius, in sigmas).
RELIABILITY_K: tuple[float, ...] = tuple(round(0.25 * i, 2) for i in range(1, 17))  # 0.25 .. 4.0


def chi3_cdf(k: float | np.ndarray) -> np.ndarray:
    """``P(d <= k)`` for ``d`` chi-distributed with 3 degrees of freedom (a 3D standard normal's norm)."""
    k = np.asarray(k, dtype=np.float64)
    erf = np.vectorize(math.erf, otypes=[np.float64])
    return erf(k / math.sqrt(2.0)) - math.sqrt(2.0 / math.pi) * k * np.exp(-0.5 * k * k)


def normal_within(k: float | np.ndarray) -> np.ndarray:
    """``P(|z| <= k)`` for a 1D standard normal ``z``."""
    erf = np.vectorize(math.erf, otypes=[np.float64])
    return erf(np.asarray(k, dtype=np.float64) / math.sqrt(2.0))


#: Gaussian fractions (%) of the 3D 1-sigma and 2-sigma regions: 19.9 and 73.9.
CHI3_EXPECTED: dict[str, float] = {"within_1sigma": float(100 * chi3_cdf(1.0)),
                                   "within_2sigma": float(100 * chi3_cdf(2.0))}
#: Gaussian fractions (%) along one axis, ``|z| <= 1`` and ``<= 2``: 68.3 and 95.4.
AXIS_EXPECTED: dict[str, float] = {"axis_within_1sigma": float(100 * normal_within(1.0)),
                                   "axis_within_2sigma": float(100 * normal_within(2.0))}


def _prepare(pred: np.ndarray, truth: np.ndarray, cov: np.ndarray, mask: np.ndarray | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Flattened errors (M, 3), eigenvalues (M, 3), eigenvectors (M, 3, 3) of the joints that count,
    their positions in the flattened input (M,), and how many had a finite error but a bad covariance."""
    pred = np.asarray(pred, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    if pred.shape != truth.shape or pred.shape[-1] != 3 or cov.shape != (*pred.shape, 3):
        raise ValueError(f"pred {pred.shape}, truth {truth.shape} must be (..., 3) and cov {cov.shape} (..., 3, 3)")
    err = (pred - truth).reshape(-1, 3)
    cov = cov.reshape(-1, 3, 3)
    ok = np.all(np.isfinite(err), axis=-1)
    if mask is not None:
        ok &= np.broadcast_to(np.asarray(mask, dtype=bool), pred.shape[:-1]).reshape(-1)
    finite_cov = np.all(np.isfinite(cov), axis=(-2, -1))
    idx = np.flatnonzero(ok & finite_cov)
    sym = 0.5 * (cov[idx] + np.swapaxes(cov[idx], -1, -2))
    lam, vec = np.linalg.eigh(sym) if idx.size else (np.zeros((0, 3)), np.zeros((0, 3, 3)))
    pd = np.all(lam > 0, axis=-1)
    bad = int(ok.sum()) - int(pd.sum())
    return err[idx[pd]], lam[pd], vec[pd], idx[pd], bad


def standardised_axes(errors: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(..., 3) the error along each principal axis of its covariance, in that axis' sigmas
    (eigenvalues ascending); NaN where the error or the covariance is not usable."""
    errors = np.asarray(errors, dtype=np.float64)
    out = np.full(errors.reshape(-1, 3).shape, np.nan)
    e, lam, vec, idx, _ = _prepare(errors, np.zeros_like(errors), cov, None)
    out[idx] = np.einsum("mij,mi->mj", vec, e) / np.sqrt(lam)
    return out.reshape(errors.shape)


def mahalanobis(errors: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(...,) Mahalanobis distance of each error (..., 3) under its covariance (..., 3, 3) (same
    units squared); NaN where the error is not finite or the covariance not positive definite."""
    z = standardised_axes(errors, cov)
    return np.linalg.norm(z, axis=-1)


def calibration_summary(pred: np.ndarray, truth: np.ndarray, cov: np.ndarray,
                        mask: np.ndarray | None = None) -> dict[str, Any]:
    """Calibration of ``cov`` (..., 3, 3) m^2 for the errors ``pred - truth`` (..., 3) m (module docstring).

    Returns:
        ``count`` (joints that count), ``bad_covariance``, ``within_1sigma`` / ``within_2sigma``
        (% of joints with Mahalanobis distance <= 1 / <= 2) with ``expected_1sigma`` /
        ``expected_2sigma`` (19.9 / 73.9), ``axis_within_1sigma`` / ``axis_within_2sigma`` (% of
        principal-axis errors within 1 / 2 of that axis' sigma) with ``axis_expected_1sigma`` /
        ``axis_expected_2sigma`` (68.3 / 95.4), ``mean_d2_over_3`` (1 when the scale is right),
        ``median_sigma_mm`` (median square root of the largest eigenvalue), ``median_error_mm``
        and ``reliability``: ``{"k": [...], "expected": [...], "observed": [...]}`` (%).
        Values are NaN where no joint counts.
    """
    e, lam, vec, _idx, bad = _prepare(pred, truth, cov, mask)
    n = int(e.shape[0])
    z = np.einsum("mij,mi->mj", vec, e) / np.sqrt(lam) if n else np.zeros((0, 3))
    d = np.linalg.norm(z, axis=-1)
    nan = float("nan")

    def pct(x: np.ndarray) -> float:
        return float(100.0 * x.mean()) if x.size else nan

    ks = np.asarray(RELIABILITY_K)
    return {
        "count": n,
        "bad_covariance": bad,
        "within_1sigma": pct(d <= 1.0),
        "within_2sigma": pct(d <= 2.0),
        "expected_1sigma": CHI3_EXPECTED["within_1sigma"],
        "expected_2sigma": CHI3_EXPECTED["within_2sigma"],
        "axis_within_1sigma": pct(np.abs(z) <= 1.0),
        "axis_within_2sigma": pct(np.abs(z) <= 2.0),
        "axis_expected_1sigma": AXIS_EXPECTED["axis_within_1sigma"],
        "axis_expected_2sigma": AXIS_EXPECTED["axis_within_2sigma"],
        "mean_d2_over_3": float(np.mean(d * d) / 3.0) if n else nan,
        "median_sigma_mm": float(np.median(np.sqrt(lam[:, -1])) * 1000.0) if n else nan,
        "median_error_mm": float(np.median(np.linalg.norm(e, axis=-1)) * 1000.0) if n else nan,
        "reliability": {
            "k": [float(k) for k in ks],
            "expected": [float(v) for v in 100.0 * chi3_cdf(ks)],
            "observed": [pct(d <= k) for k in ks],
        },
    }


def calibration_by_group(pred: np.ndarray, truth: np.ndarray, cov: np.ndarray, groups: np.ndarray,
                         mask: np.ndarray | None = None) -> dict[int, dict[str, Any]]:
    """``calibration_summary`` for each value of ``groups`` (..., ints, e.g. the views of each joint;
    negative values are left out), ascending; groups where no joint counts are left out."""
    groups = np.broadcast_to(np.asarray(groups), np.asarray(pred).shape[:-1])
    base = np.ones(groups.shape, bool) if mask is None else np.broadcast_to(np.asarray(mask, bool), groups.shape)
    out: dict[int, dict[str, Any]] = {}
    for g in sorted({int(v) for v in np.unique(groups) if int(v) >= 0}):
        s = calibration_summary(pred, truth, cov, base & (groups == g))
        if s["count"]:
            out[g] = s
    return out


def is_calibrated(summary: Mapping[str, Any], points: float = 5.0) -> bool:
    """Whether the 3D 1-sigma and 2-sigma fractions are both within ``points`` percentage points of
    the Gaussian values (the target of the uncertainty output); False when nothing counted."""
    try:
        return bool(abs(summary["within_1sigma"] - summary["expected_1sigma"]) <= points
                    and abs(summary["within_2sigma"] - summary["expected_2sigma"]) <= points)
    except (KeyError, TypeError):
        return False


def _f(value: Any, digits: int = 1) -> str:
    return "-" if value is None or not math.isfinite(float(value)) else f"{float(value):.{digits}f}"


def format_calibration(by_views: Mapping[Any, Mapping[str, Any]], label: str = "views") -> str:
    """Markdown table of ``calibration_by_group`` results (or any ``{row label: summary}``)."""
    e3, a1 = CHI3_EXPECTED, AXIS_EXPECTED
    lines = [f"| {label} | joints | within 1 sigma % (Gaussian {e3['within_1sigma']:.1f}) "
             f"| within 2 sigma % ({e3['within_2sigma']:.1f}) | per axis 1 sigma % ({a1['axis_within_1sigma']:.1f}) "
             f"| per axis 2 sigma % ({a1['axis_within_2sigma']:.1f}) | mean d^2/3 (1) | median sigma mm "
             "| median error mm |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key, s in by_views.items():
        lines.append(f"| {key} | {s['count']} | {_f(s['within_1sigma'])} | {_f(s['within_2sigma'])} "
                     f"| {_f(s['axis_within_1sigma'])} | {_f(s['axis_within_2sigma'])} | {_f(s['mean_d2_over_3'], 2)} "
                     f"| {_f(s['median_sigma_mm'])} | {_f(s['median_error_mm'])} |")
    return "\n".join(lines)


def plot_reliability(by_views: Mapping[Any, Mapping[str, Any]], path: str | Path, title: str = "") -> Path:
    """Reliability plot (PNG): observed against expected fraction of joints inside the predicted
    ``k``-sigma region, one curve per entry of ``by_views`` (e.g. view count), the diagonal for reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot([0, 100], [0, 100], color="grey", lw=1, ls=":", label="calibrated")
    for key, s in by_views.items():
        rel = s["reliability"]
        observed = [np.nan if v is None else float(v) for v in rel["observed"]]
        ax.plot(rel["expected"], observed, "o-", ms=3, lw=1, label=f"{key} ({s['count']} joints)")
    for k in (1.0, 2.0):
        ax.axvline(100 * float(chi3_cdf(k)), color="lightgrey", lw=0.8)
    ax.set_xlim(0, 100)
    ax.set_ylim(0, 100)
    ax.set_xlabel("expected % inside the k-sigma ellipsoid (Gaussian, 3D)")
    ax.set_ylabel("observed %")
    ax.set_title(title or "calibration of the predicted covariance")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
