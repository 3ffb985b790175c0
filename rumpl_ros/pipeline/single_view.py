"""People that one camera sees: association to 3D tracks by rays, and depth along the rays (ROS-free).

A detection no other camera confirms (the cross-view association leaves it alone) gives the
directions of its joints from one camera centre, not their depth. ``LiftingPipeline`` lifts it
(``docs/multi-person.md``, "People one camera sees"); this module has the pieces:

* **Association to a track** (``ray_track_distances``): the confidence-weighted median, over the
  joints both have, of the distance from each of a track's predicted joints to the detection's ray
  of that joint (``ray_point_distances``; rays are half-lines from the camera centre).
* **Depth from the lifter** (the default, ``SingleViewConfig.use_lifter``): the network lifts the
  one view (it learned single-view depth); with a track, its skeleton is scaled about the camera
  centre, which leaves its image unchanged, to the range of the person's ``BodyState``: the torso
  centre of its last hits seen by several cameras, moving on with a decaying velocity, its range
  fused with the network's by a scalar Kalman update.
* **Geometric depth** (where the network's skeleton is unusable): with a track, every seen joint on
  its ray at the range of the track's predicted joint, the person's range from ``BodyState`` fed by
  the range at which the person's bones, of the lengths measured while several cameras saw it,
  subtend the observed angles (``range_from_bones``, ``place_with_track``); without a track, the
  bones of a 1.75 m adult give that range (``place_with_prior``).

Every joint a placement returns lies at a range within ``[min_range_m, max_range_m]`` along its ray
(unit direction from the camera centre to the keypoint), so it is never behind the camera and never
NaN. Directions and positions are world frame, metres; nothing assumes which way the world's axes
point. Method and measured numbers: ``docs/multi-person.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rumpl_ros.skeleton import NUM_JOINTS

from .errors import PipelineError

__all__ = [
    "BONES",
    "BONE_LENGTHS_M",
    "RANGE_QUANTILE",
    "TORSO",
    "BodyState",
    "SingleViewConfig",
    "bone_angle",
    "bone_lengths",
    "place_with_prior",
    "place_with_track",
    "range_from_bones",
    "ray_point_distances",
    "ray_track_distances",
]

#: Bones (joint pairs) and their lengths for a 1.75 m adult, metres: upper arms, forearms, thighs, shins,
#: shoulder and hip width, torso sides.
BONES = np.array([(5, 7), (6, 8), (7, 9), (8, 10), (11, 13), (12, 14), (13, 15), (14, 16), (5, 6), (11, 12),
                   (5, 11), (6, 12)])
BONE_LENGTHS_M = np.array([0.29, 0.29, 0.26, 0.26, 0.43, 0.43, 0.43, 0.43, 0.37, 0.22, 0.50, 0.50])
#: Shoulders and hips: their mean is a person's torso centre.
TORSO = np.array([5, 6, 11, 12])
#: Percentile over the seen bones of the range each one's angle gives (``_range_from_bones``).
RANGE_QUANTILE = 10.0


@dataclass(frozen=True)
class SingleViewConfig:
    """Settings of the single-view lift (``LiftingPipeline``; node parameters ``single_view.*``).

    Attributes:
        max_ray_distance_m: a detection is associated to a track only when the weighted median
            distance of the track's predicted joints to the detection's rays is at most this, plus
            ``gate_growth_mps`` times the seconds since the track's last hit, metres.
        gate_growth_mps: widening of that gate while a track coasts, metres per second.
        min_keypoints: keypoints (confidence >= the pipeline's ``min_joint_confidence``) a detection
            needs to be lifted from one view.
        min_common_joints: joints a detection and a track must share to be compared.
        confidence_scale: output joint confidence = this times the keypoint's detector confidence
            (one view: the depth is guessed, not measured).
        range_drift_mps: growth of the uncertainty of a single-view person's range, metres per
            second (``BodyState``; larger: the bones' range is trusted sooner).
        keypoint_noise_px: keypoint error assumed for the bones' range, pixels: its relative error
            is this over the bones' median image length (``BodyState``).
        min_range_noise: smallest relative error of the bones' range (their lengths and pose vary).
        use_lifter: the lifter's network lifts a single view (it learned depth from one view): its
            skeleton is used, and a track's ``BodyState`` folds in its range (``lifter_range_noise``);
            False, or where its skeleton is unusable (fewer than 3 joints, one behind the camera), the
            geometric placement (``place_with_track`` / ``place_with_prior``) is used.
        lifter_range_noise: relative standard deviation of the range of the lifter's single-view skeleton.
        velocity_decay_s: time constant of the decay of a single-view person's velocity, seconds (the
            velocity it had while several cameras saw it; 0: none is used).
        min_range_m: smallest range of a joint along its ray, metres (the joint is in front of the camera).
        max_range_m: largest range of a joint along its ray, metres.
    """

    max_ray_distance_m: float = 0.3
    gate_growth_mps: float = 0.5
    min_keypoints: int = 5
    min_common_joints: int = 3
    confidence_scale: float = 0.3
    range_drift_mps: float = 0.3
    keypoint_noise_px: float = 4.0
    min_range_noise: float = 0.1
    use_lifter: bool = True
    lifter_range_noise: float = 0.3
    velocity_decay_s: float = 0.5
    min_range_m: float = 0.3
    max_range_m: float = 30.0

    def __post_init__(self) -> None:
        problems = []
        if not self.max_ray_distance_m > 0:
            problems.append(f"max_ray_distance_m must be > 0, got {self.max_ray_distance_m}")
        if not self.gate_growth_mps >= 0:
            problems.append(f"gate_growth_mps must be >= 0, got {self.gate_growth_mps}")
        if not 1 <= self.min_keypoints <= NUM_JOINTS:
            problems.append(f"min_keypoints must be in 1..{NUM_JOINTS}, got {self.min_keypoints}")
        if not 1 <= self.min_common_joints <= NUM_JOINTS:
            problems.append(f"min_common_joints must be in 1..{NUM_JOINTS}, got {self.min_common_joints}")
        if not 0 < self.confidence_scale <= 1:
            problems.append(f"confidence_scale must be in (0, 1], got {self.confidence_scale}")
        if not (self.range_drift_mps >= 0 and self.keypoint_noise_px > 0 and self.min_range_noise > 0):
            problems.append(f"range_drift_mps must be >= 0, keypoint_noise_px and min_range_noise > 0, got "
                            f"{self.range_drift_mps}, {self.keypoint_noise_px}, {self.min_range_noise}")
        if not 0 < self.min_range_m < self.max_range_m:
            problems.append(f"expected 0 < min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}")
        if problems:
            raise PipelineError("SingleViewConfig: " + "; ".join(problems))


def bone_lengths(joints_m: np.ndarray) -> np.ndarray:
    """(..., 12) lengths of ``BONES`` of (..., 17, 3) joints, metres (NaN where a joint is missing)."""
    j = np.asarray(joints_m, dtype=np.float64)
    return np.linalg.norm(j[..., BONES[:, 0], :] - j[..., BONES[:, 1], :], axis=-1)


def ray_point_distances(centre_m: np.ndarray, dirs: np.ndarray, points_m: np.ndarray) -> np.ndarray:
    """Distance from points to rays (half-lines from ``centre_m``), broadcast over leading axes.

    Args:
        centre_m: (3,) ray origin, world metres.
        dirs: (..., 3) unit directions.
        points_m: (..., 3) points, world metres.

    Returns:
        (...) distances, metres (to the origin for a point behind it); NaN where an input is NaN.
    """
    w = np.asarray(points_m, dtype=np.float64) - np.asarray(centre_m, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    along = np.sum(w * d, axis=-1)
    with np.errstate(invalid="ignore"):
        foot = np.maximum(along, 0.0)[..., None] * d
    return np.linalg.norm(w - foot, axis=-1)


def ray_track_distances(centre_m: np.ndarray, dirs: np.ndarray, weights: np.ndarray, predicted_m: np.ndarray, *,
                        min_common_joints: int = 3) -> np.ndarray:
    """Weighted median distance of every track's predicted joints to every detection's rays.

    Args:
        centre_m: (3,) camera centre, world metres.
        dirs: (N, 17, 3) unit ray directions of N detections (NaN or weight 0 where missing).
        weights: (N, 17) keypoint weights (e.g. confidences), 0 where missing.
        predicted_m: (T, 17, 3) predicted joints of T tracks, world metres (NaN where unknown).
        min_common_joints: pairs sharing fewer joints get ``inf``.

    Returns:
        (T, N) distances, metres.
    """
    d = np.asarray(dirs, dtype=np.float64)
    pred = np.asarray(predicted_m, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    dist = ray_point_distances(centre_m, d[None], pred[:, None])  # (T, N, 17)
    ok = np.isfinite(dist) & (w[None] > 0)
    wt = np.where(ok, w[None], 0.0)
    v = np.where(ok, dist, np.inf)
    order = np.argsort(v, axis=-1)
    cum = np.cumsum(np.take_along_axis(wt, order, -1), axis=-1)
    total = cum[..., -1]
    idx = np.minimum((cum < 0.5 * total[..., None]).sum(axis=-1), NUM_JOINTS - 1)
    med = np.take_along_axis(v, np.take_along_axis(order, idx[..., None], -1), -1)[..., 0]
    return np.where((ok.sum(axis=-1) >= max(min_common_joints, 1)) & (total > 0), med, np.inf)


def _on_rays(centre_m: np.ndarray, dirs: np.ndarray, seen: np.ndarray, ranges_m: np.ndarray,
             cfg: SingleViewConfig) -> np.ndarray:
    """(17, 3) joints at ``ranges_m`` along their rays (clipped to the config's range), NaN where not ``seen``."""
    r = np.clip(np.nan_to_num(ranges_m, nan=cfg.min_range_m), cfg.min_range_m, cfg.max_range_m)
    pts = np.asarray(centre_m, dtype=np.float64) + r[:, None] * np.nan_to_num(dirs)
    return np.where(seen[:, None], pts, np.nan)


def bone_angle(dirs: np.ndarray, seen: np.ndarray) -> float | None:
    """Median angle (radians) between the rays of the seen bones' two joints (None without a bone)."""
    a, b = BONES[:, 0], BONES[:, 1]
    ok = seen[a] & seen[b]
    if not ok.any():
        return None
    return float(np.median(np.arccos(np.clip(np.sum(dirs[a[ok]] * dirs[b[ok]], axis=-1), -1.0, 1.0))))


def range_from_bones(dirs: np.ndarray, seen: np.ndarray, lengths_m: np.ndarray) -> float | None:
    """Range (metres) from the angles the seen bones of known lengths subtend (None: under 3 bones).

    A bone of length ``L`` at range ``r`` subtends at most ``2 atan(L / 2r)``, less when it points
    along the ray, so each bone's ``L / (2 tan(angle / 2))`` is an upper bound of the range; the
    ``RANGE_QUANTILE`` over the bones keeps the least foreshortened ones and is robust to a bad
    keypoint (on synthetic 2-camera bags with the true bone lengths: bias -1 %, mean error 6 %).
    """
    a, b = BONES[:, 0], BONES[:, 1]
    ok = seen[a] & seen[b] & np.isfinite(lengths_m) & (lengths_m > 0)
    if int(ok.sum()) < 3:
        return None
    angle = np.arccos(np.clip(np.sum(dirs[a[ok]] * dirs[b[ok]], axis=-1), -1.0, 1.0))
    use = angle > 1e-4
    if int(use.sum()) < 3:
        return None
    return float(np.percentile(lengths_m[ok][use] / (2.0 * np.tan(0.5 * angle[use])), RANGE_QUANTILE))


def place_with_track(centre_m: np.ndarray, dirs: np.ndarray, weights: np.ndarray, predicted_m: np.ndarray,
                     cfg: SingleViewConfig, person_range_m: float | None = None) -> np.ndarray | None:
    """Joints of a one-view detection with the depth of its track (see the module docstring).

    The prediction gives each joint a range along its ray (``d_j . (P_j - c)``, ``P`` the prediction,
    ``c`` the camera centre) and the person a range (its torso centre's along the detection's mean
    ray; the median of the joints' without a torso). With ``person_range_m`` (from ``BodyState``)
    the joints are shifted together to it, keeping their ranges
    relative to the person's; seen joints the prediction lacks get the person's range.

    Args:
        centre_m: (3,) camera centre, world metres.
        dirs: (17, 3) unit ray directions (NaN where missing).
        weights: (17,) keypoint weights, 0 where missing.
        predicted_m: (17, 3) the track's joints predicted to the detection's stamp (NaN where unknown).
        cfg: ranges.
        person_range_m: the person's range along the rays, metres; None: the prediction's.

    Returns:
        (17, 3) joints (NaN where the detection has no keypoint), or None when fewer than
        ``cfg.min_common_joints`` joints have both a ray and a prediction.
    """
    c = np.asarray(centre_m, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    p = np.asarray(predicted_m, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    seen = (w > 0) & np.all(np.isfinite(d), axis=-1)
    both = seen & np.all(np.isfinite(p), axis=-1)
    if int(both.sum()) < max(cfg.min_common_joints, 1):
        return None
    ranges = np.full(NUM_JOINTS, np.nan)
    ranges[both] = np.sum((p[both] - c) * d[both], axis=-1)
    person = float(np.median(ranges[both]))
    torso = p[TORSO].mean(axis=0)
    if np.all(np.isfinite(torso)):  # the person's range is its torso centre's, along the mean ray
        view = np.sum(np.where(seen[:, None], np.nan_to_num(d) * w[:, None], 0.0), axis=0)
        view /= max(float(np.linalg.norm(view)), 1e-9)
        person = float(view @ (torso - c))
    if person_range_m is not None and np.isfinite(person_range_m):
        ranges += float(person_range_m) - person
        person = float(person_range_m)
    ranges[seen & ~both] = person
    return _on_rays(c, d, seen, ranges, cfg)


class BodyState:
    """Where a person is while only one camera sees it: its torso centre, moving at a constant velocity.

    Started from the track: the torso centre (mean of shoulders and hips) of its last hit seen by several
    cameras and the velocity of that centre over its recent such hits (or, for a person never seen by
    several cameras, its single-view prediction and no velocity). Each single-view set moves the centre
    on with the velocity, puts it on the detection's mean ray (the camera measures directions well) at
    the predicted range, and folds in the range the person's bones give (``range_from_bones``) as a
    scalar Kalman update: the range's variance grows by ``(cfg.range_drift_mps dt)^2`` per step, the
    bones' range has a relative standard deviation of ``cfg.keypoint_noise_px`` over the bones' median
    image length (at least ``cfg.min_range_noise``). So the velocity carries the track through a short
    gap, and the bones stop a drift in depth and size, more firmly the larger the person is in the image.

    Args:
        stamp_ns: stamp of the centre, nanoseconds.
        centre_m: (3,) torso centre, world metres.
        velocity_mps: (3,) its velocity, metres per second.
        range_sd_m: standard deviation of its range from the camera, metres.
    """

    def __init__(self, stamp_ns: int, centre_m: np.ndarray, velocity_mps: np.ndarray, range_sd_m: float) -> None:
        self.stamp_ns = int(stamp_ns)
        self.centre_m = np.asarray(centre_m, dtype=np.float64).copy()
        self.velocity_mps = np.asarray(velocity_mps, dtype=np.float64).copy()
        self.range_var_m2 = float(range_sd_m) ** 2

    def update(self, stamp_ns: int, camera_m: np.ndarray, view: np.ndarray, measured_m: float | None,
               relative_sd: float | None, cfg: SingleViewConfig) -> float:
        """Move to ``stamp_ns``, onto the unit ``view`` ray from ``camera_m``, fold in ``measured_m`` (a
        measured range, metres, with a standard deviation of ``relative_sd`` times itself); returns the
        torso's range, metres."""
        dt = max((int(stamp_ns) - self.stamp_ns) * 1e-9, 0.0)
        self.stamp_ns = int(stamp_ns)
        # the velocity decays (a walk goes on, a step or a sway does not): the drift it can cause is bounded
        decay = float(np.exp(-dt / cfg.velocity_decay_s)) if cfg.velocity_decay_s > 0 else 0.0
        step = cfg.velocity_decay_s * (1.0 - decay) if cfg.velocity_decay_s > 0 else 0.0
        predicted = self.centre_m + self.velocity_mps * step
        self.velocity_mps = self.velocity_mps * decay
        r = float(view @ (predicted - camera_m))
        self.range_var_m2 += (cfg.range_drift_mps * dt) ** 2
        if measured_m is not None and np.isfinite(measured_m) and relative_sd is not None and relative_sd > 0:
            noise = (relative_sd * float(measured_m)) ** 2
            gain = self.range_var_m2 / (self.range_var_m2 + noise)
            r += gain * (float(measured_m) - r)
            self.range_var_m2 *= 1.0 - gain
        r = float(np.clip(r, cfg.min_range_m, cfg.max_range_m))
        self.centre_m = np.asarray(camera_m, dtype=np.float64) + r * view
        return r


def place_with_prior(centre_m: np.ndarray, dirs: np.ndarray, weights: np.ndarray, cfg: SingleViewConfig
                     ) -> np.ndarray | None:
    """Joints of a one-view detection with no track: a body-size prior along the rays (module docstring).

    Args:
        centre_m: (3,) camera centre, world metres.
        dirs: (17, 3) unit ray directions (NaN where missing).
        weights: (17,) keypoint weights, 0 where missing.
        cfg: ranges.

    Returns:
        (17, 3) joints, all at one range along their rays (NaN where the detection has no keypoint),
        or None when fewer than 3 bones are seen (or the range is outside the config's).
    """
    c = np.asarray(centre_m, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    w = np.where(np.all(np.isfinite(d), axis=-1), np.asarray(weights, dtype=np.float64), 0.0)
    r = range_from_bones(np.nan_to_num(d), w > 0, BONE_LENGTHS_M)
    if r is None or not cfg.min_range_m <= r <= cfg.max_range_m:
        return None
    return _on_rays(c, d, w > 0, np.full(NUM_JOINTS, r), cfg)
