"""Multi-view triangulation: confidence-weighted DLT and the robust baseline (batched).

Inputs are undistorted normalised points (see ``projection.pixels_to_normalized``)
and per-view ``[R | t]`` matrices, so intrinsics and distortion are already
removed and every view's rows are on the same angular scale.

``triangulate_robust`` is the project's triangulation baseline: views under a
confidence threshold are ignored, outlier views are rejected by an exhaustive
consensus over view pairs (MSAC cost on the reprojection error), and the point
is refitted on the inlier views by confidence-weighted linear least squares.
``triangulate_pixels`` wraps it for raw pixels and ``Camera`` objects. Defaults
and how they were chosen: ``docs/geometry.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import lru_cache
from itertools import combinations
from typing import NamedTuple

import numpy as np

from .camera import Camera
from .projection import pixels_to_normalized_many, project_points_world

__all__ = [
    "DEFAULT_CONF_THRESHOLD",
    "DEFAULT_REPROJ_THRESHOLD_M",
    "DEFAULT_WEIGHT_POWER",
    "PixelTriangulation",
    "RobustTriangulation",
    "triangulate_dlt",
    "triangulate_pixels",
    "triangulate_robust",
    "triangulate_robust_normalized",
    "triangulate_robust_points",
]

#: Views whose keypoint confidence is below this are ignored (chosen on real OpenPose data, docs/geometry.md).
DEFAULT_CONF_THRESHOLD = 0.3
#: Default inlier gate: a view is an inlier when its reprojection offset, scaled to the point's depth,
#: is below this many metres (about 50 px for a 1675 px focal length at 3.3 m; docs/geometry.md).
DEFAULT_REPROJ_THRESHOLD_M = 0.1
#: Exponent of the keypoint confidence in the view weights (docs/geometry.md).
DEFAULT_WEIGHT_POWER = 1.0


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


class RobustTriangulation(NamedTuple):
    """Result of :func:`triangulate_robust` for N points and V views.

    Attributes:
        points_world: (N, 3) metres; NaN where not valid.
        valid: (N,) bool: at least ``min_views`` inlier views and a finite point
            in front of them.
        reprojection_error_px: (N,) mean reprojection error over the inlier views,
            pixels (focal-scaled normalised error: exact for undistorted points); NaN
            where not valid.
        inliers: (N, V) bool, the views used for the final fit.
        num_views: (N,) int, number of inlier views (0 where not valid).
        view_error_px: (N, V) reprojection error of the final point in every usable
            view (inlier or not), pixels; NaN for unusable views or invalid points.
    """

    points_world: np.ndarray
    valid: np.ndarray
    reprojection_error_px: np.ndarray
    inliers: np.ndarray
    num_views: np.ndarray
    view_error_px: np.ndarray


def _pixel_jacobians(pixel_scale: object, n: int, v: int) -> np.ndarray:
    """(N, V, 2, 2) maps from normalised-plane offsets to pixel offsets (a broadcast view)."""
    if isinstance(pixel_scale, Sequence) and pixel_scale and all(isinstance(c, Camera) for c in pixel_scale):
        if len(pixel_scale) != v:
            raise ValueError(f"pixel_scale: {len(pixel_scale)} cameras for {v} views")
        K2 = np.stack([np.asarray(c.K[:2, :2], dtype=np.float64) for c in pixel_scale])
        return np.broadcast_to(K2, (n, v, 2, 2))
    f = np.asarray(pixel_scale, dtype=np.float64)
    if f.ndim == 0:
        f = np.full(v, float(f))
    if f.shape not in ((v,), (n, v)):
        raise ValueError(f"pixel_scale: expected cameras, a scalar, ({v},) or ({n}, {v}) focal lengths, got {f.shape}")
    if not np.all(np.isfinite(f) & (f > 0)):
        raise ValueError("pixel_scale: focal lengths must be finite and positive")
    return np.broadcast_to(f[..., None, None] * np.eye(2), (n, v, 2, 2))


# Rows of a flat Gram matrix (see ``_solve_gram``): cofactor products, adjugate entries, right-hand side.
_COF_L1, _COF_L2 = np.array([5, 2, 1, 0, 1, 0]), np.array([10, 6, 6, 10, 2, 5])
_COF_R1, _COF_R2 = np.array([6, 1, 2, 2, 0, 1]), np.array([6, 10, 5, 2, 6, 1])
_ADJ_ROWS = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])  # adj(M) row-major, indices into the cofactors
_RHS_ROWS = np.array([3, 7, 11] * 3)


def _solve_gram(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares point from summed row Gram matrices ``G (..., 4, 4)`` (``X_h = [X, 1]``).

    Minimises ``X_h^T G X_h``: solves ``G[:3, :3] X = -G[:3, 3]`` by Cramer's rule.
    Returns ``X (..., 3)`` (NaN where degenerate) and the mask of well-conditioned systems.
    """
    lead = G.shape[:-2]
    g = G.reshape(-1, 16).T.copy()  # (16, M): one contiguous row per entry (the arithmetic below runs on rows)
    # Cofactors A00 A01 A02 A11 A12 A22 of the symmetric M = [[a, b, c], [b, d, e], [c, e, f]]
    # (g rows 0 1 2 / 5 6 / 10; r = G[:3, 3] is rows 3 7 11), e.g. A00 = d f - e e, A01 = c e - b f.
    A = g[_COF_L1] * g[_COF_L2] - g[_COF_R1] * g[_COF_R2]  # (6, M)
    det = (g[0:3] * A[0:3]).sum(axis=0)  # a A00 + b A01 + c A02
    tr = g[0] + g[5] + g[10]
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.isfinite(det) & (det > 1e-12 * tr * tr * tr)  # (nearly) parallel rays or too few views
        neg_inv = np.where(ok, -1.0 / np.where(ok, det, 1.0), np.nan)
    X = (A[_ADJ_ROWS] * g[_RHS_ROWS]).reshape(3, 3, -1).sum(axis=1) * neg_inv  # X = -adj(M) r / det
    return X.T.reshape(*lead, 3), ok.reshape(lead)


def _solve_weighted(c: np.ndarray, G16: np.ndarray) -> np.ndarray:
    """``_solve_gram`` of ``sum_v c[n, v] G[n, v]``: c (N, V) view weights, G16 (N, V, 16) flat Grams -> X (N, 3)."""
    return _solve_gram(np.matmul(c[:, None, :], G16).reshape(-1, 4, 4))[0]


@lru_cache(maxsize=16)
def _hypotheses(v: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pair and all-view hypotheses of V views.

    Returns the view pairs (Hp, 2), the selection matrix S (Hp + 1, V), its transpose
    (contiguous) and the usable views each hypothesis needs (Hp + 1,): 2 for a pair
    (both), 3 for the all-view one.
    """
    pairs = np.array(list(combinations(range(v), 2)), dtype=np.intp).reshape(-1, 2)
    S = np.zeros((len(pairs) + 1, v))
    S[np.arange(len(pairs)), pairs[:, 0]] = 1.0
    S[np.arange(len(pairs)), pairs[:, 1]] = 1.0
    S[len(pairs)] = 1.0
    S_t = np.ascontiguousarray(S.T)
    need = np.full(len(pairs) + 1, 2.0)
    need[len(pairs)] = 3.0
    for arr in (pairs, S, S_t, need):
        arr.setflags(write=False)
    return pairs, S, S_t, need


def _reproject(P: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Points ``X (N, H, 3)`` into views ``P (V, 3, 4) or (N, V, 3, 4)`` -> camera coords (N, H, V, 3)."""
    return _reprojector(P)(X)


def _reprojector(P: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """``X (N, H, 3) -> (N, H, V, 3)`` camera coordinates for views ``P``, as one matrix product per call.

    ``P`` is (V, 3, 4) (shared by all points) or (N, V, 3, 4); the rotations are laid out once as
    a (3, 3V) or (N, 3, 3V) matrix so each call is ``X @ M + t``.
    """
    v = P.shape[-3]
    axes = (2, 0, 1) if P.ndim == 3 else (0, 3, 1, 2)  # (..., V, i, j) -> (..., j, V, i)
    M = P[..., :3].transpose(axes).reshape(*P.shape[:-3], 3, 3 * v)  # M[j, 3 v + i] = P[v, i, j]
    t = P[..., 3].reshape(*P.shape[:-3], 1, 3 * v)

    def apply(X: np.ndarray) -> np.ndarray:
        return (np.matmul(X, M) + t).reshape(*X.shape[:-1], v, 3)

    return apply


def _errors_px(
    cam: np.ndarray, x: np.ndarray, J: np.ndarray | None, usable: np.ndarray, metric: bool = False
) -> np.ndarray:
    """Reprojection errors (N, H, V): pixels, or with ``metric`` the normalised offset times
    the depth (metres, the offset at the point's distance); inf behind a camera, NaN for unusable views."""
    depth = cam[..., 2]
    front = depth > 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):
        d = cam[..., :2] / np.where(front, depth, 1.0)[..., None] - x[:, None]  # (N, H, V, 2) normalised
    if metric:
        err = np.sqrt(np.sum(d * d, axis=-1)) * depth
    else:
        du = J[:, None, :, 0, 0] * d[..., 0] + J[:, None, :, 0, 1] * d[..., 1]
        dv = J[:, None, :, 1, 0] * d[..., 0] + J[:, None, :, 1, 1] * d[..., 1]
        err = np.sqrt(du * du + dv * dv)
    err = np.where(front & np.isfinite(err), err, np.inf)
    return np.where(usable[:, None, :], err, np.nan)


def _fit_errors(cam: np.ndarray, x: np.ndarray, J: np.ndarray | None, usable: np.ndarray, metric: bool) -> np.ndarray:
    """``_errors_px`` without the NaN marking of unusable views (every caller masks them with ``usable``).

    Unusable views come out inf (their points are NaN) or any finite value; usable ones exactly as
    ``_errors_px``.
    """
    if not metric:
        return _errors_px(cam, x, J, usable, metric)
    depth = cam[..., 2]
    front = depth > 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(front, depth, 1.0)
        d0 = cam[..., 0] / inv - x[:, None, :, 0]
        d1 = cam[..., 1] / inv - x[:, None, :, 1]
        err = np.sqrt(d0 * d0 + d1 * d1) * depth
    return np.where(front & np.isfinite(err), err, np.inf)


def triangulate_robust(
    points_norm: np.ndarray,
    projections: np.ndarray,
    weights: np.ndarray,
    pixel_scale: Sequence[Camera] | np.ndarray | float,
    *,
    conf_threshold: float = DEFAULT_CONF_THRESHOLD,
    reproj_threshold_px: float | np.ndarray | None = None,
    reproj_threshold_m: float | np.ndarray | None = None,
    min_views: int = 2,
    weight_power: float = DEFAULT_WEIGHT_POWER,
    error_model: str = "relative",
) -> RobustTriangulation:
    """Robust confidence-weighted triangulation with outlier-view rejection, batched over points.

    Steps, vectorised over the N points (loops only over the V(V-1)/2 view pairs):

    1. A view is *usable* when its point is finite and its weight is at least
       ``conf_threshold`` (and > 0).
    2. Hypotheses: the two-view linear triangulation of every usable view pair,
       plus the weighted linear triangulation from all usable views.
    3. Each hypothesis is scored over the usable views with the MSAC cost
       ``sum_v min(e_v, T_v)^2`` (a point behind a camera costs ``T_v^2``). By
       default ``e_v`` is the reprojection offset on the normalised image plane
       times the point's depth, in metres (the 2D error seen at the point's
       distance: independent of resolution and distance, like detector errors
       relative to the person's size), and ``T_v = reproj_threshold_m``; with
       ``reproj_threshold_px`` it is the pixel reprojection error instead.
       The cheapest hypothesis wins; its views with ``e_v < T_v`` are the inliers
       (its own views when fewer than ``min_views`` pass).
    4. Refit on the inliers by weighted linear least squares (view weight
       ``w_v ** weight_power``), re-select the inliers among all usable views
       with the refitted point, and refit once more.

    ``error_model`` sets the refit's residual. ``"relative"`` (default): 2D
    errors scale with the person's size in the image (detector keypoints), so
    every view's residual is its angular error times the point's depth (the
    algebraic DLT residual on unit rows, roughly the ray's distance from the
    point in metres). ``"pixel"``: constant pixel noise; the residual is the
    pixel reprojection error (rows reweighted by ``f_v / depth_v``, two iterations).

    With two usable views the result is the two-view fit (nothing to reject);
    with one or none it is invalid.

    Args:
        points_norm: (N, V, 2) undistorted normalised coordinates (NaN = missing).
        projections: (V, 3, 4) or (N, V, 3, 4) world-to-normalised ``[R | t]``.
        weights: (N, V) keypoint confidences in [0, 1] (0 or NaN = missing).
        pixel_scale: how normalised offsets become pixels: a sequence of V
            ``Camera`` (uses ``K[:2, :2]``, exact for undistorted points), or focal
            lengths in pixels, scalar, (V,) or (N, V).
        conf_threshold: minimum confidence of a usable view.
        reproj_threshold_px: pixel inlier threshold, a scalar or an array
            broadcastable to (N, V); when given, gates on pixel errors.
        reproj_threshold_m: depth-scaled inlier threshold, metres, a scalar or an
            array broadcastable to (N, V); default ``DEFAULT_REPROJ_THRESHOLD_M``.
        min_views: points with fewer inlier views are invalid (at least 2).
        weight_power: exponent of the confidence in the fit weights (0: unweighted).
        error_model: ``"relative"`` or ``"pixel"`` (see above).

    Returns:
        :class:`RobustTriangulation`.
    """
    fit = _robust_fit(
        points_norm, projections, weights, pixel_scale, conf_threshold, reproj_threshold_px, reproj_threshold_m,
        min_views, weight_power, error_model, need_pixels=True,
    )  # fmt: skip
    X, inliers, valid, cam = fit.points, fit.inliers, fit.valid, fit.camera_points
    num = inliers.sum(axis=1)
    view_err = _errors_px(cam, fit.x, fit.J, fit.usable)[:, 0]
    view_err = np.where(valid[:, None], view_err, np.nan)
    mean_err = np.where(inliers & valid[:, None], view_err, 0.0).sum(axis=1) / np.maximum(num, 1)
    return RobustTriangulation(
        points_world=np.where(valid[:, None], X, np.nan),
        valid=valid,
        reprojection_error_px=np.where(valid, mean_err, np.nan),
        inliers=inliers & valid[:, None],
        num_views=np.where(valid, num, 0),
        view_error_px=view_err,
    )


def triangulate_robust_points(
    points_norm: np.ndarray,
    projections: np.ndarray,
    weights: np.ndarray,
    pixel_scale: Sequence[Camera] | np.ndarray | float,
    *,
    conf_threshold: float = DEFAULT_CONF_THRESHOLD,
    reproj_threshold_px: float | np.ndarray | None = None,
    reproj_threshold_m: float | np.ndarray | None = None,
    min_views: int = 2,
    weight_power: float = DEFAULT_WEIGHT_POWER,
    error_model: str = "relative",
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`triangulate_robust`'s ``points_world`` and ``valid`` only (same arguments, same values).

    Skips the per-view reprojection errors, and the pixel scale where the gate and the
    refit do not need it (the default depth-scaled gate with the relative model).

    Returns:
        points_world: (N, 3) metres, NaN where not valid; valid: (N,) bool.
    """
    fit = _robust_fit(
        points_norm, projections, weights, pixel_scale, conf_threshold, reproj_threshold_px, reproj_threshold_m,
        min_views, weight_power, error_model, need_pixels=False,
    )  # fmt: skip
    return np.where(fit.valid[:, None], fit.points, np.nan), fit.valid


class _RobustFit(NamedTuple):
    """Internals of one robust fit shared by the public functions (N points, V views)."""

    points: np.ndarray  # (N, 3) final fit (any value where not valid)
    inliers: np.ndarray  # (N, V) views of the final fit
    valid: np.ndarray  # (N,)
    camera_points: np.ndarray  # (N, 1, V, 3) the point in every view's optical frame
    usable: np.ndarray  # (N, V)
    x: np.ndarray  # (N, V, 2) input points
    J: np.ndarray | None  # (N, V, 2, 2) pixel Jacobians (None where not needed)


def _robust_fit(
    points_norm: np.ndarray,
    projections: np.ndarray,
    weights: np.ndarray,
    pixel_scale: Sequence[Camera] | np.ndarray | float,
    conf_threshold: float,
    reproj_threshold_px: float | np.ndarray | None,
    reproj_threshold_m: float | np.ndarray | None,
    min_views: int,
    weight_power: float,
    error_model: str,
    *,
    need_pixels: bool,
) -> _RobustFit:
    """Checks the arguments and runs :func:`triangulate_robust`'s steps 1-4 (see there)."""
    x = np.asarray(points_norm, dtype=np.float64)
    if x.ndim != 3 or x.shape[-1] != 2:
        raise ValueError(f"points_norm: expected (N, V, 2), got {x.shape}")
    n, v = x.shape[:2]
    P = np.asarray(projections, dtype=np.float64)
    if P.shape != (v, 3, 4) and P.shape != (n, v, 3, 4):
        raise ValueError(f"projections: expected ({v}, 3, 4) or ({n}, {v}, 3, 4), got {P.shape}")
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n, v):
        raise ValueError(f"weights: expected ({n}, {v}), got {w.shape}")
    if min_views < 2:
        raise ValueError(f"min_views must be at least 2, got {min_views}")
    if error_model not in ("relative", "pixel"):
        raise ValueError(f"error_model: expected 'relative' or 'pixel', got {error_model!r}")
    if reproj_threshold_px is not None and reproj_threshold_m is not None:
        raise ValueError("give reproj_threshold_px or reproj_threshold_m, not both")
    metric = reproj_threshold_px is None
    gate_name = "reproj_threshold_m" if metric else "reproj_threshold_px"
    gate = (
        reproj_threshold_px
        if not metric
        else DEFAULT_REPROJ_THRESHOLD_M
        if reproj_threshold_m is None
        else reproj_threshold_m
    )
    gate_arr = np.asarray(gate, dtype=np.float64)
    if gate_arr.ndim == 0:  # a scalar gate broadcasts as is (same comparisons, fewer copies)
        thr: np.ndarray | float = float(gate_arr)
        thr_h: np.ndarray | float = thr
        if not thr > 0:
            raise ValueError(f"{gate_name} must be positive")
    else:
        try:
            thr = np.broadcast_to(gate_arr, (n, v))
        except ValueError:
            shape = np.shape(gate)
            raise ValueError(
                f"{gate_name}: expected a scalar or shape broadcastable to ({n}, {v}), got {shape}"
            ) from None
        if not np.all(thr > 0):
            raise ValueError(f"{gate_name} must be positive")
        thr_h = thr[:, None, :]
    J = _pixel_jacobians(pixel_scale, n, v) if (need_pixels or not metric or error_model == "pixel") else None
    idx = np.arange(n)

    usable = np.isfinite(x[..., 0]) & np.isfinite(x[..., 1]) & np.isfinite(w) & (w >= conf_threshold)
    if not conf_threshold > 0:  # (else implied by the threshold)
        usable &= w > 0
    xs = np.where(usable[..., None], x, 0.0)
    # Per-view DLT rows (N, V, 2, 4), residual = depth * normalised reprojection offset, and their
    # Gram matrices (N, V, 4, 4): a fit weights view v by a scalar c_v and minimises X_h^T (sum c_v G_v) X_h.
    P2 = P[..., 2, :]
    r1 = xs[..., 0:1] * P2 - P[..., 0, :]  # (N, V, 4)
    r2 = xs[..., 1:2] * P2 - P[..., 1, :]
    G = r1[..., :, None] * r1[..., None, :] + r2[..., :, None] * r2[..., None, :]  # (N, V, 4, 4)
    G16 = G.reshape(n, v, 16)
    if weight_power == 1.0:  # (w ** 1.0 == w)
        wp = np.where(usable, w, 0.0)
    else:
        wp = np.where(usable, w, 0.0) ** weight_power if weight_power else usable.astype(np.float64)
        wp = np.where(usable, wp, 0.0)
    # Unit-row (angular error x depth) weights: |x r3 - r1|^2 = 1 + x^2 for an orthonormal R.
    unit = np.where(usable, 1.0 / (1.0 + (xs * xs).sum(axis=-1)), 0.0)  # (N, V)
    c_rel = wp * wp * unit

    # Hypotheses: every view pair (unweighted), then all usable views (weighted); S: (H, V) selection.
    pairs, S, S_t, need = _hypotheses(v)
    n_pairs = len(pairs)
    c_hyp = S[None] * unit[:, None, :]  # (N, H, V)
    c_hyp[:, n_pairs] = c_rel
    X_h, ok_h = _solve_gram(np.matmul(c_hyp, G16).reshape(n, len(S), 4, 4))  # (N, H, 3)
    ok_h &= np.matmul(usable.astype(np.float64), S_t) >= need  # a pair's two views usable; all-view: 3 or more
    X_h = np.where(ok_h[..., None], X_h, 0.0)
    reproject = _reprojector(P)
    err = _fit_errors(reproject(X_h), x, J, usable, metric)  # (N, H, V); only usable views are read
    trunc = np.minimum(err if metric else np.where(np.isnan(err), np.inf, err), thr_h)  # metric errors: never NaN
    cost = np.where(usable[:, None], trunc * trunc, 0.0).sum(axis=-1)
    cost = np.where(ok_h, cost, np.inf)
    best = np.argmin(cost, axis=1)
    has_hyp = np.isfinite(cost.min(axis=1))  # (the cost of ``best``)
    inliers = usable & (err[idx, best] < thr)  # NaN compares False
    # Too few inliers: keep the winning hypothesis' own views (a pair, or all usable views).
    own = (S[best] > 0) & usable
    few = inliers.sum(axis=1) < min_views
    inliers = np.where(few[:, None], own, inliers) & has_hyp[:, None]

    if error_model == "relative":
        X = _solve_weighted(np.where(inliers, c_rel, 0.0), G16)
    else:
        X = _refit_pixel(G, wp * wp * _pixel_scale_sq(J), P, inliers, X_h[idx, best])
    # Re-select inliers with the refitted point, then refit once more.
    err1 = _fit_errors(reproject(np.where(np.isfinite(X), X, 0.0)[:, None]), x, J, usable, metric)[:, 0]
    again = usable & (err1 < thr)
    again = np.where((again.sum(axis=1) >= min_views)[:, None], again, inliers) & has_hyp[:, None]
    if (again != inliers).any():
        inliers = again
        if error_model == "relative":
            X = _solve_weighted(np.where(inliers, c_rel, 0.0), G16)
        else:
            X = _refit_pixel(G, wp * wp * _pixel_scale_sq(J), P, inliers, X)

    finite = np.isfinite(X).all(axis=1)
    cam = reproject(np.where(finite[:, None], X, 0.0)[:, None])  # (N, 1, V, 3)
    in_front = (~inliers | (cam[:, 0, :, 2] > 0)).all(axis=1)
    valid = has_hyp & (inliers.sum(axis=1) >= min_views) & finite & in_front
    return _RobustFit(X, inliers, valid, cam, usable, x, J)


def _pixel_scale_sq(J: np.ndarray) -> np.ndarray:
    """(N, V) squared pixel scale ``|det K[:2, :2]|``."""
    return np.abs(J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0])


def _refit_pixel(G: np.ndarray, cw: np.ndarray, P: np.ndarray, inliers: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Pixel-residual refit of ``X (N, 3)``: view rows scale by ``w_v f_v / depth_v`` (Gram by its square)."""
    for _ in range(2):
        depth = _reproject(P, np.where(np.isfinite(X), X, 0.0)[:, None])[:, 0, :, 2]  # (N, V)
        good = inliers & (depth > 1e-9)
        c = np.where(good, cw / np.where(good, depth * depth, 1.0), 0.0)
        X = _solve_gram(np.einsum("nv,nvij->nij", c, G))[0]
    return X


#: Name used by ``rumpl_ros.model.features`` (same function).
triangulate_robust_normalized = triangulate_robust


class PixelTriangulation(NamedTuple):
    """Result of :func:`triangulate_pixels` for P persons, V views and J joints.

    Attributes:
        points_world: (P, J, 3) metres; NaN where not valid.
        valid: (P, J) bool.
        reprojection_error_px: (P, J) mean raw-pixel reprojection error over the
            inlier views (projected through each camera's distortion model, unless
            ``exact_errors=False``).
        inliers: (P, J, V) bool, views used.
        num_views: (P, J) int, number of inlier views.
        view_error_px: (P, J, V) raw-pixel reprojection error in every usable view (NaN elsewhere).
    """

    points_world: np.ndarray
    valid: np.ndarray
    reprojection_error_px: np.ndarray
    inliers: np.ndarray
    num_views: np.ndarray
    view_error_px: np.ndarray


def triangulate_pixels(
    cameras: Sequence[Camera],
    pixels: np.ndarray,
    confidence: np.ndarray,
    *,
    exact_errors: bool = True,
    normalize: Callable[[Sequence[Camera], np.ndarray], np.ndarray] = pixels_to_normalized_many,
    **robust_options: float | str | np.ndarray,
) -> PixelTriangulation:
    """Undistort raw keypoints and triangulate each person's joints with :func:`triangulate_robust`.

    Args:
        cameras: the V cameras, in the view order of ``pixels``.
        pixels: (P, V, J, 2) raw pixel coordinates (NaN = missing).
        confidence: (P, V, J) keypoint confidences (0 = missing).
        exact_errors: report errors by projecting through each camera's
            distortion model (else the focal-scaled undistorted errors, faster).
        normalize: the undistortion, ``pixels_to_normalized_many`` or a function with its
            signature and values (``model.preprocessing.select().normalize``: the C kernel).
        **robust_options: keyword options of :func:`triangulate_robust`
            (``conf_threshold``, ``reproj_threshold_m`` or ``reproj_threshold_px``,
            ``min_views``, ``weight_power``, ``error_model``); a per-view threshold
            array must have shape (P * J, V) (persons major, then joints).

    Returns:
        :class:`PixelTriangulation`.
    """
    px = np.asarray(pixels, dtype=np.float64)
    if px.ndim != 4 or px.shape[-1] != 2:
        raise ValueError(f"pixels: expected (P, V, J, 2), got {px.shape}")
    p, v, j, _ = px.shape
    if len(cameras) != v:
        raise ValueError(f"pixels has {v} views but {len(cameras)} cameras were given")
    conf = np.asarray(confidence, dtype=np.float64)
    if conf.shape != (p, v, j):
        raise ValueError(f"confidence: expected ({p}, {v}, {j}), got {conf.shape}")
    norm = np.swapaxes(normalize(cameras, np.swapaxes(px, 0, 1)), 0, 1)  # (P, V, J, 2)
    proj = np.stack([cam.projection_matrix for cam in cameras])
    flat_norm = norm.transpose(0, 2, 1, 3).reshape(p * j, v, 2)
    flat_conf = conf.transpose(0, 2, 1).reshape(p * j, v)
    res = triangulate_robust(flat_norm, proj, flat_conf, list(cameras), **robust_options)
    pts = res.points_world.reshape(p, j, 3)
    inl = res.inliers.reshape(p, j, v)
    num = res.num_views.reshape(p, j)
    valid = res.valid.reshape(p, j)
    view_err = res.view_error_px.reshape(p, j, v)
    if exact_errors:
        usable = np.isfinite(view_err)
        view_err = np.full((p, j, v), np.nan)
        for i, cam in enumerate(cameras):
            proj_px, _ = project_points_world(cam, pts)
            view_err[..., i] = np.where(usable[..., i], np.linalg.norm(proj_px - px[:, i], axis=-1), np.nan)
        mean_err = np.where(inl, view_err, 0.0).sum(axis=-1) / np.maximum(num, 1)
        err = np.where(valid, mean_err, np.nan)
    else:
        err = res.reprojection_error_px.reshape(p, j)
    return PixelTriangulation(
        points_world=pts,
        valid=valid,
        reprojection_error_px=err,
        inliers=inl,
        num_views=num,
        view_error_px=view_err,
    )
