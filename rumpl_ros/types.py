"""Plain data records that flow through the core: 2D detections in, 3D skeletons out.

Messages are converted to these by ``msg_adapters`` and back; the pipeline only
ever sees these records. Arrays are numpy, joints in COCO-17 order
(``rumpl_ros.skeleton``), times are integer nanoseconds (``header.stamp``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .skeleton import NUM_JOINTS

__all__ = ["Detections2D", "FrameTransform", "Skeleton3D", "SkeletonFrame"]


@dataclass(frozen=True)
class Detections2D:
    """Every person a 2D detector found in one camera image (one keypoint message).

    Attributes:
        stamp_ns: ``header.stamp`` of the image, integer nanoseconds.
        frame_id: camera optical frame id of the message header.
        pixels: (P, 17, 2) raw image pixel coordinates (u right, v down);
            NaN where a keypoint is missing.
        confidence: (P, 17) detector confidence in [0, 1]; 0 where missing.
        track_ids: (P,) detector track id of each person, ``""`` when the
            detector has none. A hint for association, never truth.
        camera: name of the camera (key of the rig) the message came from; may be
            empty when the adapter does not know it yet.
    """

    stamp_ns: int
    frame_id: str
    pixels: np.ndarray
    confidence: np.ndarray
    track_ids: tuple[str, ...] = ()
    camera: str = ""

    def __post_init__(self) -> None:
        px = np.asarray(self.pixels, dtype=np.float64).reshape(-1, NUM_JOINTS, 2)
        conf = np.asarray(self.confidence, dtype=np.float64).reshape(-1, NUM_JOINTS)
        if px.shape[0] != conf.shape[0]:
            raise ValueError(f"pixels has {px.shape[0]} persons but confidence has {conf.shape[0]}")
        missing = ~np.all(np.isfinite(px), axis=-1) | ~np.isfinite(conf) | (conf <= 0)
        px = px.copy()
        px[missing] = np.nan
        conf = np.where(missing, 0.0, np.clip(conf, 0.0, 1.0))
        ids = tuple(self.track_ids) if self.track_ids else ("",) * px.shape[0]
        if len(ids) != px.shape[0]:
            raise ValueError(f"{len(ids)} track ids for {px.shape[0]} persons")
        object.__setattr__(self, "pixels", px)
        object.__setattr__(self, "confidence", conf)
        object.__setattr__(self, "track_ids", ids)
        object.__setattr__(self, "stamp_ns", int(self.stamp_ns))

    @property
    def num_persons(self) -> int:
        return int(self.pixels.shape[0])

    def with_rows(self, pixels: np.ndarray, confidence: np.ndarray, track_ids: tuple[str, ...]) -> Detections2D:
        """A plain :class:`Detections2D` of the same image with other detections in this record's form.

        For detections derived from this record's own arrays (some rows kept, keypoints dropped
        as NaN pixels with confidence 0): ``pixels`` (P, 17, 2) float64, NaN exactly where
        ``confidence`` (P, 17) float64 in [0, 1] is 0, and P ``track_ids``. The values are not
        checked again (the constructor checks raw input).
        """
        out = object.__new__(Detections2D)
        for name, value in (("stamp_ns", self.stamp_ns), ("frame_id", self.frame_id), ("pixels", pixels),
                            ("confidence", confidence), ("track_ids", tuple(track_ids)), ("camera", self.camera)):
            object.__setattr__(out, name, value)
        return out

    @staticmethod
    def empty(stamp_ns: int, frame_id: str = "", camera: str = "") -> Detections2D:
        return Detections2D(stamp_ns, frame_id, np.zeros((0, NUM_JOINTS, 2)), np.zeros((0, NUM_JOINTS)), (), camera)


@dataclass(frozen=True)
class Skeleton3D:
    """One person's 3D skeleton in the world frame.

    Attributes:
        joints_world_m: (17, 3) world coordinates, metres (NaN where not valid).
        confidence: (17,) per-joint confidence in [0, 1] (0 where not valid).
        valid: (17,) True where the joint was observed by at least one view.
        person_id: track id (>= 0), or -1 when untracked.
        triangulated_world_m: (17, 3) the robust triangulation of the same
            observations (NaN where it has none), kept for evaluation; ``None``
            when the producer did not compute it (e.g. skeletons read from a bag).
        views: cameras the person was lifted from (1: one camera, depth from its
            track or a body-size prior, ``pipeline.single_view``); 0 when unknown.
        joint_views: (17,) cameras that saw each joint (0 where none), or ``None``
            when unknown.
        covariance_world_m2: (17, 3, 3) covariance of each joint's error, world axes,
            square metres (NaN where the joint is not valid or its covariance unknown),
            or ``None`` when the producer predicts none (a model without an uncertainty
            head; ``docs/model.md``, Uncertainty).
    """

    joints_world_m: np.ndarray
    confidence: np.ndarray
    valid: np.ndarray
    person_id: int = -1
    triangulated_world_m: np.ndarray | None = None
    views: int = 0
    joint_views: np.ndarray | None = None
    covariance_world_m2: np.ndarray | None = None


@dataclass(frozen=True)
class SkeletonFrame:
    """All skeletons lifted from one synchronised set of camera messages.

    Attributes:
        stamp_ns: reference stamp of the set, integer nanoseconds.
        frame_id: world frame id.
        skeletons: the people, in no particular order.
        cameras: names of the cameras that contributed.
    """

    stamp_ns: int
    frame_id: str
    skeletons: tuple[Skeleton3D, ...] = ()
    cameras: tuple[str, ...] = field(default_factory=tuple)


class FrameTransform(NamedTuple):
    """The pose of ``child_frame`` in ``parent_frame`` (what TF's ``lookup_transform(parent, child)`` returns).

    Attributes:
        parent_frame: frame id of the parent (the world frame).
        child_frame: frame id of the child (a camera's optical frame, a body frame).
        translation_m: (3,) the child's origin in parent coordinates, metres.
        rotation_xyzw: (4,) unit quaternion (x, y, z, w) turning child axes into parent axes.
    """

    parent_frame: str
    child_frame: str
    translation_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]

    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous child -> parent transform."""
        from rumpl_ros.geometry.calibration import quaternion_xyzw_to_rotation

        out = np.eye(4)
        out[:3, :3] = quaternion_xyzw_to_rotation(self.rotation_xyzw)
        out[:3, 3] = self.translation_m
        return out
