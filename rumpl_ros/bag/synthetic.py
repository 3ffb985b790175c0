"""Synthetic multi-camera recordings as bags: mocap motion, a seeded static rig, a 2D detector error model.

:func:`synthesize_scene` builds the data (ROS-free numpy); :func:`write_scene_bag`
writes it as a rosbag2 MCAP bag with the topics of ``docs/bags.md``:

* ``/tf_static``: world -> ``<cam>_optical_frame`` for every camera (one latched message);
* ``/<cam>/camera_info``: ``sensor_msgs/CameraInfo`` with every frame;
* the 2D keypoints of each camera in one of the input formats (``keypoints_cloud``
  on ``/<cam>/keypoints``, ``yolo`` on ``/<cam>/yolo/detections``,
  ``hri_skeleton2d`` on ``/<cam>/humans/bodies/body0/skeleton2d``);
* ``/ground_truth/skeletons``: the true 3D joints in the structured skeleton cloud.

The motion is a contiguous clip of a CMU trial (by default of the held-out test
subjects) at the requested rate, centred in the room with a seeded heading. The
rig is sampled once (``rumpl_ros.synth.scene.sample_rig``, mild seeded lens
distortion added) and stays fixed. Each camera's stamps carry a constant offset
and a per-frame jitter of a few milliseconds, and the pose each camera sees is
the motion at *its* stamp, so the views of a set are really a few ms apart. The
2D errors come from ``rumpl_ros.synth.noise.corrupt_keypoints``. Log times are
stamp + a random detector latency, so log order is not stamp order.

With ``people`` > 1 (2..6, :func:`synthesize_scene` -> :func:`_synthesize_crowd`) the
scene holds that many clips, each put on a straight path through a common area
near the room's centre (headings spread over the half circle, crossing times
spread over the clip), all seen by the one rig; a joint of a person that lies
behind another person's projected torso (a capsule test) is mostly dropped,
otherwise kept at a low confidence. Every keypoint message then carries every
person the camera detects, in a shuffled order per frame, with a per-camera
detector track id ('0'.., consistent over time within a camera, not across
cameras); the ground truth holds one skeleton per person, ``person`` = its id.

With ``out_of_view`` (``--out-of-view cam1:90-149``) a person walks out of one camera's field of
view and back: from frame ``first`` to ``last`` that camera does not see the person (or, with
``@P``, person ``P`` only; the others stay in view), and in the ``OUT_OF_VIEW_RAMP_FRAMES`` frames
before and after, the body crosses the image's side edge joint by joint (the joints nearest that
edge leave first and come back last). The camera keeps publishing; only the person's keypoints go.
So two cameras of a rig overlap only partly over time: the scenario of people that one camera sees.

Times are integer nanoseconds, lengths metres, pixels raw (distorted) image coordinates.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rumpl_ros.geometry import Camera, project_points_world
from rumpl_ros.skeleton import NUM_JOINTS
from rumpl_ros.types import Detections2D, Skeleton3D, SkeletonFrame

from .errors import BagError
from .messages import CAMERA_INFO_TYPE, TF_MESSAGE_TYPE, camera_info_message, tf_message
from .writer import LATCHED, RELIABLE, BagWriter

__all__ = [
    "FORMAT_TOPICS",
    "GROUND_TRUTH_TOPIC",
    "OUT_OF_VIEW_RAMP_FRAMES",
    "Dropout",
    "OutOfView",
    "SyntheticBagConfig",
    "SyntheticScene",
    "builtin_motion",
    "keypoints_topic",
    "parse_dropout",
    "parse_out_of_view",
    "synthesize_scene",
    "write_scene_bag",
]

#: Topic of the ground-truth skeletons (structured skeleton ``PointCloud2``, world frame).
GROUND_TRUTH_TOPIC = "/ground_truth/skeletons"
#: Keypoint topic per input format; ``{cam}`` is the camera name.
FORMAT_TOPICS: dict[str, str] = {
    "keypoints_cloud": "/{cam}/keypoints",
    "yolo": "/{cam}/yolo/detections",
    "hri_skeleton2d": "/{cam}/humans/bodies/body0/skeleton2d",
}
_FORMAT_TYPES = {
    "keypoints_cloud": "sensor_msgs/msg/PointCloud2",
    "yolo": "yolo_msgs/msg/DetectionArray",
    "hri_skeleton2d": "hri_msgs/msg/Skeleton2D",
}


def keypoints_topic(camera: str, fmt: str) -> str:
    """The keypoint topic ``make-bag`` uses for ``camera`` in format ``fmt``."""
    if fmt not in FORMAT_TOPICS:
        raise ValueError(f"unknown keypoint format {fmt!r}; expected one of {sorted(FORMAT_TOPICS)}")
    return FORMAT_TOPICS[fmt].format(cam=camera)


class Dropout(NamedTuple):
    """Camera ``camera`` publishes no keypoints from frame ``first`` to ``last`` (inclusive)."""

    camera: str
    first: int
    last: int


def parse_dropout(text: str) -> Dropout:
    """``'cam2:100-150'`` -> ``Dropout('cam2', 100, 150)``.

    Raises:
        ValueError: not ``CAMERA:FIRST-LAST`` with ``FIRST <= LAST``.
    """
    match = re.fullmatch(r"\s*([^:\s]+)\s*:\s*(\d+)\s*-\s*(\d+)\s*", text)
    if match is None:
        raise ValueError(f"dropout {text!r}: expected CAMERA:FIRST-LAST, e.g. cam2:100-150 (frames, inclusive)")
    first, last = int(match.group(2)), int(match.group(3))
    if first > last:
        raise ValueError(f"dropout {text!r}: first frame {first} is after last frame {last}")
    return Dropout(match.group(1), first, last)


#: Frames over which a person leaving (or entering) a camera's view crosses the image edge, joint by joint.
OUT_OF_VIEW_RAMP_FRAMES = 8


class OutOfView(NamedTuple):
    """Camera ``camera`` does not see person ``person`` (-1: anyone) from frame ``first`` to ``last`` (inclusive)."""

    camera: str
    first: int
    last: int
    person: int = -1


def parse_out_of_view(text: str) -> OutOfView:
    """``'cam1:90-149'`` -> ``OutOfView('cam1', 90, 149)``; ``'cam1:90-149@2'``: person 2 only.

    Raises:
        ValueError: not ``CAMERA:FIRST-LAST[@PERSON]`` with ``FIRST <= LAST``.
    """
    match = re.fullmatch(r"\s*([^:\s]+)\s*:\s*(\d+)\s*-\s*(\d+)\s*(?:@\s*(\d+)\s*)?", text)
    if match is None:
        raise ValueError(f"out-of-view {text!r}: expected CAMERA:FIRST-LAST or CAMERA:FIRST-LAST@PERSON, "
                         "e.g. cam1:90-149 (frames, inclusive)")
    first, last = int(match.group(2)), int(match.group(3))
    if first > last:
        raise ValueError(f"out-of-view {text!r}: first frame {first} is after last frame {last}")
    return OutOfView(match.group(1), first, last, int(match.group(4)) if match.group(4) is not None else -1)


@dataclass(frozen=True)
class SyntheticBagConfig:
    """What :func:`synthesize_scene` generates.

    Attributes:
        frames: number of frames.
        fps: frame rate (the mocap is subsampled to it; at most the source's 120 fps).
        cameras: number of cameras (``cam0`` ... ``cam{N-1}``).
        seed: seed of the clip choice, heading, rig, stamps and 2D errors.
        motion: ``'cmu'`` (a clip of the CMU data, ``rumpl_ros.synth.motion``) or
            ``'builtin'`` (:func:`builtin_motion`, no data files needed).
        subjects: CMU subject ids the clip is drawn from.
        trial: a specific trial (``'02_05'``); '' draws one.
        dropouts: cameras that stop publishing keypoints for a while.
        stamp_jitter_ms: each camera's stamps are off the frame time by up to this
            (a constant per-camera offset plus a per-frame jitter).
        latency_ms: (low, high) detector latency added to the stamp for the log time.
        start_time_ns: stamp of frame 0.
        camera_distance_m: (low, high) distance of the cameras from the clip's centre.
        distortion: give the cameras mild seeded plumb_bob lens distortion.
        world_frame: frame id of the world (``/tf_static`` parent, ground truth).
        people: number of persons, 1..6 (1: the single-person scene; more: crossing paths).
        out_of_view: spans in which a camera does not see a person (``OutOfView``; module docstring).
    """

    frames: int = 300
    fps: float = 30.0
    cameras: int = 4
    seed: int = 0
    motion: str = "cmu"
    subjects: tuple[str, ...] = ("02", "49")
    trial: str = ""
    dropouts: tuple[Dropout, ...] = ()
    stamp_jitter_ms: float = 3.0
    latency_ms: tuple[float, float] = (10.0, 30.0)
    start_time_ns: int = 1_700_000_000 * 1_000_000_000
    camera_distance_m: tuple[float, float] = (3.0, 6.0)
    distortion: bool = True
    world_frame: str = "world"
    max_travel_m: float = field(default=1.2, repr=False)
    people: int = 1
    out_of_view: tuple[OutOfView, ...] = ()

    def __post_init__(self) -> None:
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if not 0 < self.fps <= 120:
            raise ValueError(f"fps must be in (0, 120] (the mocap is recorded at 120 fps), got {self.fps}")
        if not 1 <= self.cameras <= 16:
            raise ValueError(f"cameras must be in 1..16, got {self.cameras}")
        if self.stamp_jitter_ms < 0 or self.stamp_jitter_ms * 2e-3 >= 1.0 / self.fps:
            raise ValueError(f"stamp_jitter_ms must be >= 0 and well under half a frame period, "
                             f"got {self.stamp_jitter_ms}")
        if not 1 <= self.people <= 6:
            raise ValueError(f"people must be in 1..6, got {self.people}")
        if self.motion not in ("cmu", "builtin"):
            raise ValueError(f"motion must be 'cmu' or 'builtin', got {self.motion!r}")
        names = {f"cam{i}" for i in range(self.cameras)}
        for d in self.dropouts:
            if d.camera not in names:
                raise ValueError(f"dropout camera {d.camera!r} is not one of {sorted(names)}")
        for o in self.out_of_view:
            if o.camera not in names:
                raise ValueError(f"out-of-view camera {o.camera!r} is not one of {sorted(names)}")
            if o.person >= self.people:
                raise ValueError(f"out-of-view person {o.person} is not in 0..{self.people - 1}")


class SyntheticScene(NamedTuple):
    """A synthetic recording, F frames and V cameras.

    Attributes:
        cameras: the V cameras (``cam0``...; frame ids ``cam0_optical_frame``...).
        joints_world_m: (F, 17, 3) ground truth at ``frame_stamps_ns``, world metres.
        frame_stamps_ns: (F,) nominal frame times.
        camera_stamps_ns: (F, V) each camera's ``header.stamp``.
        receive_ns: (F, V) log time of each keypoint message.
        pixels: (F, V, 17, 2) detected keypoints, raw pixels; NaN where missing.
        confidence: (F, V, 17) detector confidence; 0 where missing.
        published: (F, V) whether the camera published keypoints (False in drop-outs).
        clip: ``'SS_TT@start'`` of the mocap clip (several joined by ``+`` with people).
        world_frame: world frame id.
        people_joints_world_m: multi-person scenes only (else None): (F, N, 17, 3)
            ground truth of the N persons (person id = index); ``joints_world_m``,
            ``pixels`` and ``confidence`` then hold person 0.
        people_pixels: (F, V, N, 17, 2) detected keypoints of every person (occlusion applied).
        people_confidence: (F, V, N, 17).
        track_ids: (V, N) detector track id of each person in each camera.
        person_order: (F, V, N) the order the persons are written in each message.
    """

    cameras: tuple[Camera, ...]
    joints_world_m: np.ndarray
    frame_stamps_ns: np.ndarray
    camera_stamps_ns: np.ndarray
    receive_ns: np.ndarray
    pixels: np.ndarray
    confidence: np.ndarray
    published: np.ndarray
    clip: str
    world_frame: str
    people_joints_world_m: np.ndarray | None = None
    people_pixels: np.ndarray | None = None
    people_confidence: np.ndarray | None = None
    track_ids: np.ndarray | None = None
    person_order: np.ndarray | None = None


#: A standing person, COCO-17, world metres (x forward, y left, z up), facing +x.
_STANDING_POSE_M = np.array([
    [0.10, 0.00, 1.62], [0.08, 0.03, 1.66], [0.08, -0.03, 1.66], [0.02, 0.07, 1.64], [0.02, -0.07, 1.64],
    [0.00, 0.19, 1.42], [0.00, -0.19, 1.42], [0.02, 0.24, 1.14], [0.02, -0.24, 1.14], [0.08, 0.25, 0.88],
    [0.08, -0.25, 0.88], [0.00, 0.11, 0.95], [0.00, -0.11, 0.95], [0.03, 0.12, 0.52], [0.03, -0.12, 0.52],
    [0.00, 0.12, 0.09], [0.00, -0.12, 0.09],
])


def builtin_motion(frames: int, fps: float = 30.0) -> Any:
    """A procedural ``Motion`` that needs no mocap files: a standing person turning slowly, arms swinging.

    Args:
        frames: number of frames; fps: their rate.

    Returns:
        ``rumpl_ros.synth.motion.Motion`` named ``builtin_01``.
    """
    from rumpl_ros.synth.motion import Motion

    t = np.arange(frames) / fps
    out = np.repeat(_STANDING_POSE_M[None], frames, axis=0)
    swing = 0.25 * np.sin(2 * np.pi * 0.8 * t)
    out[:, [9, 10], 0] += np.stack([swing, -swing], axis=1)
    out[:, [7, 8], 0] += 0.5 * np.stack([swing, -swing], axis=1)
    c, s = np.cos(0.5 * t)[:, None], np.sin(0.5 * t)[:, None]
    x, y = out[..., 0].copy(), out[..., 1].copy()
    out[..., 0], out[..., 1] = c * x - s * y, s * x + c * y
    return Motion(out.astype(np.float32), float(fps), "builtin", "01", "builtin")


def _long_enough_trials(motions: Sequence[Any], cfg: SyntheticBagConfig) -> list[Any]:
    """The motions of ``cfg.trial`` (all when '') with at least ``cfg.frames`` frames; BagError if none."""
    pool = [m for m in motions if not cfg.trial or m.name == cfg.trial]
    if not pool:
        raise BagError(f"trial {cfg.trial!r} not found among subjects {', '.join(cfg.subjects)} "
                       f"(have: {', '.join(m.name for m in motions)})")
    long_enough = [m for m in pool if len(m.joints_world_m) >= cfg.frames]
    if not long_enough:
        best = max(pool, key=lambda m: len(m.joints_world_m))
        raise BagError(f"no trial has {cfg.frames} frames at {cfg.fps:g} fps; the longest, {best.name}, has "
                       f"{len(best.joints_world_m)} (use fewer --frames or a higher --fps)")
    return long_enough


def _choose_clip(motions: Sequence[Any], cfg: SyntheticBagConfig, rng: np.random.Generator) -> tuple[Any, int]:
    """A (motion, start) whose clip of ``cfg.frames`` stays within ``max_travel_m`` of its centre, if any."""
    long_enough = _long_enough_trials(motions, cfg)
    candidates: list[tuple[float, Any, int]] = []
    for m in long_enough:
        pelvis = 0.5 * (m.joints_world_m[:, 11, :2] + m.joints_world_m[:, 12, :2]).astype(np.float64)
        for start in range(0, len(pelvis) - cfg.frames + 1, max(1, cfg.frames // 10)):
            seg = pelvis[start:start + cfg.frames]
            travel = float(np.linalg.norm(seg - seg.mean(axis=0), axis=1).max())
            candidates.append((travel, m, start))
    calm = [c for c in candidates if c[0] <= cfg.max_travel_m]
    if calm:
        _, motion, start = calm[int(rng.integers(len(calm)))]
    else:
        _, motion, start = min(candidates, key=lambda c: c[0])
    return motion, start


def _sample_cameras(cfg: SyntheticBagConfig, rng: np.random.Generator, centre: np.ndarray) -> tuple[Camera, ...]:
    from rumpl_ros.synth.scene import SceneConfig, sample_rig

    scene = SceneConfig(camera_distance_m=cfg.camera_distance_m)
    rig = sample_rig(rng, scene, np.array([cfg.cameras]), centre[None])
    cams = []
    for v in range(cfg.cameras):
        if cfg.distortion:
            D = np.array([rng.uniform(-0.08, 0.0), rng.uniform(0.0, 0.01), rng.normal(0, 5e-4), rng.normal(0, 5e-4),
                          0.0])
        else:
            D = np.zeros(5)
        w, h = (round(float(x)) for x in rig.image_wh[0, v])
        cams.append(Camera(f"cam{v}", rig.K[0, v], D, (w, h), R=rig.R[0, v], t=rig.t[0, v],
                           frame_id=f"cam{v}_optical_frame"))
    return tuple(cams)


def _stamps(
    cfg: SyntheticBagConfig, rng: np.random.Generator, f_n: int, v_n: int, fps: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Frame stamps (F,), per-camera stamp offsets, camera stamps and receive times (F, V), all ns.

    Each camera has a constant offset plus per-frame jitter (``stamp_jitter_ms``);
    receive time = camera stamp + a detector latency drawn from ``latency_ms``.
    """
    frame_ns = cfg.start_time_ns + np.rint(np.arange(f_n) * (1e9 / fps)).astype(np.int64)
    jit = cfg.stamp_jitter_ms * 1e6
    offset = rng.uniform(-0.6 * jit, 0.6 * jit, size=v_n)
    delta_ns = np.rint(offset[None, :] + rng.uniform(-0.4 * jit, 0.4 * jit, size=(f_n, v_n))).astype(np.int64)
    cam_ns = frame_ns[:, None] + delta_ns
    latency = rng.uniform(*cfg.latency_ms, size=(f_n, v_n)) * 1e6
    return frame_ns, delta_ns, cam_ns, cam_ns + np.rint(latency).astype(np.int64)


def _static_rig(cams: Sequence[Camera], rows: int) -> Any:
    """The fixed cameras repeated over ``rows`` samples, as the error model's batched ``synth.scene.Rig``."""
    from rumpl_ros.synth.scene import Rig

    v_n = len(cams)
    return Rig(
        K=np.broadcast_to(np.stack([cam.K for cam in cams]), (rows, v_n, 3, 3)).copy(),
        R=np.broadcast_to(np.stack([cam.R for cam in cams]), (rows, v_n, 3, 3)).copy(),
        t=np.broadcast_to(np.stack([cam.t for cam in cams]), (rows, v_n, 3)).copy(),
        image_wh=np.broadcast_to(np.array([cam.image_size for cam in cams], dtype=np.float64), (rows, v_n, 2)).copy(),
        view_mask=np.ones((rows, v_n), dtype=bool),
    )


def _published(cfg: SyntheticBagConfig, f_n: int, v_n: int) -> np.ndarray:
    """(F, V) bool: False where ``--dropout`` silences a camera."""
    published = np.ones((f_n, v_n), dtype=bool)
    for d in cfg.dropouts:
        published[d.first:d.last + 1, int(d.camera.removeprefix("cam"))] = False
    return published


def _apply_out_of_view(cfg: SyntheticBagConfig, cams: Sequence[Camera], px_true: np.ndarray, pixels: np.ndarray,
                       confidence: np.ndarray) -> None:
    """Remove, in place, the keypoints ``cfg.out_of_view`` hides (module docstring).

    Args:
        px_true: (F, V, N, 17, 2) exact pixels; pixels: (F, V, N, 17, 2) detections; confidence: (F, V, N, 17).
    """
    f_n = px_true.shape[0]
    ramp = OUT_OF_VIEW_RAMP_FRAMES
    for o in cfg.out_of_view:
        v = int(o.camera.removeprefix("cam"))
        width = float(cams[v].image_size[0])
        people = range(px_true.shape[2]) if o.person < 0 else [o.person]
        for p in people:
            u = px_true[:, v, p, :, 0]  # (F, 17)
            ref = min(max(o.first, 0), f_n - 1)
            with np.errstate(invalid="ignore"):
                right = bool(np.nanmean(u[ref]) > 0.5 * width) if np.isfinite(u[ref]).any() else True
            # rank 0: the joint nearest the edge the person crosses, per frame
            rank = np.argsort(np.argsort(-u if right else u, axis=1), axis=1)
            for f in range(max(o.first - ramp, 0), min(o.last + ramp, f_n - 1) + 1):
                if o.first <= f <= o.last:
                    gone = np.ones(NUM_JOINTS, dtype=bool)
                else:
                    step = o.first - f if f < o.first else f - o.last  # 1..ramp frames from the span
                    gone = rank[f] < round(NUM_JOINTS * (1.0 - step / (ramp + 1)))
                pixels[f, v, p, gone] = np.nan
                confidence[f, v, p, gone] = 0.0


def synthesize_scene(cfg: SyntheticBagConfig, motions: Sequence[Any] | None = None) -> SyntheticScene:
    """Generate a synthetic recording (see the module docstring).

    Args:
        cfg: what to generate.
        motions: ``rumpl_ros.synth.motion.Motion`` trials at ``cfg.fps``; default
            ``load_cmu_corpus(subjects=cfg.subjects, target_fps=cfg.fps)``, or the
            built-in motion with ``cfg.motion == 'builtin'``.

    Raises:
        BagError: no clip of the requested length exists, or the CMU data is missing.
    """
    from rumpl_ros.synth.noise import ErrorModelConfig, corrupt_keypoints

    if motions is None and cfg.motion == "builtin":
        motions = [builtin_motion(cfg.frames, cfg.fps)]
    elif motions is None:
        from rumpl_ros.synth.motion import DEFAULT_CMU_ROOT, load_cmu_corpus

        if not DEFAULT_CMU_ROOT.is_dir():
            raise BagError(f"CMU motion data not found at {DEFAULT_CMU_ROOT} (set RUMPL_CMU_ROOT); "
                           "use the built-in motion instead (--motion builtin)")
        motions = load_cmu_corpus(subjects=cfg.subjects, target_fps=cfg.fps)
    if cfg.people > 1:
        return _synthesize_crowd(cfg, motions)
    rng = np.random.default_rng(cfg.seed)
    motion, start = _choose_clip(motions, cfg, rng)
    fps = float(motion.fps)
    f_n, v_n = cfg.frames, cfg.cameras
    clip = motion.joints_world_m[start:start + f_n].astype(np.float64)
    # Centre the clip in the room and give it a seeded heading.
    pelvis = 0.5 * (clip[:, 11, :2] + clip[:, 12, :2])
    clip[..., :2] -= pelvis.mean(axis=0)
    yaw = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = clip[..., 0].copy(), clip[..., 1].copy()
    clip[..., 0], clip[..., 1] = c * x - s * y, s * x + c * y
    cams = _sample_cameras(cfg, rng, clip.reshape(-1, 3).mean(axis=0))

    frame_ns, delta_ns, cam_ns, receive_ns = _stamps(cfg, rng, f_n, v_n, fps)

    # Each camera sees the pose at its own stamp (first-order in the stamp offset).
    velocity = np.gradient(clip, axis=0) * fps if f_n > 1 else np.zeros_like(clip)
    seen = clip[:, None] + (delta_ns / 1e9)[..., None, None] * velocity[:, None]  # (F, V, 17, 3)
    px_true = np.empty((f_n, v_n, NUM_JOINTS, 2))
    depth = np.empty((f_n, v_n, NUM_JOINTS))
    for v, cam in enumerate(cams):
        px_true[:, v], depth[:, v] = project_points_world(cam, seen[:, v])
    rig = _static_rig(cams, f_n)
    pixels, confidence = corrupt_keypoints(rng, px_true, depth, rig.image_wh, rig.view_mask, clip, rig,
                                           ErrorModelConfig())
    _apply_out_of_view(cfg, cams, px_true[:, :, None], pixels[:, :, None], confidence[:, :, None])
    published = _published(cfg, f_n, v_n)
    return SyntheticScene(
        cameras=cams,
        joints_world_m=clip,
        frame_stamps_ns=frame_ns,
        camera_stamps_ns=cam_ns,
        receive_ns=receive_ns,
        pixels=pixels,
        confidence=confidence,
        published=published,
        clip=f"{motion.name}@{start}",
        world_frame=cfg.world_frame,
    )


#: Half the width of a torso (metres) in the occlusion test.
_TORSO_HALF_WIDTH_M = 0.18
#: An occluded joint is dropped with this probability, otherwise kept at a lower confidence.
_OCCLUDED_DROP_P = 0.85
#: Paths are redrawn (up to ``_PATH_TRIES`` times) until no two pelvises come closer than this.
_MIN_GAP_M = 0.6
_PATH_TRIES = 30


def _crowd_clips(motions: Sequence[Any], cfg: SyntheticBagConfig, rng: np.random.Generator) -> list[tuple[Any, int]]:
    """``cfg.people`` (motion, start) pairs, distinct trials while there are enough, random starts."""
    long_enough = _long_enough_trials(motions, cfg)
    order = rng.permutation(len(long_enough))
    out = []
    for i in range(cfg.people):
        m = long_enough[int(order[i % len(order)])]
        out.append((m, int(rng.integers(len(m.joints_world_m) - cfg.frames + 1))))
    return out


def _place_on_path(clip: np.ndarray, heading: float, point: np.ndarray, speed: float, t_cross: float,
                   fps: float) -> np.ndarray:
    """``clip`` (F, 17, 3) walking a straight line: in place, facing ``heading``, through ``point`` at ``t_cross``."""
    clip = clip.copy()
    pelvis = 0.5 * (clip[:, 11, :2] + clip[:, 12, :2])
    clip[..., :2] -= pelvis[:, None]
    lr = (clip[:, 11, :2] - clip[:, 12, :2]).mean(axis=0)  # left hip - right hip; forward = lr x up
    facing = float(np.arctan2(-lr[0], lr[1]))
    c, s = np.cos(heading - facing), np.sin(heading - facing)
    x, y = clip[..., 0].copy(), clip[..., 1].copy()
    clip[..., 0], clip[..., 1] = c * x - s * y, s * x + c * y
    t = np.arange(len(clip)) / fps
    direction = np.array([np.cos(heading), np.sin(heading)])
    clip[..., :2] += (point[None] + speed * (t - t_cross)[:, None] * direction[None])[:, None]
    return clip


def _torso_occlusion(px: np.ndarray, depth: np.ndarray, focal: np.ndarray) -> np.ndarray:
    """(F, V, N, 17) True where a joint lies behind another person's projected torso capsule.

    Args:
        px: (F, V, N, 17, 2) exact pixels; depth: (F, V, N, 17) optical depth; focal: (V,) focal length, px.
    """
    a = 0.5 * (px[..., 5, :] + px[..., 6, :])  # mid-shoulder (F, V, N, 2)
    b = 0.5 * (px[..., 11, :] + px[..., 12, :])  # mid-hip
    d_torso = depth[..., [5, 6, 11, 12]].mean(axis=-1)  # (F, V, N)
    with np.errstate(invalid="ignore", divide="ignore"):
        radius = _TORSO_HALF_WIDTH_M * focal[None, :, None] / d_torso
    # occluder q (axis 2) vs joint of person p (axis 3)
    pa = px[:, :, None] - a[:, :, :, None, None]  # (F, V, Q, P, 17, 2)
    ab = (b - a)[:, :, :, None, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.clip((pa * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-9), 0.0, 1.0)
    dist = np.linalg.norm(pa - u[..., None] * ab, axis=-1)  # (F, V, Q, P, 17)
    with np.errstate(invalid="ignore"):
        behind = depth[:, :, None] > d_torso[:, :, :, None, None] + 0.15
        hit = (dist < radius[..., None, None]) & behind & (d_torso[:, :, :, None, None] > 0)
    n = px.shape[2]
    hit &= ~np.eye(n, dtype=bool)[None, None, :, :, None]
    return hit.any(axis=2)


def _synthesize_crowd(cfg: SyntheticBagConfig, motions: Sequence[Any]) -> SyntheticScene:
    """The multi-person scene of ``cfg.people`` persons on crossing paths (see the module docstring)."""
    from rumpl_ros.synth.noise import ErrorModelConfig, corrupt_keypoints

    rng = np.random.default_rng(cfg.seed)
    picks = _crowd_clips(motions, cfg, rng)
    fps = float(picks[0][0].fps)
    f_n, v_n, n = cfg.frames, cfg.cameras, cfg.people
    duration = (f_n - 1) / fps
    joints, gap = np.empty(0), -1.0
    for _ in range(_PATH_TRIES):  # keep the draw whose people come least close (no walking through each other)
        base = rng.uniform(-np.pi, np.pi)
        people = []
        for i, (m, start) in enumerate(picks):
            heading = base + np.pi * i / n + rng.uniform(-0.2, 0.2)
            t_cross = duration * (0.2 + 0.6 * i / (n - 1))
            speed = min(rng.uniform(0.7, 1.3), 2.0 / max(t_cross, duration - t_cross, 1e-6))
            point = rng.normal(0.0, 0.3, size=2)
            people.append(_place_on_path(m.joints_world_m[start:start + f_n].astype(np.float64), heading, point,
                                         speed, t_cross, fps))
        draw = np.stack(people, axis=1)  # (F, N, 17, 3)
        pelvis = 0.5 * (draw[:, :, 11, :2] + draw[:, :, 12, :2])
        dist = np.linalg.norm(pelvis[:, :, None] - pelvis[:, None], axis=-1) + 1e3 * np.eye(n)
        if float(dist.min()) > gap:
            joints, gap = draw, float(dist.min())
        if gap >= _MIN_GAP_M:
            break
    cams = _sample_cameras(cfg, rng, joints.reshape(-1, 3).mean(axis=0))

    frame_ns, delta_ns, cam_ns, receive_ns = _stamps(cfg, rng, f_n, v_n, fps)

    velocity = np.gradient(joints, axis=0) * fps if f_n > 1 else np.zeros_like(joints)
    seen = joints[:, None] + (delta_ns / 1e9)[..., None, None, None] * velocity[:, None]  # (F, V, N, 17, 3)
    px_true = np.empty((f_n, v_n, n, NUM_JOINTS, 2))
    depth = np.empty((f_n, v_n, n, NUM_JOINTS))
    for v, cam in enumerate(cams):
        px_true[:, v], depth[:, v] = project_points_world(cam, seen[:, v])
    b_n = f_n * n  # the error model's batch: one row per (frame, person)

    def rows(a: np.ndarray) -> np.ndarray:  # (F, V, N, ...) -> (F * N, V, ...)
        return np.swapaxes(a, 1, 2).reshape(b_n, v_n, *a.shape[3:])

    rig = _static_rig(cams, b_n)
    pixels, confidence = corrupt_keypoints(rng, rows(px_true), rows(depth), rig.image_wh, rig.view_mask,
                                           joints.reshape(b_n, NUM_JOINTS, 3), rig, ErrorModelConfig())
    pixels = np.swapaxes(pixels.reshape(f_n, n, v_n, NUM_JOINTS, 2), 1, 2).copy()
    confidence = np.swapaxes(confidence.reshape(f_n, n, v_n, NUM_JOINTS), 1, 2).copy()
    occluded = _torso_occlusion(px_true, depth, np.array([cam.K[0, 0] for cam in cams]))
    drop = occluded & (rng.random(occluded.shape) < _OCCLUDED_DROP_P)
    pixels[drop] = np.nan
    confidence[drop] = 0.0
    confidence[occluded & ~drop] *= 0.3
    _apply_out_of_view(cfg, cams, px_true, pixels, confidence)
    track_ids = np.stack([rng.permutation(n) for _ in range(v_n)])
    order = rng.permuted(np.broadcast_to(np.arange(n), (f_n, v_n, n)).copy(), axis=-1)
    published = _published(cfg, f_n, v_n)
    return SyntheticScene(
        cameras=cams,
        joints_world_m=joints[:, 0],
        frame_stamps_ns=frame_ns,
        camera_stamps_ns=cam_ns,
        receive_ns=receive_ns,
        pixels=pixels[:, :, 0],
        confidence=confidence[:, :, 0],
        published=published,
        clip="+".join(f"{m.name}@{start}" for m, start in picks),
        world_frame=cfg.world_frame,
        people_joints_world_m=joints,
        people_pixels=pixels,
        people_confidence=confidence,
        track_ids=track_ids,
        person_order=order,
    )


def _keypoint_message(factory: Any, fmt: str, det: Detections2D, camera: Camera) -> Any | None:
    from msg_adapters import detections2d_to_keypoints_cloud, detections2d_to_skeleton2d, detections2d_to_yolo

    if fmt == "keypoints_cloud":
        return detections2d_to_keypoints_cloud(det, factory)
    if fmt == "yolo":
        return detections2d_to_yolo(det, factory)
    if det.num_persons == 0:
        return None  # ROS4HRI publishes nothing for a body that is not seen
    return detections2d_to_skeleton2d(det, factory, image_size=camera.image_size)


def write_scene_bag(scene: SyntheticScene, path: str | Path, fmt: str = "keypoints_cloud", *,
                    typestore: Any = None, overwrite: bool = False) -> dict[str, int]:
    """Write ``scene`` as a rosbag2 MCAP bag (topics in the module docstring), messages in log-time order.

    Args:
        scene: from :func:`synthesize_scene`.
        path: ``*.mcap`` (bare file) or a bag folder.
        fmt: keypoint format, a key of :data:`FORMAT_TOPICS`.
        typestore: rosbags typestore (default ``msg_adapters.make_typestore()``).
        overwrite: replace an existing bag.

    Returns:
        Messages written per topic.
    """
    from msg_adapters import RosbagsTypes, make_typestore, skeleton_frame_to_pointcloud2

    if fmt not in FORMAT_TOPICS:
        raise BagError(f"unknown keypoint format {fmt!r}; expected one of {sorted(FORMAT_TOPICS)}")
    typestore = typestore if typestore is not None else make_typestore()
    factory = RosbagsTypes(typestore)
    f_n = scene.published.shape[0]
    queue: list[tuple[int, int, str, Any]] = []  # (log time, order, topic, message)
    t0 = int(scene.frame_stamps_ns[0])
    queue.append((t0 - 1_000_000, 0, "/tf_static", tf_message(factory, scene.cameras, t0, scene.world_frame)))
    if scene.people_pixels is not None:
        return _write_crowd_bag(scene, path, fmt, typestore, factory, queue, overwrite=overwrite)
    for f in range(f_n):
        for v, cam in enumerate(scene.cameras):
            stamp = int(scene.camera_stamps_ns[f, v])
            queue.append((stamp + 1_000_000, 1, f"/{cam.name}/camera_info", camera_info_message(factory, cam, stamp)))
            if not scene.published[f, v]:
                continue
            px, conf = scene.pixels[f, v], scene.confidence[f, v]
            det = Detections2D(stamp, cam.frame_id, px[None], conf[None]) if np.any(conf > 0) else \
                Detections2D.empty(stamp, cam.frame_id)
            msg = _keypoint_message(factory, fmt, det, cam)
            if msg is not None:
                queue.append((int(scene.receive_ns[f, v]), 2, keypoints_topic(cam.name, fmt), msg))
        stamp = int(scene.frame_stamps_ns[f])
        truth = Skeleton3D(scene.joints_world_m[f], np.ones(NUM_JOINTS), np.ones(NUM_JOINTS, dtype=bool), 0)
        gt = skeleton_frame_to_pointcloud2(SkeletonFrame(stamp, scene.world_frame, (truth,)), factory)
        queue.append((stamp + 500_000, 3, GROUND_TRUTH_TOPIC, gt))
    return _write_queue(path, typestore, scene, fmt, lambda cam: [keypoints_topic(cam.name, fmt)], queue,
                        overwrite=overwrite)


def _body_topic(camera: str, track_id: str) -> str:
    return f"/{camera}/humans/bodies/body{track_id}/skeleton2d"


def _write_crowd_bag(scene: SyntheticScene, path: str | Path, fmt: str, typestore: Any, factory: Any,
                     queue: list[tuple[int, int, str, Any]], *, overwrite: bool) -> dict[str, int]:
    """:func:`write_scene_bag` of a multi-person scene: every detected person in each keypoint message."""
    from msg_adapters import detections2d_to_skeleton2d, skeleton_frame_to_pointcloud2

    assert scene.people_pixels is not None and scene.people_confidence is not None
    assert scene.people_joints_world_m is not None and scene.track_ids is not None and scene.person_order is not None
    f_n, _v_n, n = scene.people_pixels.shape[:3]
    for f in range(f_n):
        for v, cam in enumerate(scene.cameras):
            stamp = int(scene.camera_stamps_ns[f, v])
            queue.append((stamp + 1_000_000, 1, f"/{cam.name}/camera_info", camera_info_message(factory, cam, stamp)))
            if not scene.published[f, v]:
                continue
            conf = scene.people_confidence[f, v]
            keep = [int(p) for p in scene.person_order[f, v] if np.any(conf[p] > 0)]
            ids = tuple(str(int(scene.track_ids[v, p])) for p in keep)
            det = Detections2D(stamp, cam.frame_id, scene.people_pixels[f, v, keep].reshape(-1, NUM_JOINTS, 2),
                               conf[keep].reshape(-1, NUM_JOINTS), ids)
            log_ns = int(scene.receive_ns[f, v])
            if fmt == "hri_skeleton2d":  # one message per body, the body id (track id) in the topic
                for k, tid in enumerate(ids):
                    msg = detections2d_to_skeleton2d(det, factory, image_size=cam.image_size, person=k)
                    queue.append((log_ns, 2, _body_topic(cam.name, tid), msg))
            else:
                queue.append((log_ns, 2, keypoints_topic(cam.name, fmt), _keypoint_message(factory, fmt, det, cam)))
        stamp = int(scene.frame_stamps_ns[f])
        ones, valid = np.ones(NUM_JOINTS), np.ones(NUM_JOINTS, dtype=bool)
        truth = tuple(Skeleton3D(scene.people_joints_world_m[f, p], ones, valid, p) for p in range(n))
        gt = skeleton_frame_to_pointcloud2(SkeletonFrame(stamp, scene.world_frame, truth), factory)
        queue.append((stamp + 500_000, 3, GROUND_TRUTH_TOPIC, gt))

    def topics(cam: Camera) -> list[str]:
        if fmt == "hri_skeleton2d":
            return [_body_topic(cam.name, str(tid)) for tid in range(n)]
        return [keypoints_topic(cam.name, fmt)]

    return _write_queue(path, typestore, scene, fmt, topics, queue, overwrite=overwrite)


def _write_queue(path: str | Path, typestore: Any, scene: SyntheticScene, fmt: str,
                 keypoint_topics: Callable[[Camera], list[str]], queue: list[tuple[int, int, str, Any]], *,
                 overwrite: bool) -> dict[str, int]:
    """Write the (log time, order, topic, message) queue in time order; returns message counts per topic.

    Topics are registered as /tf_static, then per camera its camera_info and ``keypoint_topics(cam)``,
    then the ground truth (a fixed order, so the same scene gives the same file).
    """
    queue.sort(key=lambda item: (item[0], item[1]))
    with BagWriter(path, typestore, overwrite=overwrite) as bag:
        bag.add_topic("/tf_static", TF_MESSAGE_TYPE, qos=LATCHED)
        for cam in scene.cameras:
            bag.add_topic(f"/{cam.name}/camera_info", CAMERA_INFO_TYPE, qos=RELIABLE)
            for topic in keypoint_topics(cam):
                bag.add_topic(topic, _FORMAT_TYPES[fmt], qos=RELIABLE)
        bag.add_topic(GROUND_TRUTH_TOPIC, "sensor_msgs/msg/PointCloud2", qos=RELIABLE)
        for log_ns, _order, topic, msg in queue:
            bag.write(topic, log_ns, msg)
        return dict(bag.counts)
