"""The per-set lifting step shared by the live node and offline bag replay.

One synchronised set (camera name -> ``Detections2D``) goes in; a
``SkeletonFrame`` in the world frame comes out. Input checks happen here, so both
drivers reject the same bad data with the same diagnostics:

* keypoints that are NaN/inf, have non-positive confidence, or lie outside the
  camera's image (beyond ``image_margin_px``) are dropped and counted; so are the
  invalid values the input adapters found (``msg_adapters.inputs.InputDetections2D``:
  non-finite keypoints, confidences outside [0, 1]);
* detections from a camera with no valid calibration are skipped and counted;
* bounded work per set, whatever arrives: each view keeps its
  ``max_detections_per_camera`` most confident detections, all views together at most
  ``max_detections_per_set``, and at most ``max_people`` people are lifted; what is cut
  is counted (and logged, throttled), so one message with a thousand detections costs
  about what twenty do;
* persons seen by fewer than ``min_views`` cameras are not lifted, except, with
  ``single_view``, people one camera sees: associated to a 3D track by their rays, their
  depth comes from that track or from a body-size prior (``single_view``; ``Skeleton3D.views``
  is 1, the confidence low);
* the 2D persons of all views are grouped into people by cross-view association
  (``multi_association``; the keypoints of each view are undistorted once, for the
  association and the lifter: ``ViewRays``). With ``multi_person`` everyone is lifted
  in one batched ``Lifter`` call and, with ``tracking``, gets a stable ``person_id``
  (``tracking``), optionally smoothed over time (``smoothing``); without it only the
  best seen person is (``association.best_person``), so a skeleton is never made of
  views of different people; see ``docs/multi-person.md``;
* the lifter works in a gravity-aligned frame of its own: up in the world frame is
  ``world_up`` when configured, else estimated from the rig and the people seen
  (``geometry.world_up``); the world frame's axes may point any way;
* no NaN ever leaves: invalid joints are flagged and left out by the adapters;
* with a model that predicts each joint's covariance (``Lifter.has_uncertainty``), every
  multi-view skeleton carries it (``Skeleton3D.covariance_world_m2``, world axes, m^2); a valid
  joint whose covariance is not finite or not positive semi-definite gets NaN there (unknown, the
  outputs write 0) and is counted (``unusable_covariances``). Tracking keeps it with its
  skeleton; smoothing keeps the lifter's covariance for the smoothed joint
  (``smoothing.SkeletonSmoother``). Single-view skeletons have none (``None``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from rumpl_ros.geometry import Camera
from rumpl_ros.geometry.projection import CameraBatch
from rumpl_ros.geometry.world_up import WorldUpConfig, WorldUpEstimator
from rumpl_ros.model.runtime import Lifter, PersonViews, RayArrays
from rumpl_ros.skeleton import NUM_JOINTS
from rumpl_ros.types import Detections2D, Skeleton3D, SkeletonFrame

from .association import Association, best_person, summed_confidence
from .multi_association import DEFAULT_MAX_RAY_DISTANCE_M, GhostCheck, MultiViewAssociator, ViewRays, view_rays_many
from .problems import count_problem
from .single_view import (
    BONE_LENGTHS_M,
    BONES,
    TORSO,
    BodyState,
    SingleViewConfig,
    bone_angle,
    bone_lengths,
    place_with_prior,
    place_with_track,
    range_from_bones,
    ray_track_distances,
)
from .smoothing import OneEuroConfig, SkeletonSmoother
from .tracking import Tracker, TrackerConfig, skeleton_distances

__all__ = ["LatencyStats", "LiftingPipeline", "PipelineConfig", "PreparedView", "SetRecord"]

log = logging.getLogger("rumpl.pipeline")

Associator = Callable[[Mapping[str, Detections2D]], list[Association]]


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of the lifting step.

    Attributes:
        world_frame: frame id of the output skeletons.
        min_views: cameras a person must be seen by to be lifted (>= 1).
        min_joint_confidence: keypoints below this confidence are ignored.
        image_margin_px: keypoints further than this outside the image are dropped.
        min_keypoints_per_view: a view's person counts only with this many keypoints.
        multi_person: lift every person the cross-view association (``MultiViewAssociator``)
            finds; False lifts only its best seen one (``association.best_person``).
        max_detections_per_camera: detections a view keeps per set, the most confident
            (mean keypoint confidence over the 17 joints) first; bounds the association's work.
        max_detections_per_set: detections of all views of a set together at most (each view then
            keeps its most confident; ``LiftingPipeline._fit_set_budget``); bounds the association's
            work on rigs with many cameras.
        max_people: people lifted per set at most (most cameras, then most confident first);
            bounds the lifter's work.
        max_ray_distance_m: multi-person association gate, metres.
        track_hint_bonus_m: multi-person ranking bonus of detector track-id hints, metres.
        ghost_check: multi-person rejection of implausible two-view people (``GhostCheck``:
            size, and the floor when ``floor_z_m`` is set); ``None`` is off.
        tracking: 3D track settings; ``None`` leaves ``person_id`` at -1.
        smoothing: One-Euro settings for tracked people; ``None`` is off.
        world_up: the world frame's up direction (3 numbers, any length), or ``None`` to estimate
            it from the rig and the people seen (``auto``; ``geometry.world_up``).
        single_view: lift people that one camera sees (``SingleViewConfig``; depth from their
            track when ``tracking`` is on, else from a body-size prior); ``None`` is off.
    """

    world_frame: str = "world"
    min_views: int = 2
    min_joint_confidence: float = 0.05
    image_margin_px: float = 50.0
    min_keypoints_per_view: int = 3
    multi_person: bool = False
    max_ray_distance_m: float = DEFAULT_MAX_RAY_DISTANCE_M
    track_hint_bonus_m: float = 0.02
    ghost_check: GhostCheck | None = field(default_factory=GhostCheck)
    tracking: TrackerConfig | None = None
    smoothing: OneEuroConfig | None = None
    world_up: tuple[float, float, float] | None = None
    max_detections_per_camera: int = 20
    max_detections_per_set: int = 80
    max_people: int = 20
    single_view: SingleViewConfig | None = None

    def __post_init__(self) -> None:
        if self.world_up is not None:
            up = np.asarray(self.world_up, dtype=np.float64)
            if up.shape != (3,) or not np.all(np.isfinite(up)) or np.linalg.norm(up) < 1e-9:
                raise ValueError(f"world_up must be three finite numbers, not all zero, got {self.world_up}")
        if self.min_views < 1:
            raise ValueError(f"min_views must be >= 1, got {self.min_views}")
        if not 0.0 <= self.min_joint_confidence < 1.0:
            raise ValueError(f"min_joint_confidence must be in [0, 1), got {self.min_joint_confidence}")
        if min(self.max_detections_per_camera, self.max_detections_per_set, self.max_people) < 1:
            raise ValueError(f"max_detections_per_camera, max_detections_per_set and max_people must be >= 1, got "
                             f"{self.max_detections_per_camera}, {self.max_detections_per_set} and {self.max_people}")


#: A problem found while preparing a view, counted when the view goes into a set: (counter key, message
#: logged the 1st, 10th, 100th, ... time or "" to count silently, amount).
Problem = tuple[str, str, int]


class PreparedView(NamedTuple):
    """One camera's detections made ready for a set when its message arrives (``LiftingPipeline.prepare``).

    ``process`` uses ``usable`` and ``rays`` as they are while the pipeline still has the same camera
    object and config as at preparation, and prepares the view again otherwise (a calibration or a
    setting changed in between).

    Attributes:
        detections: the message's detections, as they came.
        camera: the calibration it was prepared with; ``None``: the camera had none (not prepared).
        config: the pipeline settings it was prepared under.
        usable: the cleaned detections within the per-camera cap (``clean``, ``cap_detections``).
        rays: ``ViewRays`` of ``usable`` (``None`` without the built-in associator).
        capped: the per-camera cap cut detections.
        problems: what cleaning and the cap found, counted when the view goes into a set.
    """

    detections: Detections2D
    camera: Camera | None
    config: PipelineConfig
    usable: Detections2D | None = None
    rays: ViewRays | None = None
    capped: bool = False
    problems: tuple[Problem, ...] = ()


class SetRecord(NamedTuple):
    """What one processed set was made of, for evaluation (``LiftingPipeline.observer``).

    Attributes:
        stamp_ns: reference stamp of the set, integer nanoseconds.
        views: camera name -> the cleaned detections of every calibrated camera (pixels).
        associations: camera -> detection index of every person the association returned
            with at least ``min_views`` cameras (lifted or not).
        members: camera -> detection index of each output skeleton, in the order of the
            frame's ``skeletons`` (one camera for a single-view skeleton).
    """

    stamp_ns: int
    views: Mapping[str, Detections2D]
    associations: tuple[dict[str, int], ...]
    members: tuple[dict[str, int], ...]


@dataclass
class LatencyStats:
    """Rolling lift latency (seconds) over the last ``window`` sets."""

    window: int = 1000
    samples: deque = field(default_factory=lambda: deque(maxlen=1000))

    def add(self, seconds: float) -> None:
        self.samples.append(seconds)

    def percentile_ms(self, q: float) -> float:
        return float(np.percentile(np.asarray(self.samples), q) * 1000.0) if self.samples else float("nan")


#: Joints seen by two or more cameras a multi-view skeleton needs to anchor its track's range.
_ANCHOR_JOINTS = 12
#: Anchors of the last this many nanoseconds give a person's range rate when one camera takes over.
_ANCHOR_WINDOW_NS = 1_000_000_000
#: Anchors at least this much older than the last give its velocity, nanoseconds.
_MIN_STEP_NS = 100_000_000


def _torso_range(centre: np.ndarray, dirs: np.ndarray, weights: np.ndarray, joints: np.ndarray) -> float | None:
    """Range of a skeleton's torso centre along a detection's mean ray (median joint range without a torso)."""
    view = np.sum(np.where((weights > 0)[:, None], np.nan_to_num(dirs) * weights[:, None], 0.0), axis=0)
    view /= max(float(np.linalg.norm(view)), 1e-9)
    torso = joints[TORSO].mean(axis=0)
    if np.all(np.isfinite(torso)):
        return float(view @ (torso - centre))
    ranges = np.linalg.norm(joints - centre, axis=-1)
    return float(np.nanmedian(ranges)) if np.isfinite(ranges).any() else None


def _most_confident_rows(det: Detections2D, count: int) -> np.ndarray:
    """Indices of the ``count`` detections of ``det`` with the highest mean keypoint confidence (over the
    17 joints, a missing one counting 0: a full, confident person beats a fragment), in their original order."""
    return np.sort(np.argsort(-det.confidence.mean(axis=1), kind="stable")[:count])


def _most_confident(det: Detections2D, count: int) -> Detections2D:
    """The ``count`` most confident detections of ``det`` (``_most_confident_rows``)."""
    keep = _most_confident_rows(det, count)
    return det.with_rows(det.pixels[keep], det.confidence[keep], tuple(det.track_ids[i] for i in keep))


class LiftingPipeline:
    """Detections of one synchronised set -> 3D skeletons (ROS-free).

    Args:
        lifter: the runtime lifter.
        cameras: camera name -> calibrated ``Camera`` (may be updated with ``set_camera``).
        config: pipeline settings.
        associate: association function; ``None``: the built-in cross-view association, lifting
            everyone (``config.multi_person``) or the best seen person.
    """

    def __init__(
        self,
        lifter: Lifter,
        cameras: Mapping[str, Camera] | None = None,
        config: PipelineConfig | None = None,
        associate: Associator | None = None,
    ) -> None:
        self.lifter = lifter
        self.config = config or PipelineConfig()
        self.cameras: dict[str, Camera] = dict(cameras or {})
        cfg = self.config
        #: The built-in cross-view associator (``None`` with a custom ``associate``); in single-person
        #: mode its best seen person is lifted (``association.best_person``).
        self.associator: MultiViewAssociator | None = None
        if associate is None:
            associate = self.associator = MultiViewAssociator(
                self.cameras, min_views=cfg.min_views, min_keypoints=cfg.min_keypoints_per_view,
                min_confidence=cfg.min_joint_confidence, max_ray_distance_m=cfg.max_ray_distance_m,
                track_hint_bonus_m=cfg.track_hint_bonus_m,
                ghost_check=cfg.ghost_check)  # reads self.cameras, kept current by set_camera
        self._associate = associate
        self.tracker = Tracker(cfg.tracking) if cfg.tracking is not None else None
        self.smoother = SkeletonSmoother(cfg.smoothing) if cfg.smoothing is not None else None
        up = None if cfg.world_up is None else np.asarray(cfg.world_up, dtype=np.float64)
        #: Up in the world frame: configured, or estimated from the rig and the people (``geometry.world_up``).
        self.world_up = WorldUpEstimator(WorldUpConfig(up=None if up is None else up / np.linalg.norm(up)), log)
        self.world_up.set_cameras(list(self.cameras.values()))
        self.counters: Counter[str] = Counter()
        self.latency = LatencyStats()
        #: Time of the whole ``process`` call per set (checks, association, lift, tracking), seconds.
        self.set_latency = LatencyStats()
        self._batches: dict[tuple[int, ...], CameraBatch] = {}
        #: Called with a ``SetRecord`` after every ``process`` (evaluation hooks in; ``None``: off).
        self.observer: Callable[[SetRecord], None] | None = None
        #: person_id -> (12,) ``single_view.BONES`` lengths measured from several cameras (running mean), metres.
        self._bones: dict[int, np.ndarray] = {}
        #: person_id -> (camera, where its body is) while one camera sees the person.
        self._ranges: dict[int, tuple[str, BodyState]] = {}
        #: person_id -> recent (stamp_ns, (17, 3) joints two or more cameras saw, NaN elsewhere, world metres)
        #: of its multi-view hits with at least ``_ANCHOR_JOINTS`` such joints.
        self._anchors: dict[int, deque] = {}
        self._stamp_ns = 0

    def set_camera(self, name: str, camera: Camera | None) -> None:
        """Install or remove (``None``) the calibration of a camera."""
        if camera is None:
            self.cameras.pop(name, None)
        else:
            self.cameras[name] = camera
        self.world_up.set_cameras(list(self.cameras.values()))

    def _follow_up(self, associator: MultiViewAssociator) -> None:
        """Keep the associator's floor test on the current up direction."""
        check = associator.options.get("ghost_check")
        if isinstance(check, GhostCheck) and check.floor_z_m is not None:
            up = tuple(float(v) for v in self.world_up.up)
            if up != check.up:
                associator.options["ghost_check"] = dataclasses.replace(check, up=up)

    def _count(self, problems: tuple[Problem, ...] | list[Problem]) -> None:
        """Count problems found while preparing a view (``Problem``)."""
        for key, message, amount in problems:
            if message:
                count_problem(self.counters, key, message, log, amount=amount)
            else:
                self.counters[key] += amount

    def clean(self, camera: Camera, det: Detections2D) -> Detections2D:
        """Drop non-finite, low-confidence and out-of-image keypoints (counted in ``counters``).

        Also counts the invalid values the input adapter found in the message and dropped
        or clipped (``msg_adapters.inputs.InputDetections2D``; a ``Detections2D`` built
        directly has already lost them): ``keypoints_not_finite/<camera>``,
        ``confidence_out_of_range/<camera>``.
        """
        problems: list[Problem] = []
        cleaned = self._clean(camera, det, problems)
        self._count(problems)
        return cleaned

    def _clean(self, camera: Camera, det: Detections2D, problems: list[Problem]) -> Detections2D:
        """``clean``, its counts appended to ``problems``."""
        for key, amount, what in (
            ("keypoints_not_finite", getattr(det, "nonfinite_keypoints", 0), "keypoints with a NaN/inf position "
             "or confidence dropped"),
            ("confidence_out_of_range", getattr(det, "confidence_out_of_range", 0), "confidences outside [0, 1] "
             "(below 0: keypoint dropped, above 1: clipped to 1)"),
        ):
            if amount:
                problems.append((f"{key}/{camera.name}", f"camera {camera.name!r}: {what}; check the detector's "
                                 "output", int(amount)))
        px, conf = det.pixels.copy(), det.confidence.copy()
        w, h = camera.image_size
        m = self.config.image_margin_px
        finite = np.all(np.isfinite(px), axis=-1)
        present = conf > 0
        low = present & (conf < self.config.min_joint_confidence)
        with np.errstate(invalid="ignore"):
            outside = finite & ((px[..., 0] < -m) | (px[..., 0] > w + m) | (px[..., 1] < -m) | (px[..., 1] > h + m))
        drop = low | outside
        n_out = int((outside & present).sum())
        if n_out:
            problems.append((f"keypoints_out_of_image/{camera.name}",
                             f"camera {camera.name!r}: keypoints outside the {w}x{h} image (+{m:.0f} px margin) "
                             "dropped; check the camera's image size and topic", n_out))
        px[drop] = np.nan
        conf[drop] = 0.0
        return det.with_rows(px, conf, det.track_ids)

    def cap_detections(self, name: str, det: Detections2D) -> Detections2D:
        """Keep the ``max_detections_per_camera`` most confident detections of a view (cleaned keypoints).

        Ranked by mean keypoint confidence over the 17 joints (a missing joint counts 0, so a
        full, confident person beats a fragment); kept detections stay in message order.
        Every cut message is counted (``messages_over_detection_cap/<camera>``, logged the
        1st, 10th, 100th, ... time) and so are the detections cut (``detections_over_cap/<camera>``).
        """
        problems: list[Problem] = []
        kept = self._cap_detections(name, det, problems)
        self._count(problems)
        return kept

    def _cap_detections(self, name: str, det: Detections2D, problems: list[Problem]) -> Detections2D:
        """``cap_detections``, its counts appended to ``problems``."""
        cap = self.config.max_detections_per_camera
        if det.num_persons <= cap:
            return det
        problems.append((f"detections_over_cap/{name}", "", det.num_persons - cap))
        problems.append((f"messages_over_detection_cap/{name}", f"camera {name!r}: {det.num_persons} detections in "
                         f"one message, more than max_detections_per_camera ({cap}): the {cap} most confident kept", 1))
        return _most_confident(det, cap)

    def prepare(self, name: str, det: Detections2D) -> PreparedView:
        """The per-camera work of a set, done for one camera's detections (when its message arrives).

        Cleans the detections (``clean``), keeps the per-camera cap (``cap_detections``) and, with the
        built-in associator, undistorts their keypoints into ``ViewRays``, with the camera's current
        calibration; the counts are left for when the view goes into a set (``process``). A camera
        without calibration gives a view that is not prepared (``camera`` None).
        """
        camera = self.cameras.get(name)
        if camera is None:
            return PreparedView(det, None, self.config)
        problems: list[Problem] = []
        cleaned = self._clean(camera, det, problems)
        usable = self._cap_detections(name, cleaned, problems)
        rays = None
        if self.associator is not None:
            rays = view_rays_many([camera], [usable], self._camera_batch([camera]))[0]
        return PreparedView(det, camera, self.config, usable, rays, usable.num_persons < cleaned.num_persons,
                            tuple(problems))

    def _fit_set_budget(self, views: dict[str, Detections2D], rays: dict[str, ViewRays]) -> bool:
        """Cut the views (and their ``rays``) to ``max_detections_per_set`` detections in all, in place; True
        if any was cut.

        The association's work grows faster than the square of the detections of a set (20 people
        x 8 cameras took about 0.4 s), so the per-camera cap alone does not bound it on a large rig.
        Every view keeps its ``c`` most confident detections, ``c`` the largest count whose total fits
        (at least 1): views under ``c`` keep all of theirs. Counted in ``detections_over_set_budget``
        (logged the 1st, 10th, 100th, ... time).
        """
        budget = self.config.max_detections_per_set
        sizes = [d.num_persons for d in views.values()]
        total = sum(sizes)
        if total <= budget:
            return False
        per_view = budget // len(sizes)
        while sum(min(n, per_view + 1) for n in sizes) <= budget:
            per_view += 1
        per_view = max(per_view, 1)
        for name, det in views.items():
            if det.num_persons > per_view:
                keep = _most_confident_rows(det, per_view)
                views[name] = det.with_rows(det.pixels[keep], det.confidence[keep],
                                            tuple(det.track_ids[i] for i in keep))
                if name in rays:
                    rays[name] = ViewRays(rays[name].points_norm[keep], rays[name].dirs_world[keep])
        cut = total - sum(d.num_persons for d in views.values())
        count_problem(self.counters, "detections_over_set_budget",
                      f"{total} detections in one set, more than max_detections_per_set ({budget}): each camera's "
                      f"{per_view} most confident kept", log, amount=cut)
        return True

    def _choose_people(self, associations: list[Association], views: Mapping[str, Detections2D]
                       ) -> tuple[list[Association], bool]:
        """The people to lift, and whether ``max_people`` cut any.

        Single-person mode with the built-in associator: only the best seen person
        (``association.best_person``); the others are counted in
        ``persons_not_lifted_single_person`` (logged the 1st, 10th, 100th, ... time). Otherwise
        at most ``max_people``, most cameras then most confident first, in the association's
        order; the rest are counted in ``persons_over_max_people``.
        """
        if self.associator is not None and not self.config.multi_person:
            chosen = best_person(associations, views)
            if len(associations) > len(chosen):
                count_problem(self.counters, "persons_not_lifted_single_person",
                              f"{len(associations)} people seen in one set with multi_person.enabled false: only the "
                              "best seen one is lifted (set multi_person.enabled true to lift everyone)", log,
                              amount=len(associations) - len(chosen))
            return chosen, False
        cap = self.config.max_people
        if len(associations) <= cap:
            return list(associations), False
        rank = sorted(range(len(associations)), key=lambda k: (-len(associations[k].members),
                                                               -summed_confidence(associations[k], views), k))
        count_problem(self.counters, "persons_over_max_people",
                      f"{len(associations)} people in one set, more than max_people ({cap}): the {cap} best seen "
                      "lifted", log, amount=len(associations) - cap)
        return [associations[k] for k in sorted(rank[:cap])], True

    def _camera_batch(self, cams: list[Camera]) -> CameraBatch:
        """``CameraBatch`` of these camera objects, kept while they stay the same (a few rigs cached)."""
        key = tuple(map(id, cams))
        batch = self._batches.get(key)
        if batch is None or batch.cameras != tuple(cams):
            if len(self._batches) >= 64:
                self._batches.pop(next(iter(self._batches)))
            batch = self._batches[key] = CameraBatch(cams)
        return batch

    def _ray_arrays(self, groups: list[dict[str, int]], usable: Mapping[str, Detections2D],
                    rays: Mapping[str, ViewRays]) -> RayArrays:
        """The lifter's padded inputs of the associated people from the views' ``ViewRays``.

        The same arrays as ``runtime.views_to_arrays`` (cameras of a person in name order, padded
        to the most views), without undistorting the keypoints again.
        """
        p, v, j = len(groups), max(len(g) for g in groups), NUM_JOINTS
        centres = np.zeros((p, v, 3))
        proj = np.zeros((p, v, 3, 4))
        proj[..., :3, :3] = np.eye(3)
        focal = np.ones((p, v))
        conf = np.zeros((p, v, j))
        norm = np.full((p, v, j, 2), np.nan)
        dirs = np.zeros((p, v, j, 3))
        slots: dict[str, list[tuple[int, int, int]]] = {}  # camera -> (person, view slot, detection)
        for i, members in enumerate(groups):
            for k, name in enumerate(sorted(members)):
                slots.setdefault(name, []).append((i, k, members[name]))
        for name, rows in slots.items():  # one gather per camera
            cam = self.cameras[name]
            ii, kk, dd = np.array(rows).T
            centres[ii, kk] = cam.centre_world
            proj[ii, kk] = cam.projection_matrix
            focal[ii, kk] = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
            conf[ii, kk] = usable[name].confidence[dd]
            norm[ii, kk] = rays[name].points_norm[dd]
            dirs[ii, kk] = rays[name].dirs_world[dd]
        mask = np.all(np.isfinite(norm), axis=-1) & np.isfinite(conf) & (conf > 0)
        return RayArrays(
            ray_dirs=np.where(mask[..., None], np.nan_to_num(dirs), 0.0),
            cam_centres=centres,
            confidence=np.where(mask, np.clip(np.nan_to_num(conf), 0.0, 1.0), 0.0),
            joint_mask=mask,
            points_norm=np.where(mask[..., None], norm, np.nan),
            projections=proj,
            focal_px=focal,
        )

    def _single_view_candidates(self, associations: list[Association], usable: Mapping[str, Detections2D]
                                ) -> list[tuple[str, int]]:
        """``(camera, detection)`` of every detection no person of two or more cameras holds, with at
        least ``single_view.min_keypoints`` keypoints (the association's one-camera people included)."""
        cfg = self.config.single_view
        assert cfg is not None
        taken = {(c, i) for a in associations if len(a.members) >= 2 for c, i in a.members.items()}
        out = []
        for name in sorted(usable):
            conf = usable[name].confidence
            enough = (conf >= self.config.min_joint_confidence).sum(axis=1) >= cfg.min_keypoints
            out += [(name, int(i)) for i in np.flatnonzero(enough) if (name, int(i)) not in taken]
        return out

    def _person_range(self, stamp_ns: int, pid: int, camera: str, centre: np.ndarray, dirs: np.ndarray,
                      weights: np.ndarray, predicted: np.ndarray, lifted_range_m: float | None = None
                      ) -> float | None:
        """The torso range of tracked person ``pid`` from ``camera`` (its ``BodyState``, started here when
        the person has just come to one camera or changed camera), metres; None without a torso.

        The measurement folded in is ``lifted_range_m`` (the lifter's single-view skeleton's torso range)
        where given, else the range the person's bones give."""
        cfg = self.config.single_view
        assert cfg is not None
        bones = self._bones.get(pid)
        if lifted_range_m is not None:
            measured, relative_sd = lifted_range_m, cfg.lifter_range_noise
        else:
            measured = range_from_bones(np.nan_to_num(dirs), weights > 0, BONE_LENGTHS_M if bones is None else bones)
            angle = bone_angle(np.nan_to_num(dirs), weights > 0)
            focal = 0.5 * float(self.cameras[camera].K[0, 0] + self.cameras[camera].K[1, 1])
            relative_sd = None if not angle else max(cfg.min_range_noise, cfg.keypoint_noise_px / (angle * focal))
        view = np.sum(np.where((weights > 0)[:, None], np.nan_to_num(dirs) * weights[:, None], 0.0), axis=0)
        view /= max(float(np.linalg.norm(view)), 1e-9)
        state = self._ranges.get(pid)
        if state is None or state[0] != camera:
            anchors = [(t, a[TORSO].mean(axis=0)) for t, a in self._anchors.get(pid, ())
                       if np.all(np.isfinite(a[TORSO]))]
            if anchors:  # seen well by several cameras: the torso's last position and velocity
                t_last, last = anchors[-1]
                recent = [(t, a) for t, a in anchors if t_last - t <= _ANCHOR_WINDOW_NS]
                # the median of the velocities from each recent hit to the last (robust to a wrong hit)
                steps = [(last - a) / ((t_last - t) * 1e-9) for t, a in recent if t_last - t >= _MIN_STEP_NS]
                velocity = np.median(np.stack(steps), axis=0) if len(steps) >= 2 else np.zeros(3)
                up = np.asarray(self.world_up.up, dtype=np.float64)
                velocity = velocity - float(velocity @ up) * up  # people walk; a torso's bob is no motion
                speed = float(np.linalg.norm(velocity))
                if speed > self.tracker.config.max_speed_mps:
                    velocity *= self.tracker.config.max_speed_mps / speed
                body = BodyState(t_last, last, velocity, 0.1)
            else:
                torso = predicted[TORSO].mean(axis=0)
                if not np.all(np.isfinite(torso)):
                    return None
                body = BodyState(stamp_ns, torso, np.zeros(3), 0.3 * float(np.linalg.norm(torso - centre)))
            state = self._ranges[pid] = (camera, body)
        return state[1].update(stamp_ns, centre, view, measured, relative_sd, cfg)

    def _reacquire(self, stamp_ns: int, multi: list[Skeleton3D], members: list[dict[str, int]],
                   usable: Mapping[str, Detections2D], rays: Mapping[str, ViewRays] | None) -> dict[int, int]:
        """Multi-view skeletons that continue a track the tracker's 3D gate would miss: index -> person_id.

        A track fed by a single camera has a guessed depth, and a skeleton lifted while a person enters a
        second camera's view (a few joints there) can be off in depth too, so the same person may be
        further from its track than the tracker's 3D gate although each camera sees it where the track
        predicts. A skeleton no confirmed track matches within that gate is compared with the confirmed
        tracks no skeleton matches by the ray-to-track distance of its detections (the smallest over its
        cameras: the camera that kept seeing the person), as a single view is associated; the gate is
        ``single_view.max_ray_distance_m``, growing while the track coasts. Pairs are chosen by the
        Hungarian method and given to the tracker as ``assigned``, so the id is kept. Needs the views'
        rays (the built-in associator); without them it returns nothing.
        """
        from scipy.optimize import linear_sum_assignment

        cfg, tcfg = self.config.single_view, self.tracker.config
        tracks = self.tracker.predicted(stamp_ns)
        if not tracks or rays is None:
            return {}
        joints = np.stack([np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in multi])
        valid = np.all(np.isfinite(joints), axis=-1)
        pred = np.stack([t[1] for t in tracks])
        d3 = skeleton_distances(pred, joints, valid, min_common_joints=tcfg.min_common_joints)
        gate3 = tcfg.max_distance_m + tcfg.gate_growth_mps * np.array([max(t[2], 0.0) for t in tracks])
        near = d3 <= gate3[:, None]
        free = np.flatnonzero(~near.any(axis=0))
        waiting = np.flatnonzero(~near.any(axis=1))
        if not free.size or not waiting.size:
            return {}
        cost = np.full((waiting.size, free.size), np.inf)
        for c, k in enumerate(free):
            for cam, det in members[k].items():
                if cam in rays and cam in self.cameras:
                    d = ray_track_distances(self.cameras[cam].centre_world, rays[cam].dirs_world[det][None],
                                            usable[cam].confidence[det][None], pred[waiting],
                                            min_common_joints=cfg.min_common_joints)[:, 0]
                    cost[:, c] = np.minimum(cost[:, c], d)
        gate = cfg.max_ray_distance_m + cfg.gate_growth_mps * np.array([max(tracks[r][2], 0.0) for r in waiting])
        gated = np.where(cost <= gate[:, None], cost, 1e9)
        out: dict[int, int] = {}
        for r, c in zip(*linear_sum_assignment(gated), strict=True):
            if gated[r, c] < 1e9:
                out[int(free[c])] = tracks[int(waiting[r])][0]
                self.counters["single_view_reacquired"] += 1
        return out

    def _lift_single_views(self, stamp_ns: int, singles: list[tuple[str, int]], usable: Mapping[str, Detections2D],
                           rays: Mapping[str, ViewRays], multi: list[Skeleton3D], multi_members: list[dict[str, int]],
                           taken: set[int]) -> list[tuple[Skeleton3D, dict[str, int], int | None]]:
        """Skeletons of the one-camera detections ``singles`` (``single_view``; module docstring there).

        A detection whose rays pass within ``single_view.max_ray_distance_m`` of a skeleton of this set
        lifted from several cameras none of which is the detection's (a camera sees a person once), or of
        a single view just placed from another camera, is that person again and dropped
        (``single_view_duplicates``). The others are associated to the confirmed tracks that no
        multi-view skeleton of this set takes (Hungarian on the ray-to-track distance, gated), and placed
        with their track's depth, else with the body-size prior.

        Returns:
            ``(skeleton, {camera: detection}, person_id of its track or None)``, tracked ones first,
            then by summed keypoint confidence.
        """
        from scipy.optimize import linear_sum_assignment

        cfg = self.config.single_view
        assert cfg is not None
        centres = {c: self.cameras[c].centre_world for c, _ in singles}
        dirs = np.stack([rays[c].dirs_world[i] for c, i in singles])  # (N, 17, 3)
        weights = np.stack([usable[c].confidence[i] for c, i in singles])  # (N, 17)
        weights = np.where(np.all(np.isfinite(dirs), axis=-1), weights, 0.0)

        def ray_costs(points: np.ndarray) -> np.ndarray:  # (T, 17, 3) -> (T, N) ray-to-skeleton distances
            out = np.full((len(points), len(singles)), np.inf)
            if len(points):
                for n, (c, _i) in enumerate(singles):
                    out[:, n] = ray_track_distances(centres[c], dirs[n:n + 1], weights[n:n + 1], points,
                                                    min_common_joints=cfg.min_common_joints)[:, 0]
            return out

        keep = np.ones(len(singles), dtype=bool)
        if multi:  # (a skeleton with a detection of the candidate's camera is another person: one per camera)
            joints = np.stack([np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in multi])
            other = np.array([[c not in m for c, _ in singles] for m in multi_members])  # (M, N)
            keep &= ~((ray_costs(joints) <= cfg.max_ray_distance_m) & other).any(axis=0)
        tracks = [t for t in self.tracker.predicted(stamp_ns) if t[0] not in taken] if self.tracker is not None else []
        if tracks and multi:  # tracks a multi-view skeleton of this set will take
            tcfg = self.tracker.config
            pred = np.stack([t[1] for t in tracks])
            joints = np.stack([np.asarray(s.joints_world_m) for s in multi])
            valid = np.stack([np.asarray(s.valid) for s in multi])
            d3 = skeleton_distances(pred, joints, valid, min_common_joints=tcfg.min_common_joints)
            gate = tcfg.max_distance_m + tcfg.gate_growth_mps * np.array([max(t[2], 0.0) for t in tracks])
            tracks = [t for t, near in zip(tracks, (d3 <= gate[:, None]).any(axis=1), strict=True) if not near]
        match: dict[int, int] = {}  # candidate -> index into tracks
        if tracks and keep.any():
            cost = ray_costs(np.stack([t[1] for t in tracks]))
            gate = cfg.max_ray_distance_m + cfg.gate_growth_mps * np.array([max(t[2], 0.0) for t in tracks])
            gated = np.where((cost <= gate[:, None]) & keep[None], cost, 1e9)
            for r, n in zip(*linear_sum_assignment(gated), strict=True):
                if gated[r, n] < 1e9:
                    match[int(n)] = int(r)
        order = sorted(range(len(singles)), key=lambda n: (n not in match, -float(weights[n].sum()), n))
        lifted = self._lift_one_view([singles[n] for n in np.flatnonzero(keep)], usable, rays) if (
            cfg.use_lifter and keep.any()) else {}
        out: list[tuple[Skeleton3D, dict[str, int], int | None]] = []
        placed: list[tuple[str, np.ndarray]] = []  # (camera, joints) of the single views placed
        for n in order:
            if not keep[n]:
                self.counters["single_view_duplicates"] += 1
                continue
            cam, det = singles[n]
            others = [j for c, j in placed if c != cam]
            if n not in match and others:  # the same person as a single view just placed from another camera
                near = ray_costs(np.stack(others))[:, n]
                if (near <= cfg.max_ray_distance_m).any():
                    self.counters["single_view_duplicates"] += 1
                    continue
            joints = cov = None
            net, net_cov = lifted.get(singles[n], (None, None))
            if n in match:
                pid, pred, _coast_s, _velocity = tracks[match[n]]
                if net is not None:  # the lifter's skeleton, scaled about the camera to the track's range
                    net_range = _torso_range(centres[cam], dirs[n], weights[n], net)
                    person = self._person_range(stamp_ns, pid, cam, centres[cam], dirs[n], weights[n], pred, net_range)
                    if person is not None and net_range:
                        scale = float(person / net_range)
                        joints = centres[cam] + (net - centres[cam]) * scale
                        if net_cov is not None:  # scaled with the skeleton, plus the fused range's variance
                            along = np.nan_to_num(dirs[n])
                            cov = scale ** 2 * net_cov + self._ranges[pid][1].range_var_m2 * (
                                along[:, :, None] * along[:, None, :])
                else:
                    person = self._person_range(stamp_ns, pid, cam, centres[cam], dirs[n], weights[n], pred)
                    joints = place_with_track(centres[cam], dirs[n], weights[n], pred, cfg, person)
            with_track = joints is not None
            if joints is None and net is not None:
                joints = net
                if net_cov is not None:  # the network's, plus a range uncertainty of lifter_range_noise
                    along = np.nan_to_num(dirs[n])
                    spread = (cfg.lifter_range_noise * np.linalg.norm(np.nan_to_num(net - centres[cam]), axis=-1)) ** 2
                    cov = net_cov + spread[:, None, None] * (along[:, :, None] * along[:, None, :])
            if joints is None:
                joints = place_with_prior(centres[cam], dirs[n], weights[n], cfg)
            if joints is None:
                self.counters["single_view_no_depth"] += 1
                continue
            valid = np.all(np.isfinite(joints), axis=-1)
            if not valid.any():
                self.counters["single_view_no_depth"] += 1
                continue
            self.counters["single_view_with_track" if with_track else "single_view_without_track"] += 1
            placed.append((cam, joints))
            conf = np.where(valid, np.clip(cfg.confidence_scale * weights[n], 0.0, 1.0), 0.0)
            sk = Skeleton3D(joints, conf, valid, -1, np.full((NUM_JOINTS, 3), np.nan), 1, valid.astype(np.int64),
                            covariance_world_m2=None if cov is None else self._joint_covariance(cov, valid))
            out.append((sk, {cam: det}, tracks[match[n]][0] if with_track else None))
        return out

    def _lift_one_view(self, singles: list[tuple[str, int]], usable: Mapping[str, Detections2D],
                       rays: Mapping[str, ViewRays]
                       ) -> dict[tuple[str, int], tuple[np.ndarray, np.ndarray | None]]:
        """The lifter's skeletons of one-camera detections, one batched call: (camera, detection) -> ((17, 3)
        world joints, NaN where the detection has no keypoint; (17, 3, 3) the network's covariance, world
        m^2, or None without an uncertainty head); left out where fewer than 3 joints come back or one lies
        closer than ``single_view.min_range_m`` in front of the camera (or behind it)."""
        cfg = self.config.single_view
        assert cfg is not None
        res = self.lifter.lift_arrays(self._ray_arrays([{c: i} for c, i in singles], usable, rays),
                                      self.world_up.world_to_lifter())
        out = {}
        for k, (cam, det) in enumerate(singles):
            valid = res.valid[k] & np.all(np.isfinite(res.joints_world_m[k]), axis=-1)
            if int(valid.sum()) < 3:
                continue
            dirs = rays[cam].dirs_world[det]
            ahead = np.sum((res.joints_world_m[k] - self.cameras[cam].centre_world) * np.nan_to_num(dirs), axis=-1)
            if np.any(ahead[valid] < cfg.min_range_m):
                continue
            cov = None if res.covariance_world_m2 is None else res.covariance_world_m2[k]
            out[(cam, det)] = (np.where(valid[:, None], res.joints_world_m[k], np.nan), cov)
        return out

    def _measure_bones(self, skeletons: list[Skeleton3D]) -> None:
        """Fold the bones that two or more cameras saw (both joints) into each tracked person's lengths."""
        alive = {t.person_id for t in self.tracker.tracks} if self.tracker is not None else set()
        for pid in [p for p in self._bones if p not in alive]:
            del self._bones[pid]
        for pid in [p for p in self._ranges if p not in alive]:
            del self._ranges[pid]
        for pid in [p for p in self._anchors if p not in alive]:
            del self._anchors[pid]
        for sk in skeletons:
            if sk.person_id < 0 or sk.views < 2 or sk.joint_views is None:
                continue
            two = (np.asarray(sk.joint_views) >= 2) & np.asarray(sk.valid)
            if int(two.sum()) >= _ANCHOR_JOINTS:
                anchors = self._anchors.setdefault(sk.person_id, deque(maxlen=32))
                anchors.append((self._stamp_ns, np.where(two[:, None], np.asarray(sk.joints_world_m), np.nan)))
            seen = two[BONES[:, 0]] & two[BONES[:, 1]]
            length = np.where(seen, bone_lengths(sk.joints_world_m), np.nan)
            old = self._bones.get(sk.person_id)
            if old is None:
                self._bones[sk.person_id] = length
            else:
                self._bones[sk.person_id] = np.where(np.isfinite(length),
                                                     np.where(np.isfinite(old), 0.9 * old + 0.1 * length, length), old)

    def _joint_covariance(self, cov: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """(..., 17, 3, 3) covariances (one person's or a batch's), NaN where the joint is not ``valid``
        (..., 17) or its covariance is not finite and positive semi-definite (those valid joints counted,
        ``unusable_covariances``)."""
        cov = np.asarray(cov, dtype=np.float64)
        finite = np.all(np.isfinite(cov), axis=(-2, -1))
        cov = np.where(finite[..., None, None], cov, 0.0)
        sym = 0.5 * (cov + np.swapaxes(cov, -1, -2))
        lam = np.linalg.eigvalsh(sym)
        usable = finite & (lam[..., -1] > 0) & (lam[..., 0] >= -1e-9 * lam[..., -1])
        bad = int((valid & ~usable).sum())
        if bad:
            count_problem(self.counters, "unusable_covariances", "the model returned a covariance that is not "
                          "finite and positive semi-definite for a valid joint; published as unknown", log,
                          amount=bad)
        return np.where((valid & usable)[..., None, None], sym, np.nan)

    def process(self, stamp_ns: int, views: Mapping[str, Detections2D | PreparedView]) -> SkeletonFrame:
        """Lift one synchronised set.

        Args:
            stamp_ns: reference stamp of the set (nanoseconds).
            views: camera name -> detections, or the view ``prepare`` made of them (used as it is while the
                camera's calibration and the config are still those it was prepared with).

        Returns:
            The frame; empty when no person has enough views.
        """
        start = time.perf_counter()
        self._stamp_ns = int(stamp_ns)
        limited = False
        usable: dict[str, Detections2D] = {}
        view_rays: dict[str, ViewRays] = {}  # undistorted once, for the association and the lifter
        for name, view in views.items():
            cam = self.cameras.get(name)
            if cam is None:
                count_problem(self.counters, f"no_calibration/{name}",
                              f"camera {name!r}: no valid calibration yet; its keypoints are ignored until "
                              "camera_info / the calibration file provides one", log)
                continue
            if not isinstance(view, PreparedView):
                view = self.prepare(name, view)
            elif view.camera is not cam or view.config is not self.config:
                view = self.prepare(name, view.detections)
            self._count(view.problems)
            usable[name] = view.usable
            limited |= view.capped
            if view.rays is not None:
                view_rays[name] = view.rays
        limited |= self._fit_set_budget(usable, view_rays)
        rays: dict[str, ViewRays] | None = None
        to_lifter = self.world_up.world_to_lifter()
        if self.associator is not None:
            self._follow_up(self.associator)
            rays = {n: view_rays[n] for n in sorted(usable)}
            associations = self.associator.associate(usable, rays)
        else:
            associations = self._associate(usable)
        singles: list[tuple[str, int]] = []  # (camera, detection) seen by no other camera
        if self.config.single_view is not None:
            singles = self._single_view_candidates(associations, usable)
            associations = [a for a in associations if len(a.members) >= 2]
        associations, cut = self._choose_people(associations, usable)
        limited |= cut
        groups: list[dict[str, int]] = []
        for assoc in associations:
            members = {c: i for c, i in assoc.members.items() if c in usable}
            if len(members) < self.config.min_views:
                self.counters["persons_below_min_views"] += 1
                continue
            groups.append(members)
        skeletons: list[Skeleton3D] = []
        lifted: list[dict[str, int]] = []
        if groups:
            t0 = time.perf_counter()
            if rays is None:  # a custom associator: the lifter undistorts the pixels itself
                persons = [PersonViews(cameras=[self.cameras[c] for c in sorted(members)],
                                       pixels=np.stack([usable[c].pixels[members[c]] for c in sorted(members)]),
                                       confidence=np.stack([usable[c].confidence[members[c]] for c in sorted(members)]))
                           for members in groups]
                res = self.lifter.lift(persons, to_lifter)
            else:
                res = self.lifter.lift_arrays(self._ray_arrays(groups, usable, rays), to_lifter)
            self.latency.add(time.perf_counter() - t0)
            self.world_up.add_skeletons(res.triangulated_world_m)
            valid_all = res.valid & np.all(np.isfinite(res.joints_world_m), axis=-1)
            covs = None if res.covariance_world_m2 is None else self._joint_covariance(res.covariance_world_m2,
                                                                                        valid_all)
            for k in range(len(groups)):
                valid = valid_all[k]
                if not valid.any():
                    self.counters["persons_without_valid_joints"] += 1
                    continue
                joints = np.where(valid[:, None], res.joints_world_m[k], np.nan)
                cov = None if covs is None else covs[k]
                skeletons.append(Skeleton3D(joints, np.where(valid, res.confidence[k], 0.0), valid, -1,
                                            res.triangulated_world_m[k], len(groups[k]),
                                            np.where(valid, res.num_views[k], 0).astype(np.int64),
                                            covariance_world_m2=cov))
                lifted.append(groups[k])
        assigned: dict[int, int] = {}
        if self.config.single_view is not None and self.tracker is not None and skeletons:
            assigned = self._reacquire(stamp_ns, skeletons, lifted, usable, rays)
        if singles and (self.config.multi_person or not skeletons):
            if rays is None:
                names = sorted({c for c, _ in singles})
                cams = [self.cameras[n] for n in names]
                rays = dict(zip(names, view_rays_many(cams, [usable[n] for n in names]), strict=True))
            extra = self._lift_single_views(stamp_ns, singles, usable, rays, skeletons, lifted, set(assigned.values()))
            if not self.config.multi_person:
                extra = extra[:1]
            for sk, members, pid in extra:
                if pid is not None:
                    assigned[len(skeletons)] = pid
                skeletons.append(sk)
                lifted.append(members)
        if self.tracker is not None:  # every set, also empty ones: misses age the tracks
            skeletons = list(self.tracker.update(stamp_ns, skeletons, assigned))
            if self.config.single_view is not None:
                self._measure_bones(skeletons)
                for sk in skeletons:  # a person seen by several cameras again: its single-view state goes
                    if sk.person_id >= 0 and sk.views >= 2:
                        self._ranges.pop(sk.person_id, None)
            self.counters["tracks_born"] = self.tracker.counters["births"]
        if self.smoother is not None:
            skeletons = list(self.smoother.update(stamp_ns, skeletons))
        self.counters["sets_processed"] += 1
        if skeletons:
            self.counters["sets_with_skeletons"] += 1
        if limited:
            self.counters["sets_limited"] += 1
        if self.observer is not None:
            self.observer(SetRecord(int(stamp_ns), usable, tuple(groups), tuple(lifted)))
        self.set_latency.add(time.perf_counter() - start)
        return SkeletonFrame(int(stamp_ns), self.config.world_frame, tuple(skeletons), tuple(sorted(usable)))
