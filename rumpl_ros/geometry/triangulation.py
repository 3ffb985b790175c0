"""Multi-view triangulation: confidence-weighted DLT (batched).

Inputs are undistorted normalised points (see ``projection.pixels_to_normalized``)
and per-view ``[R | t]`` matrices, so intrinsics and distortion are already
removed and every view's rows are on the same angular scale.
"""

from __future__ import annotations

import numpy as np

__all__ = ["triangulate_dlt"]


def triangulate_dlt(
    points_norm: np.ndarray,
    projections: np.ndarray,
    weights: np.ndarray,
    *,
    min_views: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Confidence-weighted linear (DLT) triangulation, batched over points.

    Each view contributes the two rows ``w * (x P3 - P1)`` and ``w * (y P3 - P2)``,
    each row normalised to unit length before weighting, so a view's influence is
    its weight, not its distance. The solution is the right singular vector of
    the smallest singular value.

    Args:
        points_norm: (N, V, 2) undistorted normalised coordinates (NaN = missing).
        projections: (V, 3, 4) or (N, V, 3, 4) world-to-normalised ``[R | t]``.
        weights: (N, V) non-negative view weights (e.g. keypoint confidence);
            0 or a NaN point excludes the view.
        min_views: points with fewer usable views are returned invalid.

    Returns:
        points_world: (N, 3) metres; NaN where invalid.
        valid: (N,) bool, at least ``min_views`` usable views and a finite,
            in-front solution.
    """
    x = np.asarray(points_norm, dtype=np.float64)
    if x.ndim != 3 or x.shape[-1] != 2:
        raise ValueError(f"points_norm: expected (N, V, 2), got {x.shape}")
    n, v = x.shape[:2]
    P = np.asarray(projections, dtype=np.float64)
    if P.shape == (v, 3, 4):
        P = np.broadcast_to(P, (n, v, 3, 4))
    elif P.shape != (n, v, 3, 4):
        raise ValueError(f"projections: expected ({v}, 3, 4) or ({n}, {v}, 3, 4), got {P.shape}")
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n, v):
        raise ValueError(f"weights: expected ({n}, {v}), got {w.shape}")
    usable = np.all(np.isfinite(x), axis=-1) & np.isfinite(w) & (w > 0)
    w = np.where(usable, w, 0.0)
    xs = np.where(usable[..., None], x, 0.0)
    rows_x = xs[..., 0:1] * P[..., 2, :] - P[..., 0, :]
    rows_y = xs[..., 1:2] * P[..., 2, :] - P[..., 1, :]
    rows = np.stack([rows_x, rows_y], axis=2)  # (N, V, 2, 4)
    norms = np.linalg.norm(rows, axis=-1, keepdims=True)
    rows = rows / np.where(norms > 0, norms, 1.0) * w[..., None, None]
    A = rows.reshape(n, 2 * v, 4)
    out = np.full((n, 3), np.nan)
    valid = usable.sum(axis=1) >= min_views
    if n == 0 or not valid.any():
        return out, np.zeros(n, dtype=bool)
    _, _, vh = np.linalg.svd(A[valid])
    X = vh[:, -1, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        pts = X[:, :3] / X[:, 3:4]
    out[valid] = pts
    # Cheirality: the point must be in front of every usable view.
    depth = np.einsum("nvk,nk->nv", P[..., 2, :3], np.nan_to_num(out)) + P[..., 2, 3]
    in_front = np.all(~usable | (depth > 0), axis=1)
    valid &= np.all(np.isfinite(out), axis=1) & in_front
    out[~valid] = np.nan
    return out, valid
