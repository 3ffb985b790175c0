"""Multi-person cross-view association: group per-view 2D persons into people by ray geometry.

Drop-in for ``association.associate_single`` (bind the cameras, e.g. with
``MultiViewAssociator``, and ``LiftingPipeline`` takes it as its ``associate``).
Method, parameters and measured numbers: ``docs/multi-person.md``.

1. **Detections.** Every 2D person of every calibrated view with at least
   ``min_keypoints`` keypoints (confidence >= ``min_confidence``) becomes a
   detection; its keypoints are undistorted and turned into world rays
   (``geometry.pixels_to_rays_world``).
2. **Pair cost.** For two detections in different cameras: the confidence-weighted
   median, over the joints both see, of the closest-approach distance between the
   two rays of that joint, in metres. Rays are half-lines, so rays that would
   meet behind a camera do not match. With ``allow_flip`` the cost against the
   second detection's left/right-mirrored joints is computed too and the smaller
   kept (a detector that swaps a person's sides in one view does not split that
   person). Pairs sharing fewer than ``min_common_joints`` joints have no cost
   (unknown): they neither link nor veto.
3. **Global grouping.** Agglomerative clustering over all cameras at once: start
   with one cluster per detection; repeatedly merge the two clusters with the
   smallest mean pair cost, provided (a) no camera appears twice, (b) every known
   pair cost between them is at most ``max_ray_distance_m`` (complete-linkage
   gate), (c) at least one pair cost is known. Then single detections move between
   clusters while that lowers the summed ``cost - max_ray_distance_m`` of the
   pairs inside clusters (same constraints): this undoes a two-view "ghost" (views
   of two different people whose rays happen to nearly meet) that merged first.
4. **Track-id hints.** Detections whose (camera, detector track id) share a hint
   label have their pair cost lowered by ``track_hint_bonus_m`` for the ranking
   only; the gate always uses the geometric cost, so a hint never groups
   inconsistent detections.
5. **Two-view ghosts.** With ``ghost_check`` every person the grouping returns with
   exactly two views is triangulated from them (midpoints of the closest approach of
   each joint's rays) and rejected when that skeleton is not a person: its size (median
   bone length over a reference adult's) outside ``bone_scale_range``, or, with
   ``floor_z_m`` set (a height along the world's up), every ankle it has off the floor by more than
   ``floor_band_m``. Two views of different people whose rays nearly meet triangulate
   to a scaled copy of a person, floating above or sunk below the floor. The rejected
   pair is vetoed and the grouping redone (up to ``max_ghost_rounds`` times), so its
   two detections can join their real people; a pair still rejected then is dropped.
   People with three or more views are not judged (the third view confirms them);
   pairs whose rays are nearly parallel (cameras side by side) are not judged either.
6. Clusters seen by fewer than ``min_views`` cameras (false detections, persons
   seen by one camera) are left unassigned.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from rumpl_ros.geometry import Camera, normalized_to_directions_world, pixels_to_normalized
from rumpl_ros.geometry.projection import CameraBatch
from rumpl_ros.model import preprocessing
from rumpl_ros.skeleton import COCO17_FLIP, NUM_JOINTS
from rumpl_ros.types import Detections2D

from .association import Association
from .errors import PipelineError

__all__ = [
    "DEFAULT_MAX_RAY_DISTANCE_M",
    "GhostCheck",
    "MultiViewAssociator",
    "PairCosts",
    "ViewRays",
    "associate_multi",
    "pair_costs",
    "ray_distances",
    "two_view_implausible",
    "view_rays",
    "view_rays_many",
]

#: Default gate on the pair cost (median closest-approach distance of corresponding rays), metres.
#: Correct pairs under the calibrated detector error model: median 2.5 cm, p99 7 cm; pairs of
#: different people fall below it in 15 % of cases, which the global grouping sorts out (docs/multi-person.md).
DEFAULT_MAX_RAY_DISTANCE_M = 0.15

_PARALLEL_EPS = 1e-9

#: Bones judged by the ghost check and their length for a 1.75 m adult, metres: upper arms, forearms,
#: thighs, shins, shoulder and hip width, torso sides.
_GHOST_BONES = np.array([(5, 7), (6, 8), (7, 9), (8, 10), (11, 13), (12, 14), (13, 15), (14, 16), (5, 6), (11, 12),
                         (5, 11), (6, 12)])
_GHOST_BONE_LENGTHS_M = np.array([0.29, 0.29, 0.26, 0.26, 0.43, 0.43, 0.43, 0.43, 0.37, 0.22, 0.50, 0.50])
_ANKLES = np.array([15, 16])
#: A pair cost for vetoed pairs: known and far above any gate, but finite (sums stay finite), metres.
_VETO_COST_M = 1e3
#: Low key bits that carry the column in ``_argsort_rows`` (rows of up to 32 values).
_INDEX_BITS = 5
#: The bit pattern of +inf read as an int64.
_INF_KEY = int(np.array(np.inf).view(np.int64))


@dataclass(frozen=True)
class GhostCheck:
    """Plausibility of the skeleton a pair of views triangulates to (step 5 of the module docstring).

    Attributes:
        bone_scale_range: (low, high) allowed median ratio of the pair's bone lengths to a 1.75 m
            adult's; (0.65, 1.45) is about 1.15 m to 2.5 m tall.
        floor_z_m: height of the floor along ``up`` (metres; the world z of the floor in a z-up
            world), or ``None`` to skip the floor test.
        floor_band_m: (below, above) band around the floor, metres: a skeleton none of whose
            triangulated ankles is in it is rejected (one without ankles is not judged by the floor).
        min_bones: bones the pair must measure to be judged (else it passes).
        max_parallel_cos: pairs whose median ray-angle cosine exceeds this (rays within about 10
            degrees) are not judged: their depth, so their size, is too uncertain.
        up: unit up direction of the world frame (``LiftingPipeline`` keeps it at its
            ``world_up`` estimate).
    """

    bone_scale_range: tuple[float, float] = (0.65, 1.45)
    floor_z_m: float | None = None
    floor_band_m: tuple[float, float] = (-0.25, 0.3)
    min_bones: int = 3
    max_parallel_cos: float = 0.985
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        lo, hi = self.bone_scale_range
        if not 0 < lo < hi:
            raise PipelineError(f"GhostCheck.bone_scale_range: expected 0 < low < high, got {self.bone_scale_range}")
        if not self.floor_band_m[0] < self.floor_band_m[1]:
            raise PipelineError(f"GhostCheck.floor_band_m: expected below < above, got {self.floor_band_m}")


def two_view_implausible(points_m: np.ndarray, cos_angle: np.ndarray, check: GhostCheck) -> np.ndarray:
    """Which two-view triangulated skeletons are not a person (see ``GhostCheck``).

    Args:
        points_m: (M, 17, 3) triangulated joints of M pairs, world metres (NaN where not both views have it).
        cos_angle: (M, 17) cosine of the angle between the two rays of each joint (NaN where missing).
        check: thresholds.

    Returns:
        (M,) True where the pair's skeleton is implausible.
    """
    pts = np.asarray(points_m, dtype=np.float64)
    length = np.linalg.norm(pts[:, _GHOST_BONES[:, 0]] - pts[:, _GHOST_BONES[:, 1]], axis=-1)  # (M, B)
    ratio = length / _GHOST_BONE_LENGTHS_M
    ok = np.isfinite(ratio)
    n = ok.sum(axis=1)
    srt = np.sort(np.where(ok, ratio, np.inf), axis=1)
    rows = np.arange(len(pts))
    lo_i, hi_i = np.maximum((n - 1) // 2, 0), np.maximum(n // 2, 0)
    with np.errstate(invalid="ignore"):
        scale = 0.5 * (srt[rows, np.minimum(lo_i, srt.shape[1] - 1)] + srt[rows, np.minimum(hi_i, srt.shape[1] - 1)])
        cos = np.where(np.isfinite(cos_angle), np.abs(cos_angle), np.inf)
    srt_c = np.sort(cos, axis=1)
    n_c = np.isfinite(cos).sum(axis=1)
    median_cos = srt_c[rows, np.minimum(np.maximum((n_c - 1) // 2, 0), srt_c.shape[1] - 1)]
    judged = (n >= check.min_bones) & (median_cos <= check.max_parallel_cos)
    low, high = check.bone_scale_range
    bad = judged & ((scale < low) | (scale > high))
    if check.floor_z_m is not None:
        height = pts[:, _ANKLES] @ np.asarray(check.up, dtype=np.float64) - check.floor_z_m  # (M, 2), NaN: missing
        below, above = check.floor_band_m
        with np.errstate(invalid="ignore"):
            on_floor = ((height >= below) & (height <= above)).any(axis=1)
        bad |= judged & np.isfinite(height).any(axis=1) & ~on_floor
    return bad


def ray_distances(
    origins_a: np.ndarray, dirs_a: np.ndarray, origins_b: np.ndarray, dirs_b: np.ndarray
) -> np.ndarray:
    """Closest-approach distance between pairs of rays (half-lines), batched.

    For rays ``a(s) = o_a + s d_a`` and ``b(t) = o_b + t d_b`` with ``s, t >= 0``
    and unit ``d``, minimises ``|a(s) - b(t)|``. With ``w = o_a - o_b``,
    ``c = d_a . d_b``, ``p = d_a . w``, ``q = d_b . w`` the unconstrained minimum
    is ``s = (c q - p) / (1 - c^2)``, ``t = (q - c p) / (1 - c^2)``; when it lies
    behind either origin the minimum is on a boundary (``s = 0, t = max(q, 0)``
    or ``t = 0, s = max(-p, 0)``), whichever is closer.

    Args:
        origins_a: (..., 3) ray origins, world metres (broadcast against ``dirs_a``).
        dirs_a: (..., 3) unit directions.
        origins_b: (..., 3) ray origins.
        dirs_b: (..., 3) unit directions.

    Returns:
        (...) distances, metres; NaN where a direction is NaN.

    Example:
        >>> o = np.zeros(3); d = np.array([1.0, 0, 0])
        >>> float(ray_distances(o, d, np.array([1.0, 1, 0]), np.array([0, 0, 1.0])))
        1.0
    """
    da = np.asarray(dirs_a, dtype=np.float64)
    db = np.asarray(dirs_b, dtype=np.float64)
    for name, arr in (("origins_a", origins_a), ("dirs_a", da), ("origins_b", origins_b), ("dirs_b", db)):
        if np.shape(arr)[-1:] != (3,):
            raise ValueError(f"{name}: expected shape (..., 3), got {np.shape(arr)}")
    w = np.asarray(origins_a, dtype=np.float64) - np.asarray(origins_b, dtype=np.float64)
    c = np.sum(da * db, axis=-1)
    p = np.sum(da * w, axis=-1)
    q = np.sum(db * w, axis=-1)
    denom = 1.0 - c * c
    parallel = denom < _PARALLEL_EPS
    safe = np.where(parallel, 1.0, denom)
    s = np.where(parallel, 0.0, (c * q - p) / safe)
    t = np.where(parallel, q, (q - c * p) / safe)

    def dist(s_: np.ndarray, t_: np.ndarray) -> np.ndarray:
        return np.linalg.norm(w + s_[..., None] * da - t_[..., None] * db, axis=-1)

    inside = dist(s, t)
    edge_a = dist(np.zeros_like(s), np.maximum(q, 0.0))
    edge_b = dist(np.maximum(-p, 0.0), np.zeros_like(t))
    with np.errstate(invalid="ignore"):
        return np.where((s >= 0) & (t >= 0), inside, np.minimum(edge_a, edge_b))


def _argsort_rows(values: np.ndarray) -> np.ndarray:
    """``np.argsort(values, axis=-1)`` of (R, C) floats without NaN; the same permutation wherever a row has no ties.

    A non-negative float orders as its bit pattern read as an int64, so each value's key is that pattern
    with the low ``_INDEX_BITS`` bits replaced by its column, and one ``np.sort`` of the keys sorts the row
    and carries the columns along. Rows where two finite keys agree above those bits (a tie, or values a
    few ulp apart) or that hold a negative value are argsorted directly; ``inf`` values come last, in
    column order.
    """
    cols = values.shape[1]
    if cols > 1 << _INDEX_BITS:
        return np.argsort(values, axis=-1)
    keys = (values + 0.0).view(np.int64)  # + 0.0 turns -0.0 into 0.0
    keys &= np.int64(-1 << _INDEX_BITS)
    keys |= np.arange(cols)
    keys.sort(axis=-1)
    near = ((keys[:, 1:] ^ keys[:, :-1]) < 1 << _INDEX_BITS) & (keys[:, 1:] < _INF_KEY)
    redo = np.union1d(np.flatnonzero(near) // (cols - 1), np.flatnonzero(keys[:, 0] < 0))
    order = keys & np.int64((1 << _INDEX_BITS) - 1)
    if redo.size:
        order[redo] = np.argsort(values[redo], axis=-1)
    return order


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Row-wise weighted median: (M, J) values and weights -> (M,); weight 0 excludes; NaN where all are 0.

    The lower weighted median: the first sorted value whose cumulative weight (summed in sorted order)
    reaches half the total. Values must not be NaN where their weight is positive.
    """
    rows, cols = values.shape
    v = np.where(weights > 0, values, np.inf)
    flat = _argsort_rows(v)
    flat += np.arange(0, rows * cols, cols)[:, None]  # (M, J) flat index of each row's k-th smallest value
    by_rank = np.ascontiguousarray(np.take(weights, flat).T)  # (J, M) weights in sorted order
    cum = by_rank  # running sum over the sorted values, in place
    for k in range(1, cols):
        cum[k] += cum[k - 1]
    total = cum[-1]
    rank = np.minimum((cum < 0.5 * total).sum(axis=0), cols - 1)
    picked = np.take(flat, np.arange(rows) * cols + rank)
    return np.where(total > 0, np.take(v, picked), np.nan)


class ViewRays(NamedTuple):
    """The undistorted keypoints of every 2D person of one view and their world rays.

    Computed once per view and set (``view_rays``) and shared by the association and
    the lifter's inputs (``LiftingPipeline``), so keypoints are undistorted once.

    Attributes:
        points_norm: (P, 17, 2) undistorted normalised optical coordinates (NaN where missing).
        dirs_world: (P, 17, 3) unit world ray directions, camera -> point (NaN where missing).
    """

    points_norm: np.ndarray
    dirs_world: np.ndarray


def view_rays(camera: Camera, det: Detections2D) -> ViewRays:
    """``ViewRays`` of a view's detections (``geometry.pixels_to_normalized`` + ``normalized_to_directions_world``)."""
    xy = pixels_to_normalized(camera, det.pixels)
    return ViewRays(xy, normalized_to_directions_world(camera, xy))


def view_rays_many(cameras: Sequence[Camera], dets: Sequence[Detections2D], batch: CameraBatch | None = None
                   ) -> list[ViewRays]:
    """``view_rays`` of several views at once: one ``preprocessing.select().normalize`` call, the same values.

    Args:
        cameras: the C views' cameras.
        dets: their detections (any number of persons each).
        batch: ``CameraBatch(cameras)`` to reuse across calls (built here when None).

    Returns:
        One ``ViewRays`` per view, in order.
    """
    c = len(cameras)
    sizes = [d.num_persons for d in dets]
    most = max(sizes, default=0)
    if c == 0 or most == 0:
        return [ViewRays(np.zeros((n, NUM_JOINTS, 2)), np.zeros((n, NUM_JOINTS, 3))) for n in sizes]
    px = np.full((c, most, NUM_JOINTS, 2), np.nan)
    for i, d in enumerate(dets):
        px[i, :sizes[i]] = d.pixels
    xy = preprocessing.select().normalize(batch if batch is not None else CameraBatch(cameras), px)
    homog = np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)
    rot = np.stack([cam.R for cam in cameras])  # p @ R == (R.T @ p.T).T, as normalized_to_directions_world
    d = np.matmul(homog.reshape(c, -1, 3), rot).reshape(homog.shape)
    with np.errstate(invalid="ignore"):
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return [ViewRays(xy[i, :n], d[i, :n]) for i, n in enumerate(sizes)]


class _Rays(NamedTuple):
    """Rays of the N detections of a set (world frame)."""

    centres: np.ndarray  # (K, 3) camera centres, metres
    cam_of: np.ndarray  # (N,) camera index of each detection
    dirs: np.ndarray  # (N, J, 3) unit directions (0 where missing)
    weights: np.ndarray  # (N, J) keypoint weights, 0 where missing
    flip: np.ndarray | None  # (J,) mirror permutation when flips are allowed


class PairCosts(NamedTuple):
    """Detections of one set and their pairwise costs.

    Attributes:
        cameras: (N,) camera name of each detection.
        indices: (N,) person index of each detection in its view's ``Detections2D``.
        track_ids: (N,) detector track id of each detection (``""`` when none).
        cost_m: (N, N) symmetric pair cost, metres; NaN where unknown (too few
            common joints, same detection); ``inf`` for two detections of one camera.
        rays: the detections' rays (for two-view triangulation); None without detections.
    """

    cameras: tuple[str, ...]
    indices: tuple[int, ...]
    track_ids: tuple[str, ...]
    cost_m: np.ndarray
    rays: _Rays | None = None


def pair_costs(
    views: Mapping[str, Detections2D],
    cameras: Mapping[str, Camera],
    *,
    min_keypoints: int = 3,
    min_confidence: float = 0.1,
    min_common_joints: int = 3,
    allow_flip: bool = True,
    rays: Mapping[str, ViewRays] | None = None,
) -> PairCosts:
    """Detections and their ray-distance pair costs (step 1 and 2 of the module docstring).

    Views whose camera is not in ``cameras`` are skipped.

    Args:
        views: camera name -> detections of one synchronised set.
        cameras: camera name -> calibrated camera.
        min_keypoints: a 2D person is a detection only with this many keypoints.
        min_confidence: keypoints below this confidence are ignored.
        min_common_joints: joints two detections must share for their cost to be known.
        allow_flip: also match against left/right-mirrored joints, keep the smaller cost.
        rays: camera name -> the view's ``ViewRays`` when already computed (else computed here).

    Returns:
        ``PairCosts`` (N detections, ordered by camera name, then person index).
    """
    found = _gather_detections(views, cameras, rays, min_keypoints, min_confidence)
    if found is None:
        return PairCosts((), (), (), np.full((0, 0), np.nan))
    names, indices, tids, (centres, cam_of, dirs, weights) = found
    n = len(names)
    flip = COCO17_FLIP if allow_flip else None
    cost = np.full((n, n), np.nan)
    if n >= 2:
        cost[:] = np.inf
        cost[np.diag_indices(n)] = np.nan
        ia, ib = np.nonzero(np.triu(cam_of[:, None] != cam_of[None, :], k=1))
        if ia.size:
            c = preprocessing.select().pair_costs(centres, cam_of, dirs, weights, ia, ib, min_common_joints, flip)
            cost[ia, ib] = c
            cost[ib, ia] = c
    return PairCosts(names, indices, tids, cost, _Rays(centres, cam_of, dirs, weights, flip))


def _gather_detections(
    views: Mapping[str, Detections2D],
    cameras: Mapping[str, Camera],
    rays: Mapping[str, ViewRays] | None,
    min_keypoints: int,
    min_confidence: float,
) -> tuple[tuple[str, ...], tuple[int, ...], tuple[str, ...], tuple[np.ndarray, ...]] | None:
    """The detections of ``pair_costs`` (step 1), all views at once; None when there are none.

    Returns:
        Camera names, person indices and track ids of the N detections (by camera name, then person
        index), and their rays: (K, 3) camera centres (world metres) of the K views that have detections,
        (N,) camera index, (N, J, 3) unit world directions (0 where missing), (N, J) keypoint weights
        (the confidence, 0 where missing or below ``min_confidence``).
    """
    used = [name for name in sorted(views) if cameras.get(name) is not None and views[name].num_persons > 0]
    if not used:
        return None
    dets = [views[name] for name in used]
    sizes = [det.num_persons for det in dets]
    dirs = np.concatenate([(rays[name] if rays is not None and name in rays else view_rays(cameras[name], det))
                           .dirs_world for name, det in zip(used, dets, strict=True)])  # (P, J, 3)
    conf = np.concatenate([det.confidence for det in dets])  # (P, J)
    conf = np.where(conf >= min_confidence, conf, 0.0)
    ok = np.isfinite(dirs).all(axis=-1) & (conf > 0)
    keep = np.flatnonzero(ok.sum(axis=1) >= max(min_keypoints, 1))
    if keep.size == 0:
        return None
    view_of = np.repeat(np.arange(len(used)), sizes)[keep]
    person = keep - np.cumsum([0, *sizes[:-1]])[view_of]
    views_seen, cam_of = np.unique(view_of, return_inverse=True)
    centres = np.stack([cameras[used[v]].centre_world for v in views_seen.tolist()])
    view_list, person_list = view_of.tolist(), person.tolist()
    names = tuple(used[v] for v in view_list)
    tids = tuple(dets[v].track_ids[i] for v, i in zip(view_list, person_list, strict=True))
    ok = ok[keep]
    return names, tuple(person_list), tids, (centres, cam_of, np.where(ok[..., None], dirs[keep], 0.0),
                                             np.where(ok, conf[keep], 0.0))


def _implausible_pairs(rays: _Rays, ia: np.ndarray, ib: np.ndarray, min_common: int, check: GhostCheck
                       ) -> np.ndarray:
    """(M,) True where the two-view skeleton of the pair ``(ia[m], ib[m])`` fails ``check``."""
    _, mirrored = preprocessing.select().pair_costs(rays.centres, rays.cam_of, rays.dirs, rays.weights, ia, ib,
                                                    min_common, rays.flip, with_variant=True)
    pts, cos = _pair_points(rays.centres, rays.cam_of, rays.dirs, rays.weights, ia, ib, rays.flip, mirrored)
    return two_view_implausible(pts, cos, check)


def _pair_points(
    centres: np.ndarray,
    cam_of: np.ndarray,
    dirs: np.ndarray,
    weights: np.ndarray,
    ia: np.ndarray,
    ib: np.ndarray,
    flip: np.ndarray | None,
    mirrored: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Two-view triangulation of the pairs ``(ia[m], ib[m])``: ((M, J, 3) midpoints, (M, J) ray-angle cosines).

    The midpoint of each joint's closest approach (ray parameters clamped at the camera), world metres,
    NaN where either view lacks the joint; the second detection is taken mirrored (``flip``) where
    ``mirrored`` (the mirrored match gave the pair's cost).
    """
    oa, ob = centres[cam_of[ia]], centres[cam_of[ib]]  # (M, 3)
    da = dirs[ia]  # (M, J, 3)
    db = dirs[ib]
    wa, wb = weights[ia], weights[ib]
    if flip is not None:
        db = np.where(mirrored[:, None, None], db[:, flip], db)
        wb = np.where(mirrored[:, None], wb[:, flip], wb)
    w = (oa - ob)[:, None, :]
    c = np.sum(da * db, axis=-1)
    p = np.sum(da * w, axis=-1)
    q = np.sum(db * w, axis=-1)
    denom = 1.0 - c * c
    safe = np.where(denom < _PARALLEL_EPS, 1.0, denom)
    s = np.maximum(np.where(denom < _PARALLEL_EPS, 0.0, (c * q - p) / safe), 0.0)
    t = np.maximum(np.where(denom < _PARALLEL_EPS, q, (q - c * p) / safe), 0.0)
    pts = 0.5 * (oa[:, None] + s[..., None] * da + ob[:, None] + t[..., None] * db)
    both = (wa > 0) & (wb > 0)
    return np.where(both[..., None], pts, np.nan), np.where(both, c, np.nan)


def _pair_list_costs(
    centres: np.ndarray,
    cam_of: np.ndarray,
    dirs: np.ndarray,
    weights: np.ndarray,
    ia: np.ndarray,
    ib: np.ndarray,
    min_common: int,
    flip: np.ndarray | None,
    with_variant: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """(M,) weighted-median ray distance of the detection pairs ``(ia[m], ib[m])``.

    Args:
        centres: (K, 3) camera centres, world metres.
        cam_of: (N,) camera index of each detection.
        dirs: (N, J, 3) unit ray directions (anything where the weight is 0).
        weights: (N, J) keypoint weights, 0 where missing.
        ia, ib: (M,) detection indices of each pair (different cameras).
        min_common: joints both detections must have, else the cost is NaN.
        flip: (J,) left/right joint permutation; when given, the second detection is
            also matched mirrored and the smaller cost kept.
        with_variant: also return (M,) bool, True where the mirrored match gave the cost.

    The ray-ray distance of ``ray_distances`` in dot products only, all pairs, joints and both
    mirror variants at once: ``|w + s d_a - t d_b|^2 = |w|^2 + s^2 + t^2 + 2 s p - 2 t q - 2 s t c``,
    which at the lines' closest points (``s = t c - p``, ``t = q + s c``) is ``|w|^2 + s p - t q``,
    and on the boundaries ``s = 0, t = max(q, 0)`` / ``t = 0, s = max(-p, 0)`` is
    ``|w|^2 - max(q, 0)^2`` / ``|w|^2 - max(-p, 0)^2``.
    """
    j = dirs.shape[1]
    variants = [np.arange(j)] if flip is None else [np.arange(j), np.asarray(flip)]
    dist, w = _joint_ray_distances(_pair_tables(centres, cam_of, dirs, weights, variants), ia, ib)
    med = _weighted_median(dist.reshape(-1, j), w.reshape(-1, j)).reshape(len(variants), -1)
    common = (w > 0).astype(np.float64) @ np.ones(j)  # (F, M) joints both detections have
    med = np.where(common >= max(min_common, 1), med, np.nan)
    if with_variant:
        mirrored = (np.isnan(med[0]) | (med[-1] < med[0])) if len(variants) > 1 else np.zeros(med.shape[1], bool)
        return np.fmin.reduce(med, axis=0), mirrored
    return np.fmin.reduce(med, axis=0)


class _PairTables(NamedTuple):
    """Per-detection and per-camera-pair terms of the ray distances of ``_pair_list_costs``.

    With N detections (detection n in camera ``k_n`` with centre ``o_{k_n}``, joint ``j`` direction
    ``d_nj``), K cameras, J joints and F joint orders ("variants") of the second detection of a pair.
    """

    num_cameras: int  # K
    cam_of: np.ndarray  # (N,) camera index k_n of each detection
    away: np.ndarray  # (N K, J) row n K + k: d_nj . (o_{k_n} - o_k), metres
    toward_var: np.ndarray  # (F, N K, J) row n K + k: d_nj . (o_k - o_{k_n}), in the joint order of variant f
    dir_dot_dir: np.ndarray  # (F, N N, J) row a N + b: d_aj . d_bi with i = variants[f][j]
    weights: np.ndarray  # (N, J) keypoint weights
    weights_var: np.ndarray  # (F, N, J) the same in the joint order of each variant
    gap_sq: np.ndarray  # (K K,) |o_k - o_l|^2 at k K + l, square metres


def _pair_tables(centres: np.ndarray, cam_of: np.ndarray, dirs: np.ndarray, weights: np.ndarray,
                 variants: list[np.ndarray]) -> _PairTables:
    """``_PairTables`` of the detections (arguments as ``_pair_list_costs``; ``variants``: F joint orders)."""
    n, j = weights.shape
    k = len(centres)
    dc = np.einsum("njx,kx->nkj", dirs, centres)  # (N, K, J) d_nj . o_k
    own = dc[np.arange(n), cam_of][:, None]  # (N, 1, J) d_nj . o_{k_n}
    toward = (dc - own).reshape(n * k, j)
    per_joint = dirs.transpose(1, 0, 2)  # (J, N, 3)
    gram = np.empty((len(variants), n, n, j))
    for f, order in enumerate(variants):  # one Gram matrix per joint and variant, written joint-last
        np.matmul(per_joint, per_joint[order].transpose(0, 2, 1), out=gram[f].transpose(2, 0, 1))
    gap = centres[:, None] - centres[None]  # (K, K, 3)
    return _PairTables(k, cam_of, (own - dc).reshape(n * k, j), np.stack([toward[:, f] for f in variants]),
                       gram.reshape(len(variants), n * n, j), weights, np.stack([weights[:, f] for f in variants]),
                       np.sum(gap * gap, axis=-1).ravel())


def _joint_ray_distances(tables: _PairTables, ia: np.ndarray, ib: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint ray distances and weights of the pairs ``(ia[m], ib[m])`` (see ``_pair_list_costs``).

    Returns:
        (F, M, J) closest-approach distance of the rays of joint ``j`` of ``ia[m]`` and joint
        ``variants[f][j]`` of ``ib[m]``, metres; (F, M, J) joint weights ``sqrt(w_a w_b)``.
    """
    k, n = tables.num_cameras, len(tables.cam_of)
    ka, kb = tables.cam_of[ia], tables.cam_of[ib]
    p = np.take(tables.away, ia * k + kb, axis=0)  # (M, J) d_a . (o_a - o_b)
    q = np.take(tables.toward_var, ib * k + ka, axis=1)  # (F, M, J) d_b . (o_a - o_b)
    c = np.take(tables.dir_dot_dir, ia * n + ib, axis=1)  # (F, M, J) d_a . d_b
    ww = np.take(tables.gap_sq, ka * k + kb)[:, None]  # (M, 1) |o_a - o_b|^2
    w = np.sqrt(np.take(tables.weights, ia, axis=0) * np.take(tables.weights_var, ib, axis=1))
    denom = 1.0 - c * c
    parallel = denom < _PARALLEL_EPS
    any_parallel = bool(parallel.any())
    if any_parallel:
        denom[parallel] = 1.0
    s = (c * q - p) / denom
    t = (q - c * p) / denom
    if any_parallel:
        s[parallel] = 0.0
        t[parallel] = q[parallel]
    dist_sq = ww - np.square(np.maximum(np.maximum(q, -p), 0.0))  # on a boundary: max(q, 0)^2 or max(-p, 0)^2 off
    np.copyto(dist_sq, ww + s * p - t * q, where=np.minimum(s, t) >= 0)  # between the lines' closest points
    np.maximum(dist_sq, 0.0, out=dist_sq)
    return np.sqrt(dist_sq, out=dist_sq), w


def _check(min_views: int, max_ray_distance_m: float, track_hint_bonus_m: float) -> None:
    if min_views < 1:
        raise PipelineError(f"associate_multi: min_views must be >= 1, got {min_views}")
    if not max_ray_distance_m > 0:
        raise PipelineError(f"associate_multi: max_ray_distance_m must be > 0, got {max_ray_distance_m}")
    if not track_hint_bonus_m >= 0:
        raise PipelineError(f"associate_multi: track_hint_bonus_m must be >= 0, got {track_hint_bonus_m}")


def associate_multi(
    views: Mapping[str, Detections2D],
    cameras: Mapping[str, Camera],
    *,
    min_views: int = 2,
    max_ray_distance_m: float = DEFAULT_MAX_RAY_DISTANCE_M,
    min_keypoints: int = 3,
    min_confidence: float = 0.1,
    min_common_joints: int = 3,
    allow_flip: bool = True,
    track_hint_bonus_m: float = 0.02,
    hint_groups: Mapping[tuple[str, str], Hashable] | None = None,
    ghost_check: GhostCheck | None = GhostCheck(),
    max_ghost_rounds: int = 3,
    rays: Mapping[str, ViewRays] | None = None,
) -> list[Association]:
    """Group the 2D persons of all views into people (the module docstring has the method).

    Args:
        views: camera name -> detections of one synchronised set.
        cameras: camera name -> calibrated camera; views without one are skipped.
        min_views: a person is returned only when seen by this many cameras.
        max_ray_distance_m: gate on every pair cost within a person, metres.
        min_keypoints: a 2D person takes part only with this many keypoints.
        min_confidence: keypoints below this confidence are ignored.
        min_common_joints: joints two detections must share for their cost to count.
        allow_flip: tolerate a left/right swapped detection (see the module docstring).
        track_hint_bonus_m: ranking bonus for detections with the same hint label, metres.
        hint_groups: ``(camera, detector track id) -> label``; detections whose labels
            are equal are hinted to be one person. ``None``: no hints.
        ghost_check: reject two-view people whose skeleton is not a person (step 5); ``None``: off.
        max_ghost_rounds: regroupings after rejected two-view people (step 5).
        rays: camera name -> ``ViewRays`` of the view when already computed.

    Returns:
        One ``Association`` per person, most cameras first; ``track_hint`` is the most
        common detector track id among its members (``""`` when none has one).

    Raises:
        PipelineError: on invalid parameters.
    """
    _check(min_views, max_ray_distance_m, track_hint_bonus_m)
    pc = pair_costs(views, cameras, min_keypoints=min_keypoints, min_confidence=min_confidence,
                    min_common_joints=min_common_joints, allow_flip=allow_flip, rays=rays)
    rank = pc.cost_m
    if hint_groups and track_hint_bonus_m > 0:
        codes: dict[Hashable, int] = {}
        lab = np.array([codes.setdefault(hint_groups[(c, t)], len(codes)) if t and (c, t) in hint_groups else -1
                        for c, t in zip(pc.cameras, pc.track_ids, strict=True)], dtype=np.int64)
        same = (lab[:, None] >= 0) & (lab[:, None] == lab[None, :])
        rank = np.where(same, np.maximum(rank - track_hint_bonus_m, 0.0), rank)
    clusters, ghosts = _group(pc, rank, max_ray_distance_m, ghost_check, max_ghost_rounds, min_common_joints)
    out: list[Association] = []
    for members in clusters:
        if len(members) < min_views or tuple(members) in ghosts:
            continue
        ids = Counter(pc.track_ids[m] for m in members if pc.track_ids[m])
        hint = min(ids, key=lambda t: (-ids[t], t)) if ids else ""
        out.append(Association({pc.cameras[m]: pc.indices[m] for m in members}, hint))
    out.sort(key=lambda a: (-len(a.members), sorted(a.members.items())))
    return out


def _group(pc: PairCosts, rank: np.ndarray, gate_m: float, check: GhostCheck | None, rounds: int,
           min_common: int) -> tuple[list[list[int]], set[tuple[int, ...]]]:
    """``_cluster``, then step 5: reject implausible two-view clusters, veto their pair and cluster again.

    Returns:
        The clusters and the two-view clusters still rejected after ``rounds`` regroupings.
    """
    gate = pc.cost_m
    clusters = _cluster(pc.cameras, gate, rank, gate_m)
    if check is None or pc.rays is None:
        return clusters, set()
    judged: dict[tuple[int, int], bool] = {}
    for round_ in range(rounds + 1):
        pairs = [(c[0], c[1]) for c in clusters if len(c) == 2 and (c[0], c[1]) not in judged]
        if pairs:
            ia, ib = np.array(pairs).T
            judged.update(zip(pairs, _implausible_pairs(pc.rays, ia, ib, min_common, check).tolist(), strict=True))
        ghosts = {(c[0], c[1]) for c in clusters if len(c) == 2 and judged[(c[0], c[1])]}
        if not ghosts or round_ == rounds:
            return clusters, ghosts
        veto = np.array([p for p, bad in judged.items() if bad])
        gate = pc.cost_m.copy()
        gate[veto[:, 0], veto[:, 1]] = gate[veto[:, 1], veto[:, 0]] = _VETO_COST_M
        rank = rank.copy()
        rank[veto[:, 0], veto[:, 1]] = rank[veto[:, 1], veto[:, 0]] = _VETO_COST_M
        clusters = _cluster(pc.cameras, gate, rank, gate_m)
    return clusters, set()


def _cluster(names: tuple[str, ...], gate_cost: np.ndarray, rank_cost: np.ndarray, gate_m: float) -> list[list[int]]:
    """Constrained average-linkage clustering, then single-detection moves (step 3 of the module docstring).

    Args:
        names: (N,) camera of each detection.
        gate_cost: (N, N) geometric pair costs (NaN unknown, inf same camera).
        rank_cost: (N, N) costs used to rank merges (``gate_cost`` minus hint bonuses).
        gate_m: largest allowed known pair cost within a cluster.

    Returns:
        Member lists (detection indices, ascending) of every cluster, singletons included.
    """
    n = len(names)
    if n == 0:
        return []
    cam_index = {c: k for k, c in enumerate(sorted(set(names)))}
    cam_of = np.array([cam_index[c] for c in names])
    known = np.isfinite(gate_cost)
    total = np.where(known, rank_cost, 0.0)
    count = known.astype(np.int64)
    pair_bad = known & (gate_cost > gate_m)
    # veto[a, b]: clusters a and b may not merge (a pair over the gate, a shared camera, or b merged away)
    veto = pair_bad | ((cam_of[:, None] == cam_of[None, :]) & ~np.eye(n, dtype=bool))
    link = np.where(veto | ~known, np.inf, total / np.maximum(count, 1))
    state = np.stack([total, count, np.where(veto, np.inf, 0.0)], axis=-1)
    label = preprocessing.select().merge_clusters(state, link)  # _merge_clusters or its C kernel
    label = _refine(label, cam_of, known, pair_bad, np.where(known, rank_cost - gate_m, 0.0))
    members: dict[int, list[int]] = {}
    for d, c in enumerate(label.tolist()):
        members.setdefault(c, []).append(d)
    return [members[c] for c in sorted(members)]


def _merge_clusters(state: np.ndarray, link: np.ndarray) -> np.ndarray:
    """The merges of ``_cluster``: repeatedly merge the two clusters of smallest finite ``link``.

    Args:
        state: (N, N, 3) per pair of clusters: summed rank cost of their known pairs (metres), number
            of known pairs, and a veto (``inf``: they may not merge, else 0); updated in place.
        link: (N, N) symmetric mean rank cost of each pair of clusters, ``inf`` where they may not
            merge; updated in place.

    Returns:
        (N,) cluster label of each detection: the smallest detection index of its cluster.
    """
    n = len(link)
    parent = list(range(n))  # parent[j] = i: cluster j merged into cluster i < j
    with np.errstate(divide="ignore", invalid="ignore"):
        while True:
            flat = int(link.argmin())  # the first of equal links in row-major order
            if link.item(flat) == np.inf:
                break
            i, j = sorted(divmod(flat, n))
            state[i] += state[j]
            state[:, j, 2] = np.inf
            total, count, veto = state[i].T
            row = np.fmin(total / count + veto, np.inf)  # inf where vetoed or no pair is known (0 / 0)
            row[i] = np.inf
            link[i], link[:, i] = row, row
            link[j], link[:, j] = np.inf, np.inf
            state[:, i] = state[i]
            parent[j] = i
    for d in range(n):  # parent[d] <= d, so its label is final by now
        parent[d] = parent[parent[d]]
    return np.array(parent)


def _refine(
    label: np.ndarray, cam_of: np.ndarray, known: np.ndarray, bad: np.ndarray, gain: np.ndarray, max_moves: int = 0
) -> np.ndarray:
    """Move single detections between clusters while that lowers the total within-cluster cost.

    The objective is the sum, over known pairs inside clusters, of ``cost - gate``
    (``gain``: (N, N), 0 for unknown pairs), so a cluster of several mutually
    consistent views outweighs a lone pair that merged first because its cost
    happened to be lower (the two-view "ghost" of two different people).
    Moves keep one detection per camera and every known pair under the gate.

    Args:
        label: (N,) cluster label of each detection (labels are detection indices).
        cam_of: (N,) camera index of each detection.
        known: (N, N) pair cost known.
        bad: (N, N) pair cost above the gate (a veto).
        gain: (N, N) ``cost - gate`` of known pairs, 0 elsewhere.
        max_moves: most moves (0: 2 N).

    Returns:
        (N,) labels.
    """
    n = label.size
    label = label.copy()
    eye = np.arange(n)
    # Counts of vetoed and of known pairs per (detection, cluster) as one float product (BLAS; exact: the
    # counts are whole numbers far below 2**53); an integer product has no BLAS kernel and was the slow part.
    bad_known = np.concatenate([bad, known]).astype(np.float64)  # (2N, N)
    gain = np.asarray(gain, dtype=np.float64)
    for _ in range(max_moves or 2 * n):
        member = (label[None, :] == eye[:, None]).astype(np.float64)  # (K=N, N): cluster k holds detection i
        score = gain @ member.T  # (N, K): cost change of putting detection i in cluster k
        counts = bad_known @ member.T  # (2N, K): vetoed pairs, then known pairs, of detection i with cluster k
        veto = counts[:n] > 0
        link = counts[n:] > 0
        cams = np.zeros((n, int(cam_of.max()) + 1), dtype=bool)
        cams[label, cam_of] = True
        clash = cams[:, cam_of].T  # (N, K): cluster k already has a detection of i's camera
        own = label[:, None] == eye[None, :]
        empty = np.bincount(label, minlength=n) == 0  # (K,) clusters without detections
        blocked = own | veto | clash | ~(link | empty)  # an empty cluster takes any detection but its own
        current = score[eye, label]
        delta = np.where(blocked, np.inf, score - current[:, None])
        i, k = divmod(int(np.argmin(delta)), n)
        if not delta[i, k] < -1e-12:
            break
        label[i] = k
    return label


class MultiViewAssociator:
    """``associate_multi`` bound to a rig, with detector track ids carried from the previous set as hints.

    Callable as ``associate(views) -> list[Association]`` (``LiftingPipeline``'s
    ``associate``). Detections whose (camera, detector track id) were grouped
    together in the previous call get the ``track_hint_bonus_m`` ranking bonus;
    with ``shared_track_ids`` equal non-empty ids in different cameras do too
    (for detectors whose ids are global across cameras, e.g. a person manager).

    Args:
        cameras: camera name -> calibrated camera; read on every call, so a dict
            updated in place (``LiftingPipeline.cameras``) stays current.
        shared_track_ids: also hint equal track ids across cameras.
        **options: keyword arguments of ``associate_multi``.
    """

    def __init__(self, cameras: Mapping[str, Camera], *, shared_track_ids: bool = False, **options: object) -> None:
        if "hint_groups" in options:
            raise PipelineError("MultiViewAssociator: hint_groups is managed by the associator")
        _check(int(options.get("min_views", 2)), float(options.get("max_ray_distance_m", DEFAULT_MAX_RAY_DISTANCE_M)),
               float(options.get("track_hint_bonus_m", 0.02)))
        self.cameras = cameras
        self.shared_track_ids = shared_track_ids
        self.options = options
        self._previous: dict[tuple[str, str], Hashable] = {}

    def reset(self) -> None:
        """Forget the previous set's grouping."""
        self._previous = {}

    def __call__(self, views: Mapping[str, Detections2D]) -> list[Association]:
        return self.associate(views)

    def associate(self, views: Mapping[str, Detections2D], rays: Mapping[str, ViewRays] | None = None
                  ) -> list[Association]:
        """Group one set's detections (``rays``: their ``ViewRays`` per camera when already computed)."""
        hints: dict[tuple[str, str], Hashable] = {}
        if self.shared_track_ids:
            hints.update({(c, t): ("id", t) for c, det in views.items() for t in det.track_ids if t})
        hints.update(self._previous)
        out = associate_multi(views, self.cameras, hint_groups=hints, rays=rays,  # type: ignore[arg-type]
                              **self.options)
        self._previous = {
            (c, views[c].track_ids[i]): ("group", k)
            for k, a in enumerate(out)
            for c, i in a.members.items()
            if views[c].track_ids[i]
        }
        return out
