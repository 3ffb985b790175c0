"""Pose accuracy metrics.

Conventions: predictions and ground truth are (N, J, 3) world metres; a joint
enters a metric only where both are finite and the optional ``mask`` is True.
Reported errors are millimetres.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rumpl_ros.skeleton import KPSTAR_INDICES

__all__ = ["JointErrors", "joint_errors_m", "mpjpe_mm", "pa_align", "pck", "summarize", "translation_shape_mm"]


class JointErrors(NamedTuple):
    """Per-joint Euclidean errors (metres) and which entries count."""

    errors_m: np.ndarray  # (N, J)
    mask: np.ndarray  # (N, J) bool


def joint_errors_m(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> JointErrors:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape or pred.shape[-1] != 3:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} must both be (N, J, 3)")
    ok = np.all(np.isfinite(pred), axis=-1) & np.all(np.isfinite(gt), axis=-1)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    err = np.linalg.norm(np.nan_to_num(pred) - np.nan_to_num(gt), axis=-1)
    return JointErrors(np.where(ok, err, np.nan), ok)


def mpjpe_mm(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None, joints=None) -> float:
    """Mean per-joint position error in millimetres (NaN when nothing counts)."""
    e = joint_errors_m(pred, gt, mask)
    err, ok = e.errors_m, e.mask
    if joints is not None:
        idx = list(joints)
        err, ok = err[:, idx], ok[:, idx]
    return float(np.nanmean(err[ok]) * 1000.0) if ok.any() else float("nan")


def pa_align(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Procrustes-align each predicted pose to its ground truth (rotation, scale, translation).

    Args:
        pred, gt: (N, J, 3).
        mask: (N, J) joints used for the fit (and kept); others become NaN.
    Returns:
        (N, J, 3) aligned predictions.
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    ok = np.all(np.isfinite(pred), axis=-1) & np.all(np.isfinite(gt), axis=-1)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    out = np.full_like(pred, np.nan)
    for i in range(pred.shape[0]):
        m = ok[i]
        if m.sum() < 3:
            continue
        X, Y = pred[i, m], gt[i, m]
        mx, my = X.mean(0), Y.mean(0)
        X0, Y0 = X - mx, Y - my
        U, S, Vt = np.linalg.svd(X0.T @ Y0)
        sign = np.sign(np.linalg.det(U @ Vt))
        D = np.diag([1.0, 1.0, sign])
        R = U @ D @ Vt
        denom = float((X0**2).sum())
        scale = float((S * np.diag(D)).sum()) / denom if denom > 0 else 1.0
        out[i, m] = scale * X0 @ R + my
    return out


def pck(pred: np.ndarray, gt: np.ndarray, threshold_m: float, mask: np.ndarray | None = None, joints=None) -> float:
    """Percentage of joints within ``threshold_m`` metres (0-100)."""
    e = joint_errors_m(pred, gt, mask)
    err, ok = e.errors_m, e.mask
    if joints is not None:
        idx = list(joints)
        err, ok = err[:, idx], ok[:, idx]
    return float((err[ok] < threshold_m).mean() * 100.0) if ok.any() else float("nan")


def translation_shape_mm(
    pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None, joints=None, min_joints: int = 3
) -> tuple[float, float]:
    """Split the error into the person's mean offset and what is left (mm, world frame).

    Per person, ``t`` is the mean error vector (metres) over its valid joints (of
    ``joints``, default all); ``translation`` is the mean of ``|t|`` over persons,
    ``shape`` the mean per-joint ``|e - t|``. A per-view shift of a whole 2D skeleton
    moves the triangulated person without deforming it: it lands in ``translation``,
    which no pose prior can reduce. Persons with fewer than ``min_joints`` valid
    joints are skipped; NaN when none is left.
    """
    ok = joint_errors_m(pred, gt, mask).mask
    diff = np.asarray(pred, dtype=np.float64) - np.asarray(gt, dtype=np.float64)
    if joints is not None:
        diff, ok = diff[..., list(joints), :], ok[..., list(joints)]
    diff = diff.reshape(-1, diff.shape[-2], 3)
    ok = ok.reshape(-1, ok.shape[-1])
    keep = ok.sum(axis=-1) >= min_joints
    if not keep.any():
        return float("nan"), float("nan")
    diff, ok = np.where(ok[keep, :, None], diff[keep], 0.0), ok[keep]
    t = diff.sum(axis=1) / ok.sum(axis=1, keepdims=True)
    shape = np.linalg.norm(diff - t[:, None, :], axis=-1)[ok]
    return float(np.linalg.norm(t, axis=-1).mean() * 1000.0), float(shape.mean() * 1000.0)


def summarize(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> dict[str, float]:
    """MPJPE, PA-MPJPE and PCK@50/100/150 mm, for all joints and KP*, plus coverage.

    ``pck*`` counts the joints the method returns; ``pck*_all`` counts every
    ground-truth joint (``mask`` False or NaN prediction = a miss); ``coverage``
    is the percentage of joints returned.
    """
    ok = np.all(np.isfinite(np.asarray(pred, dtype=np.float64)), axis=-1)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    aligned = pa_align(pred, gt, ok)
    kp = KPSTAR_INDICES
    out = {
        "mpjpe_mm": mpjpe_mm(pred, gt, ok),
        "mpjpe_kpstar_mm": mpjpe_mm(pred, gt, ok, kp),
        "pa_mpjpe_mm": mpjpe_mm(aligned, gt, ok),
        "pa_mpjpe_kpstar_mm": mpjpe_mm(aligned, gt, ok, kp),
    }
    out["translation_kpstar_mm"], out["shape_kpstar_mm"] = translation_shape_mm(pred, gt, ok, kp)
    coverage = float(ok.mean() * 100.0) if ok.size else float("nan")
    for t in (50, 100, 150):
        out[f"pck{t}"] = pck(pred, gt, t / 1000.0, ok)
        out[f"pck{t}_kpstar"] = pck(pred, gt, t / 1000.0, ok, kp)
        # over every ground-truth joint: a joint the method does not return counts as a miss
        out[f"pck{t}_all"] = out[f"pck{t}"] * coverage / 100.0
    out["coverage"] = coverage
    return out
