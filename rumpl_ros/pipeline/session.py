"""A lifting session: messages in, skeleton frames out (ROS-free).

This is the one core that both drivers run: the live node feeds it messages from
subscriptions, bag replay feeds it messages read from a bag, in header-stamp
order. It owns per-camera calibration state, message conversion (``msg_adapters``),
the variable-N synchroniser and the per-set lifting pipeline, and keeps counts of
everything it drops, with the reason.

Camera calibration comes from a rig file (intrinsics + extrinsics), from
``camera_info`` messages (intrinsics) plus extrinsics from the rig file or from
transforms (``on_transform``: the pose of the camera optical frame in the world).

A camera of format ``hri_bodies`` (ROS4HRI: a tracked-ids list and one ``Skeleton2D`` topic
per body) gets its messages through ``on_tracked_bodies`` and ``on_body_skeleton``; a
``BodyMerger`` (``pipeline.hri_bodies``) makes one message per stamp of them, which then
goes the way of any camera's message.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from msg_adapters import AdapterError, get_input_adapter
from rumpl_ros.geometry import Camera, CameraError
from rumpl_ros.geometry.calibration import camera_from_camera_info, pose_from_tf
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.types import Detections2D, SkeletonFrame

from .hri_bodies import HRI_BODIES_FORMAT, BodyMergeConfig, BodyMerger
from .lifting import LiftingPipeline, PipelineConfig, PreparedView
from .problems import count_problem
from .stamp_clock import StampClock
from .sync import ApproxTimeSync, SyncPolicy

__all__ = ["CameraSource", "CameraState", "LiftingSession", "SessionConfig"]

log = logging.getLogger("rumpl.session")


@dataclass(frozen=True)
class CameraSource:
    """Where one camera's data come from.

    Attributes:
        name: camera name (key of the rig and of the synchroniser).
        format: input adapter name (``msg_adapters.INPUT_ADAPTERS``), or ``hri_bodies`` (ROS4HRI tracked
            bodies, each body's ``Skeleton2D`` through the ``hri_skeleton2d`` adapter).
        calibration: a full ``Camera`` from a rig file, or ``None``.
        use_camera_info: intrinsics come from ``camera_info`` messages (they override the rig file's).
        optical_frame: expected ``header.frame_id`` of its messages ('' = accept any).
        keypoints_rectified: its keypoints are pixels of the rectified image (a detector run on
            ``image_rect``): the pipeline then sees ``Camera.for_rectified_pixels()`` (``P``'s
            intrinsics, no distortion, the rectification folded into the pose).
    """

    name: str
    format: str = "yolo"
    calibration: Camera | None = None
    use_camera_info: bool = False
    optical_frame: str = ""
    keypoints_rectified: bool = False


@dataclass(frozen=True)
class SessionConfig:
    """Synchroniser and pipeline settings of a session (durations in nanoseconds).

    ``jump_back_ns`` / ``jump_forward_ns``: time-jump thresholds of the synchroniser
    (``SyncPolicy``); after a jump the tracks and the smoothing start again. ``hri_bodies``: the
    merge timeout and grace period of ``hri_bodies`` cameras.
    """

    slop_ns: int = 15_000_000
    deadline_ns: int = 100_000_000
    min_views: int = 2
    max_queue: int = 32
    jump_back_ns: int = 500_000_000
    jump_forward_ns: int = 10_000_000_000
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    hri_bodies: BodyMergeConfig = field(default_factory=BodyMergeConfig)


def _has_pose(camera: Camera, R: np.ndarray, t: np.ndarray) -> bool:
    """The camera's world-to-camera pose is exactly ``(R, t)``."""
    return np.array_equal(camera.R, R) and np.array_equal(camera.t, t)


def keypoints_adapter_name(fmt: str) -> str:
    """The input adapter that converts a camera format's keypoint messages (``hri_bodies``: ``hri_skeleton2d``)."""
    return "hri_skeleton2d" if fmt == HRI_BODIES_FORMAT else fmt


@dataclass
class CameraState:
    """Mutable per-camera state: calibration, last camera_info, arrivals."""

    source: CameraSource
    camera: Camera | None = None
    pose: tuple[np.ndarray, np.ndarray] | None = None
    info_signature: tuple | None = None
    frame_id: str = ""
    arrivals_ns: deque = field(default_factory=lambda: deque(maxlen=300))
    last_stamp_ns: int | None = None
    pending_info: Any = None
    bodies: BodyMerger | None = None


class LiftingSession:
    """Messages -> synchronised sets -> skeleton frames.

    Args:
        sources: the cameras.
        lifter: the runtime lifter.
        config: synchroniser and pipeline settings.
    """

    def __init__(self, sources: list[CameraSource], lifter: Lifter, config: SessionConfig | None = None) -> None:
        self.config = config or SessionConfig()
        names = [s.name for s in sources]
        self.sync: ApproxTimeSync[PreparedView] = ApproxTimeSync(SyncPolicy(
            cameras=tuple(names), slop_ns=self.config.slop_ns, min_views=self.config.min_views,
            deadline_ns=self.config.deadline_ns, max_queue=self.config.max_queue,
            jump_back_ns=self.config.jump_back_ns, jump_forward_ns=self.config.jump_forward_ns))
        self._epoch = 0  # the synchroniser's time jumps the tracker and smoother have followed
        #: receive - stamp of recent messages on the synchroniser's timeline (restarted at a time jump).
        self._stamp_clock = StampClock()
        self.pipeline = LiftingPipeline(lifter, {}, self.config.pipeline)
        self.cameras: dict[str, CameraState] = {}
        for s in sources:
            get_input_adapter(keypoints_adapter_name(s.format))  # fail early on an unknown format
            state = CameraState(s)
            if s.format == HRI_BODIES_FORMAT:
                state.bodies = BodyMerger(s.name, self.config.hri_bodies, report=self._count,
                                          jump_back_ns=self.config.jump_back_ns)
            if s.calibration is not None:
                state.pose = (s.calibration.R, s.calibration.t)
                state.frame_id = s.optical_frame or s.calibration.frame_id
                if not s.use_camera_info:
                    self._install(state, s.calibration)
            self.cameras[s.name] = state
        self.counters: Counter[str] = Counter()

    # ------------------------------------------------------------------ diagnostics helpers
    def warn_once(self, key: str, message: str) -> None:
        """Count a problem under ``key``; log it the 1st, 10th, 100th, ... time (with the count)."""
        count_problem(self.counters, key, message, log)

    def _count(self, key: str, message: str, amount: int = 1) -> None:
        count_problem(self.counters, key, message, log, amount)

    def _install(self, state: CameraState, camera: Camera | None) -> None:
        """Keep ``camera`` (raw-image calibration, optical-frame pose) and give the pipeline the model of its pixels.

        Raises:
            CameraError: the camera's keypoints are rectified but it has no usable rectified projection.
        """
        pixels_camera = camera.for_rectified_pixels() if camera is not None and state.source.keypoints_rectified \
            else camera
        state.camera = camera
        self.pipeline.set_camera(state.source.name, pixels_camera)

    # ------------------------------------------------------------------ calibration inputs
    def on_camera_info(self, name: str, msg: Any) -> None:
        """Validate and cache a camera's intrinsics (only re-validated when the message changes)."""
        state = self.cameras.get(name)
        if state is None or not state.source.use_camera_info:
            return
        try:
            signature = (tuple(np.asarray(msg.k, dtype=float)), tuple(np.asarray(msg.d, dtype=float)),
                         int(msg.width), int(msg.height), str(msg.distortion_model), str(msg.header.frame_id),
                         tuple(np.asarray(getattr(msg, "r", ()), dtype=float)),
                         tuple(np.asarray(getattr(msg, "p", ()), dtype=float)))
        except (AttributeError, TypeError, ValueError) as exc:
            self.warn_once(f"camera_info_malformed/{name}", f"camera {name!r}: malformed camera_info ({exc}); ignored")
            return
        if signature == state.info_signature:
            return
        frame = signature[5].lstrip("/")
        if state.frame_id and frame and frame != state.frame_id.lstrip("/"):
            self.warn_once(f"camera_info_frame/{name}/{frame}", f"camera {name!r}: camera_info in frame {frame!r} "
                           f"but the camera's optical frame is {state.frame_id!r}; camera_info ignored")
            return
        state.info_signature = signature
        if not state.frame_id and frame:
            state.frame_id = frame
        if state.pose is None:
            self.warn_once(f"no_extrinsics/{name}", f"camera {name!r}: camera_info received but no extrinsics yet "
                           "(calibration file entry or transform world <- optical frame)")
            state.pending_info = msg
            return
        self._build_from_info(state, msg)

    def _build_from_info(self, state: CameraState, msg: Any) -> None:
        name = state.source.name
        R, t = state.pose
        previous = state.camera
        try:
            cam = camera_from_camera_info(msg, R, t, name=name)
            self._install(state, cam)
        except CameraError as exc:
            keep = "keeping the previous calibration" if previous else "camera unusable until fixed"
            self.warn_once(f"camera_info_invalid/{name}", f"camera {name!r}: invalid camera_info, {exc}; {keep}")
            return
        log.info("camera %r: calibration %s (%dx%d, %s%s)", name, "updated" if previous else "received",
                 cam.image_size[0], cam.image_size[1], cam.distortion_model,
                 ", keypoints in the rectified image" if state.source.keypoints_rectified else "")

    def set_extrinsics(self, name: str, R: np.ndarray, t: np.ndarray) -> None:
        """World-to-camera-optical pose of a camera (e.g. from TF).

        The pose of the installed camera again (a static rig's transform looked up for every message)
        keeps that camera object, so the views prepared with it stay valid.
        """
        state = self.cameras.get(name)
        if state is None:
            return
        state.pose = (np.asarray(R, dtype=float), np.asarray(t, dtype=float))
        pending, state.pending_info = state.pending_info, None
        if pending is not None:
            self._build_from_info(state, pending)
        elif state.camera is not None and not _has_pose(state.camera, *state.pose):
            try:
                self._install(state, state.camera.with_pose(*state.pose))
            except CameraError as exc:
                self.warn_once(f"bad_extrinsics/{name}", f"camera {name!r}: invalid extrinsics: {exc}")

    def on_transform(self, parent_frame: str, child_frame: str, translation: Any, rotation_xyzw: Any) -> None:
        """A transform (e.g. from ``/tf_static``): used when parent is the world and child a camera frame."""
        if parent_frame.lstrip("/") != self.config.pipeline.world_frame.lstrip("/"):
            return
        for name, state in self.cameras.items():
            frame = state.source.optical_frame or state.frame_id
            if frame and frame.lstrip("/") == child_frame.lstrip("/"):
                try:
                    R, t = pose_from_tf(translation, rotation_xyzw)
                except (CameraError, ValueError) as exc:
                    self.warn_once(f"bad_transform/{name}", f"camera {name!r}: unusable transform: {exc}")
                    continue
                self.set_extrinsics(name, R, t)

    # ------------------------------------------------------------------ keypoints
    def on_keypoints(self, name: str, msg: Any, receive_ns: int | None = None) -> list[SkeletonFrame]:
        """Convert one keypoint message, synchronise it, lift what becomes complete."""
        state = self.cameras.get(name)
        if state is None:
            self.warn_once(f"unknown_camera/{name}", f"keypoints for unknown camera {name!r} ignored")
            return []
        det = self._convert(state, msg)
        return [] if det is None else self._on_detections(state, det, receive_ns)

    def _convert(self, state: CameraState, msg: Any, track_id: str = "") -> Detections2D | None:
        """A keypoint message through its camera's input adapter; ``None`` (counted) when it cannot be used."""
        name = state.source.name
        adapter = get_input_adapter(keypoints_adapter_name(state.source.format))
        image_size = state.camera.image_size if state.camera is not None else None
        if adapter.needs_image_size and image_size is None:
            self.warn_once(f"no_image_size/{name}", f"camera {name!r}: {adapter.name} keypoints need the image size; "
                           "waiting for its calibration")
            return None
        try:
            return adapter.convert(msg, camera=name, image_size=image_size, track_id=track_id)
        except AdapterError as exc:
            self.warn_once(f"bad_keypoints/{name}", f"camera {name!r}: keypoint message rejected: {exc}")
            return None

    def _on_detections(self, state: CameraState, det: Detections2D, receive_ns: int | None) -> list[SkeletonFrame]:
        """One camera message's detections: frame check, arrival statistics, per-camera preparation
        (``LiftingPipeline.prepare``: done now, so a set's last message leaves less to do), synchronisation,
        lifting."""
        name = state.source.name
        expected = state.source.optical_frame or state.frame_id
        if expected and det.frame_id and det.frame_id.lstrip("/") != expected.lstrip("/"):
            self.warn_once(f"unknown_frame/{name}/{det.frame_id}", f"camera {name!r}: keypoints in frame "
                           f"{det.frame_id!r} but the camera's optical frame is {expected!r}; message dropped")
            return []
        if receive_ns is not None:
            if state.arrivals_ns and receive_ns < state.arrivals_ns[-1][0]:  # the node's clock went back
                state.arrivals_ns.clear()  # (use_sim_time with a looping /clock): rates restart
            state.arrivals_ns.append((receive_ns, det.stamp_ns))
        state.last_stamp_ns = det.stamp_ns
        jumps = self.sync.time_jumps
        sets = self.sync.push(name, det.stamp_ns, self.pipeline.prepare(name, det))
        if receive_ns is not None:
            if self.sync.time_jumps != jumps:  # the receive clock maps onto the new timeline differently
                self._stamp_clock.clear()
            clock_ns = self.sync.clock_ns
            if clock_ns is not None and det.stamp_ns <= clock_ns:  # not held as a jump ahead, not a leftover
                self._stamp_clock.add(receive_ns, det.stamp_ns)
        return self._lift_sets(sets)

    # ------------------------------------------------------------------ ROS4HRI tracked bodies
    def _body_camera(self, name: str) -> CameraState | None:
        state = self.cameras.get(name)
        if state is None or state.bodies is None:
            self.warn_once(f"not_hri_bodies/{name}", f"tracked bodies for camera {name!r}, which is not an "
                           f"{HRI_BODIES_FORMAT} camera; ignored")
            return None
        return state

    def on_tracked_bodies(self, name: str, msg: Any, receive_ns: int | None = None) -> list[SkeletonFrame]:
        """A camera's ROS4HRI tracked-ids list (``hri_msgs/IdsList``); lifts what the bodies' messages complete.

        Its ``header.stamp`` is the merger's stamp time (when set; else the newest skeleton's stamp).
        """
        state = self._body_camera(name)
        if state is None:
            return []
        try:
            ids = [str(i) for i in msg.ids]
            stamp = msg.header.stamp
            stamp_ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        except (AttributeError, TypeError, ValueError) as exc:
            self.warn_once(f"bad_tracked_ids/{name}", f"camera {name!r}: malformed tracked-ids list ({exc}); ignored")
            return []
        return self._on_merged(state, state.bodies.on_tracked(ids, stamp_ns or None), receive_ns)

    def on_body_skeleton(self, name: str, body_id: str, msg: Any, receive_ns: int | None = None
                         ) -> list[SkeletonFrame]:
        """One body's ``hri_msgs/Skeleton2D`` of an ``hri_bodies`` camera; lifts what it completes."""
        state = self._body_camera(name)
        if state is None:
            return []
        det = self._convert(state, msg, track_id=body_id)
        if det is None:
            return []
        return self._on_merged(state, state.bodies.on_skeleton(body_id, det), receive_ns)

    def followed_body_ids(self, name: str) -> set[str]:
        """Body ids of an ``hri_bodies`` camera whose skeleton topics should be subscribed (empty for others)."""
        state = self.cameras.get(name)
        return state.bodies.followed_ids() if state is not None and state.bodies is not None else set()

    def _on_merged(self, state: CameraState, merged: list[Detections2D], receive_ns: int | None
                   ) -> list[SkeletonFrame]:
        frames: list[SkeletonFrame] = []
        for det in merged:
            frames += self._on_detections(state, det, receive_ns)
        return frames

    def _body_mergers(self) -> list[CameraState]:
        return [state for state in self.cameras.values() if state.bodies is not None]

    # ------------------------------------------------------------------ deciding sets
    def poll(self, now_ns: int) -> list[SkeletonFrame]:
        """Send the tracked-body messages and decide the sets whose timeout or deadline passed at stamp ``now_ns``."""
        frames: list[SkeletonFrame] = []
        for state in self._body_mergers():
            frames += self._on_merged(state, state.bodies.poll(now_ns), None)
        return frames + self._lift_sets(self.sync.poll(now_ns))

    def flush(self) -> list[SkeletonFrame]:
        """Decide everything pending (end of a recording), the tracked-body messages first."""
        frames: list[SkeletonFrame] = []
        for state in self._body_mergers():
            frames += self._on_merged(state, state.bodies.flush(), None)
        return frames + self._lift_sets(self.sync.flush())

    def _lift_sets(self, sets: list) -> list[SkeletonFrame]:
        frames = []
        for s in sets:
            if s.epoch != self._epoch:  # a time jump: no track or smoothing carries across it
                self._epoch = s.epoch
                if self.pipeline.tracker is not None:
                    self.pipeline.tracker.reset()
                if self.pipeline.smoother is not None:
                    self.pipeline.smoother.reset()
            views = {cam: payload for cam, (_stamp, payload) in s.members.items()}
            frames.append(self.pipeline.process(s.stamp_ns, views))
        return frames

    def stamp_clock_offset_ns(self, receive_now_ns: int | None = None) -> int | None:
        """``receive - stamp`` at receive time ``receive_now_ns``: maps the receive clock onto stamp time.

        The lower envelope of recent messages' offsets with its drift (:class:`~.stamp_clock.StampClock`),
        so stamps that run slower or faster than the receive clock (a bag played at another rate) are
        followed. Only messages on the synchroniser's timeline count, and only since its last time jump.
        """
        return self._stamp_clock.offset_ns(receive_now_ns)

    def camera_rates(self, now_ns: int) -> Mapping[str, tuple[float, float]]:
        """Per camera: (message rate over the last 2 s in Hz, age of the last message in s; inf if none).

        Arrivals after ``now_ns`` (the node's clock went back: ``use_sim_time`` with a looping ``/clock``)
        do not count; a camera with only such arrivals has age inf until its next message.
        """
        out = {}
        for name, st in self.cameras.items():
            recent = [r for r, _ in st.arrivals_ns if 0 <= now_ns - r <= 2_000_000_000]
            past = [r for r, _ in st.arrivals_ns if r <= now_ns]
            age = (now_ns - past[-1]) / 1e9 if past else float("inf")
            out[name] = (len(recent) / 2.0, age)
        return out
