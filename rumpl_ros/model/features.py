"""Model inputs from world rays: starting estimate, recentring and ray features.

Shared by training and the runtime ``Lifter`` so that both see exactly the same
inputs. All arrays are numpy, world frame (REP-103, z up), metres.

Per (view, joint) ray features, in the recentred frame (world minus ``centre``),
with positions divided by ``POSITION_SCALE_M``:

====  =====================================================================
dims  feature
====  =====================================================================
0-2   unit ray direction ``d`` (camera -> point)
3-5   camera centre ``o``
6-8   Plücker moment ``o x d``
9-11  perpendicular offset from the starting estimate of the joint to the ray,
      ``asinh(offset_m / OFFSET_SCALE_M)`` (centimetre resolution, outliers compressed)
12    depth of the starting estimate along the ray
13    1 if the joint has a triangulated starting estimate, else 0
====  =====================================================================

The starting estimate of a joint is its robust triangulation where at least two
views agree; for a joint seen by one view, the point of its ray nearest to the
person centre (a single-ray guess); else the centre itself.

``build_inputs`` is the reference implementation (numpy only). The C kernel
``rumpl_ros.native.lift_prep`` computes its default path; ``model.preprocessing.select``
chooses between the two.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from rumpl_ros.geometry.triangulation import triangulate_robust_points

__all__ = ["OFFSET_SCALE_M", "POSITION_SCALE_M", "LifterInputs", "build_inputs", "default_triangulator"]

#: Positions (metres) are divided by this before entering the network.
POSITION_SCALE_M = 4.0
#: Unit of the ray-offset features (metres), before ``asinh`` compression.
OFFSET_SCALE_M = 0.02
#: Assumed body height (metres) for the single-view centre guess.
_BODY_HEIGHT_M = 1.6

#: (points_norm (N,V,2), projections (N,V,3,4), weights (N,V), focal_px (N,V)) -> (points (N,3), valid (N,))
Triangulator = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


class LifterInputs(NamedTuple):
    """Network inputs for a batch of B persons with up to V views.

    Attributes:
        ray_features: (B, V, J, 14) float32, see the module docstring.
        confidence: (B, V, J) float32.
        token_mask: (B, V, J) bool, observation exists.
        init_joints: (B, J, 3) float32 starting estimate, recentred and scaled.
        init_state: (B, J, 2) float32 flags [triangulated, single-ray guess].
        centre_world: (B, 3) float64 recentring shift, world metres.
        triangulated_world: (B, J, 3) float64 the robust triangulation (NaN where invalid).
        observed: (B, J) bool, seen by at least one view.
    """

    ray_features: np.ndarray
    confidence: np.ndarray
    token_mask: np.ndarray
    init_joints: np.ndarray
    init_state: np.ndarray
    centre_world: np.ndarray
    triangulated_world: np.ndarray
    observed: np.ndarray


def default_triangulator(
    points_norm: np.ndarray, projections: np.ndarray, weights: np.ndarray, focal_px: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The project's robust triangulation baseline (geometry core) with its default settings.

    ``projections`` may also be (V, 3, 4), shared by all N points (one person).
    """
    return triangulate_robust_points(points_norm, projections, weights, focal_px)


def _single_view_centre(dirs: np.ndarray, origins: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Centre guess for persons without triangulated joints: mean ray at a size-based depth.

    Args:
        dirs: (B, V, J, 3); origins: (B, V, 3); mask: (B, V, J).
    Returns:
        (B, 3) world metres (NaN where no ray at all).
    """
    b = dirs.shape[0]
    out = np.full((b, 3), np.nan)
    counts = mask.sum(axis=2)  # (B, V)
    best_view = np.argmax(counts, axis=1)
    for i in np.flatnonzero(counts.max(axis=1) > 0):
        v = best_view[i]
        d = dirs[i, v][mask[i, v]]
        mean_dir = d.mean(axis=0)
        mean_dir /= max(np.linalg.norm(mean_dir), 1e-9)
        extent = float(np.arccos(np.clip(d @ d.T, -1.0, 1.0)).max()) if len(d) > 1 else 0.0
        depth = _BODY_HEIGHT_M / max(extent, 0.05)
        out[i] = origins[i, v] + min(depth, 30.0) * mean_dir
    return out


def build_inputs(
    ray_dirs: np.ndarray,
    cam_centres: np.ndarray,
    confidence: np.ndarray,
    joint_mask: np.ndarray,
    points_norm: np.ndarray,
    projections: np.ndarray,
    focal_px: np.ndarray,
    *,
    triangulator: Triangulator | None = None,
) -> LifterInputs:
    """Build recentred network inputs.

    Args:
        ray_dirs: (B, V, J, 3) unit world directions (anything where masked).
        cam_centres: (B, V, 3) camera centres, world metres.
        confidence: (B, V, J) in [0, 1].
        joint_mask: (B, V, J) bool, True where observed.
        points_norm: (B, V, J, 2) undistorted normalised points (for triangulation).
        projections: (B, V, 3, 4) world-to-normalised ``[R | t]``.
        focal_px: (B, V) focal length in pixels (pixel scale of reprojection errors).
        triangulator: override of the starting-estimate triangulation.

    Returns:
        ``LifterInputs``.

    The reference implementation: ``model.preprocessing.select().build_inputs`` gives the
    same values (to rounding) through the C kernel where it is built.
    """
    tri = triangulator or default_triangulator
    dirs = np.asarray(ray_dirs, dtype=np.float64)
    b, v, j, _ = dirs.shape
    mask = np.asarray(joint_mask, dtype=bool)
    conf = np.where(mask, np.asarray(confidence, dtype=np.float64), 0.0)
    if not np.isfinite(dirs).all():  # (the runtime's rays are finite: skip the copy)
        dirs = np.nan_to_num(dirs)
    dirs = np.where(mask[..., None], dirs, 0.0)
    origins = np.asarray(cam_centres, dtype=np.float64)

    pn = np.asarray(points_norm, dtype=np.float64).transpose(0, 2, 1, 3).reshape(b * j, v, 2)
    proj = np.asarray(projections, dtype=np.float64)
    if b == 1 and triangulator is None:  # one person: the views' matrices are shared by all joints
        proj = proj[0]
    else:
        proj = np.broadcast_to(proj[:, None], (b, j, v, 3, 4)).reshape(b * j, v, 3, 4)
    w = conf.transpose(0, 2, 1).reshape(b * j, v)
    focal_pv = np.asarray(focal_px, dtype=np.float64)
    if b == 1 and triangulator is None:  # one person: (V,) focal lengths shared by all joints
        focal = focal_pv[0]
    elif b == 1:
        focal = np.broadcast_to(focal_pv[0], (j, v))
    else:
        focal = np.broadcast_to(focal_pv[:, None], (b, j, v)).reshape(b * j, v)
    tri_pts, tri_valid = tri(pn, proj, w, focal)
    tri_pts = tri_pts.reshape(b, j, 3)
    tri_valid = tri_valid.reshape(b, j)
    if triangulator is not None:  # (the default's valid points are finite)
        tri_valid = tri_valid & np.isfinite(tri_pts).all(axis=-1)

    # Recentring: confidence-weighted mean of triangulated joints (weight = min confidence over views).
    conf_min = np.where(mask, conf, np.inf).min(axis=1)
    conf_min = np.where(np.isfinite(conf_min), conf_min, 0.0)
    wj = np.where(tri_valid, conf_min + 1e-6, 0.0)
    wsum = wj.sum(axis=1)
    tri_finite = np.where(tri_valid[..., None], tri_pts, 0.0)  # valid points are finite
    centre = np.matmul(wj[:, None, :], tri_finite)[:, 0] / np.maximum(wsum, 1e-12)[:, None]
    no_tri = wsum <= 0
    if no_tri.any():
        centre[no_tri] = _single_view_centre(dirs[no_tri], origins[no_tri], mask[no_tri])
    if not np.isfinite(centre).all():  # no ray at all (or overflow)
        centre = np.nan_to_num(centre)

    o = (origins - centre[:, None, :]) / POSITION_SCALE_M  # (B, V, 3)
    o_b = o[:, :, None, :]  # (B, V, 1, 3), broadcast over joints
    observed = mask.any(axis=1)
    single = observed & ~tri_valid
    # Single-ray guess: nearest point to the centre (0) on the most confident ray.
    best = np.argmax(conf, axis=1)  # (B, J)
    persons = np.arange(b)[:, None]
    d_best = dirs[persons, best, np.arange(j)[None, :]]  # (B, J, 3)
    o_best = o[persons, best]
    guess = o_best - (o_best * d_best).sum(axis=-1, keepdims=True) * d_best
    init = np.where(tri_valid[..., None], (tri_finite - centre[:, None, :]) / POSITION_SCALE_M, 0.0)
    init = np.where(single[..., None], guess, init)

    # Features, written straight into the float32 array (same rounding as a float64 -> float32 cast).
    feats = np.empty((b, v, j, 14), dtype=np.float32)
    feats[..., 0:3] = dirs
    feats[..., 3:6] = o_b
    ox, oy, oz = o_b[..., 0], o_b[..., 1], o_b[..., 2]
    dx, dy, dz = dirs[..., 0], dirs[..., 1], dirs[..., 2]
    feats[..., 6] = oy * dz - oz * dy  # Plücker moment o x d (as np.cross)
    feats[..., 7] = oz * dx - ox * dz
    feats[..., 8] = ox * dy - oy * dx
    along = ((init[:, None, :, :] - o_b) * dirs).sum(axis=-1, keepdims=True)  # depth of the estimate on the ray
    foot = o_b + along * dirs
    feats[..., 9:12] = np.arcsinh((foot - init[:, None, :, :]) * (POSITION_SCALE_M / OFFSET_SCALE_M))
    feats[..., 12:13] = along
    feats[..., 13] = tri_valid[:, None, :]
    feats[~mask] = 0.0
    state = np.empty((b, j, 2), dtype=np.float32)
    state[..., 0] = tri_valid
    state[..., 1] = single
    return LifterInputs(
        ray_features=feats,
        confidence=conf.astype(np.float32),
        token_mask=mask,
        init_joints=init.astype(np.float32),
        init_state=state,
        centre_world=centre,
        triangulated_world=np.where(tri_valid[..., None], tri_pts, np.nan),
        observed=observed,
    )
