"""The same recording in another world frame: rewrite a bag's extrinsics and ground truth, nothing else.

Calibrations come in every convention (z up, y up, the first camera's optical
frame as the world as in OpenCV stereo or anipose, tilted robot ``map``
frames). To check that lifting does not depend on the world frame's
orientation, :func:`reframe_bag` writes a bag whose world ``W'`` is related to
the old world ``W`` by a rigid transform ``new_from_old`` = ``[R | t]``:
a point ``p`` in ``W`` is ``R p + t`` in ``W'``.

What changes:

* ``/tf_static`` (and ``/tf``, when the bag has it): every transform whose parent
  is the world frame, ``world_T_child``, becomes ``new_from_old @ world_T_child``;
  one whose *child* is the world frame (``map -> world``) becomes
  ``parent_T_world @ inverse(new_from_old)``, so the rest of the tree stays put.
  Intermediate frames (world -> camera_link -> optical frame) are untouched:
  only the edge at the world moves.
* the ground truth (structured skeleton ``PointCloud2``, ``GROUND_TRUTH_TOPIC``):
  each point's ``x, y, z`` (metres) becomes ``R p + t`` in the cloud's own field
  types and byte order; a point with a non-finite coordinate stays NaN; the
  covariance fields, where the cloud has them (``cov_xx`` ... ``cov_yz``), become
  ``R C R^T``. Every other byte of the cloud (confidence, person, joint, sigma_m,
  padding) is kept.

Everything else (keypoints, camera_info, any other topic) is copied as the
stored CDR bytes; topics, types, definitions, message order and log times are
kept. Offered QoS is written as ``make-bag`` writes it (``/tf_static`` latched,
everything else reliable). The world frame keeps its id: only its pose changes.

:func:`named_transform` gives the conventions used in tests (``zup``, ``yup``,
``camera0``, ``tilted``). A bag without ``/tf_static`` extrinsics (calibrated
from a file only) is refused: transform that file instead.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from msg_adapters import AdapterError, read_skeleton_points
from rumpl_ros.geometry import Camera, quaternion_xyzw_to_rotation, rotation_to_quaternion_xyzw
from rumpl_ros.geometry.errors import GeometryError

from .errors import BagError
from .reader import BagReader
from .synthetic import GROUND_TRUTH_TOPIC
from .writer import LATCHED, RELIABLE, BagWriter

__all__ = [
    "NAMED_FRAMES",
    "TF_TOPICS",
    "ReframeStats",
    "as_transform",
    "find_world_frame",
    "invert_transform",
    "named_transform",
    "reframe_bag",
]

#: Topics of ``tf2_msgs/TFMessage`` whose world-parented transforms are rewritten.
TF_TOPICS: tuple[str, ...] = ("/tf_static", "/tf")
_TF_TYPE = "tf2_msgs/msg/TFMessage"
_CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"

#: Named world frames of :func:`named_transform`, with what each one is.
NAMED_FRAMES: dict[str, str] = {
    "zup": "identity: the bag's own world (z up in bags from make-bag)",
    "yup": "y up: new (x, y, z) = old (x, z, -y), a rotation taking old z to new y",
    "camera0": "the optical frame of the first camera in name order (x right, y down, z forward)",
    "tilted": "rotated 25 degrees about the oblique axis (1, 2, 2) / 3, then offset by (1.5, -0.7, 0.4) m",
}

#: ``tilted``: rotation angle, unit axis and offset (metres) of the new world.
_TILT_ANGLE_RAD = np.deg2rad(25.0)
_TILT_AXIS = np.array([1.0, 2.0, 2.0]) / 3.0
_TILT_OFFSET_M = np.array([1.5, -0.7, 0.4])

#: Largest ``|R^T R - I|`` entry accepted for a rotation (enter rotations with 7 or more significant digits).
_ROTATION_TOLERANCE = 1e-6

#: PointField datatype -> numpy type of the float fields x, y, z (float32, float64).
_FLOAT_FIELD_TYPES = {7: "f4", 8: "f8"}


def as_transform(transform: np.ndarray | Sequence[Any]) -> np.ndarray:
    """A (4, 4) homogeneous rigid transform from a (4, 4) or (3, 4) matrix or an ``(R (3, 3), t (3,))`` pair.

    Raises:
        ValueError: wrong shape, non-finite values, a last row other than (0, 0, 0, 1),
            or a rotation part that is not a proper rotation (orthonormal, det +1, to 1e-6).
    """
    if isinstance(transform, tuple | list) and len(transform) == 2:
        R = np.asarray(transform[0], dtype=np.float64)
        t = np.asarray(transform[1], dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or t.shape != (3,):
            raise ValueError(f"transform (R, t): expected R (3, 3) and t (3,), got {R.shape} and {t.shape}")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
    else:
        M = np.asarray(transform, dtype=np.float64)
        if M.shape == (3, 4):
            M = np.vstack([M, [0.0, 0.0, 0.0, 1.0]])
        if M.shape != (4, 4):
            raise ValueError(f"transform: expected a (4, 4) or (3, 4) matrix or (R, t), got shape {M.shape}")
        T = M.copy()
    if not np.all(np.isfinite(T)):
        raise ValueError("transform: contains non-finite values")
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"transform: last row must be (0, 0, 0, 1), got {tuple(T[3].tolist())}")
    R = T[:3, :3]
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > _ROTATION_TOLERANCE:
        raise ValueError(f"transform: the 3x3 part is not a rotation (R^T R differs from I by {off:.2g}; "
                         "give its entries to 7 or more significant digits)")
    if np.linalg.det(R) < 0:
        raise ValueError("transform: the 3x3 part is a reflection (det < 0), not a rotation")
    return T


def invert_transform(transform: np.ndarray | Sequence[Any]) -> np.ndarray:
    """The inverse ``[R^T | -R^T t]`` of a rigid transform (:func:`as_transform` forms accepted)."""
    T = as_transform(transform)
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _sorted_cameras(cameras: Mapping[str, Camera] | Sequence[Camera] | None) -> list[Camera]:
    if cameras is None:
        return []
    values = list(cameras.values()) if isinstance(cameras, Mapping) else list(cameras)
    return sorted(values, key=lambda cam: cam.name)


def named_transform(name: str, cameras: Mapping[str, Camera] | Sequence[Camera] | None = None) -> np.ndarray:
    """``new_from_old`` (4, 4) of a named world frame (:data:`NAMED_FRAMES`).

    Args:
        name: ``zup``, ``yup``, ``camera0`` or ``tilted``.
        cameras: the bag's calibrated cameras (e.g. ``replay.bag_cameras(path)``); only
            ``camera0`` needs them: its new world is the optical frame of the first
            camera by name, so ``new_from_old`` is that camera's world-to-optical ``[R | t]``.

    Raises:
        ValueError: unknown name, or ``camera0`` without cameras.
    """
    T = np.eye(4)
    if name == "zup":
        return T
    if name == "yup":
        T[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]
        return T
    if name == "camera0":
        ordered = _sorted_cameras(cameras)
        if not ordered:
            raise ValueError("frame 'camera0' needs the bag's calibrated cameras (camera_info + /tf_static)")
        first = ordered[0]
        T[:3, :3], T[:3, 3] = first.R, first.t
        return as_transform(T)
    if name == "tilted":
        half = 0.5 * _TILT_ANGLE_RAD
        T[:3, :3] = quaternion_xyzw_to_rotation([*(np.sin(half) * _TILT_AXIS), np.cos(half)])
        T[:3, 3] = _TILT_OFFSET_M
        return T
    raise ValueError(f"unknown world frame {name!r}; expected one of {', '.join(NAMED_FRAMES)}")


@dataclass(frozen=True)
class ReframeStats:
    """What :func:`reframe_bag` did.

    Attributes:
        source, output: the bags read and written.
        world_frame: id of the world frame whose pose changed.
        new_from_old: (4, 4) the transform applied (point in old world -> point in new world).
        transforms: TF transforms rewritten (parent or child = the world frame).
        tf_messages: TFMessage messages that held one of them.
        ground_truth_messages: ground-truth clouds rewritten; ground_truth_points: their points.
        copied_messages: messages copied byte for byte.
    """

    source: Path
    output: Path
    world_frame: str
    new_from_old: np.ndarray
    transforms: int
    tf_messages: int
    ground_truth_messages: int
    ground_truth_points: int
    copied_messages: int

    def summary(self) -> str:
        """One line: what was rewritten and what was copied."""
        R, t_m = self.new_from_old[:3, :3], self.new_from_old[:3, 3]
        angle_deg = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
        return (f"wrote {self.output}: world frame {self.world_frame!r} re-expressed (rotation {angle_deg:.1f} deg, "
                f"old origin {float(np.linalg.norm(t_m)):.3f} m from the new); rewrote {self.transforms} TF "
                f"transform(s) in {self.tf_messages} message(s) and {self.ground_truth_points} ground-truth points "
                f"in {self.ground_truth_messages} message(s); copied {self.copied_messages} other messages unchanged")


def _tf_edges(messages: Sequence[Any]) -> list[tuple[str, str]]:
    return [(str(tf.header.frame_id).lstrip("/"), str(tf.child_frame_id).lstrip("/"))
            for msg in messages for tf in getattr(msg, "transforms", ())]


def _pick_world_frame(path: Path, edges: Sequence[tuple[str, str]], truth_frame: str | None,
                      world_frame: str | None) -> str:
    """The world frame: the one given, else the ground truth's frame, else the single root of the TF tree."""
    parents = {p for p, _ in edges}
    children = {c for _, c in edges}
    if world_frame is not None:
        world = world_frame.lstrip("/")
        if world not in parents:
            raise BagError(f"{path}: no /tf_static transform has the parent frame {world!r} (parents: "
                           f"{', '.join(sorted(parents))})")
        return world
    if truth_frame:
        if truth_frame not in parents:
            raise BagError(f"{path}: the ground truth is in frame {truth_frame!r}, but no /tf_static transform "
                           f"has it as parent (parents: {', '.join(sorted(parents))}); pass the world frame")
        return truth_frame
    roots = sorted(parents - children)
    if len(roots) != 1:
        raise BagError(f"{path}: cannot tell the world frame from /tf_static (root frames: "
                       f"{', '.join(roots) or 'none'}); pass it (world_frame= / --world-frame)")
    return roots[0]


def _world_frame_of(reader: BagReader, world_frame: str | None, ground_truth_topic: str) -> str:
    """The world frame of an open bag (see :func:`find_world_frame`); BagError without /tf_static."""
    src, topics = reader.path, reader.topics
    if "/tf_static" not in topics or topics["/tf_static"].msgtype != _TF_TYPE or topics["/tf_static"].count == 0:
        raise BagError(f"{src}: no /tf_static extrinsics (world -> camera optical frames) to move; a bag "
                       "calibrated from a calibration file only cannot be reframed: transform that file instead")
    static = [reader.deserialize(m) for m in reader.messages(["/tf_static"])]
    truth_frame = None
    if ground_truth_topic in topics:
        if topics[ground_truth_topic].msgtype != _CLOUD_TYPE:
            raise BagError(f"{src}: topic {ground_truth_topic!r} is {topics[ground_truth_topic].msgtype}, "
                           "not a structured skeleton sensor_msgs/PointCloud2")
        for m in reader.messages([ground_truth_topic]):
            truth_frame = str(reader.deserialize(m).header.frame_id).lstrip("/")
            break
    world = _pick_world_frame(src, _tf_edges(static), truth_frame, world_frame)
    if truth_frame is not None and truth_frame != world:
        raise BagError(f"{src}: the ground truth is in frame {truth_frame!r}, not the world frame {world!r}")
    return world


def find_world_frame(path: str | Path, *, world_frame: str | None = None,
                     ground_truth_topic: str = GROUND_TRUTH_TOPIC, typestore: Any = None) -> str:
    """The world frame id of a bag: ``world_frame`` when given (checked to parent a ``/tf_static``
    transform), else the ground truth's ``header.frame_id``, else the single root frame of ``/tf_static``.

    Raises:
        BagError: no ``/tf_static`` extrinsics, several root frames and no ground truth, or
            a ground truth in a frame that no ``/tf_static`` transform starts from.
    """
    with BagReader(path, typestore) as reader:
        return _world_frame_of(reader, world_frame, ground_truth_topic)


def _moved(transform: Any, T: np.ndarray) -> Any:
    """``geometry_msgs/Transform`` ``transform`` left-multiplied by the 4x4 ``T`` (a new message object)."""
    tr, q = transform.translation, transform.rotation
    pose = np.eye(4)
    pose[:3, :3] = quaternion_xyzw_to_rotation((q.x, q.y, q.z, q.w))
    pose[:3, 3] = (tr.x, tr.y, tr.z)
    return _with_pose(transform, T @ pose)


def _with_pose(transform: Any, pose: np.ndarray) -> Any:
    q = rotation_to_quaternion_xyzw(pose[:3, :3])
    x, y, z = (float(v) for v in pose[:3, 3])
    return dataclasses.replace(
        transform,
        translation=dataclasses.replace(transform.translation, x=x, y=y, z=z),
        rotation=dataclasses.replace(transform.rotation, x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                     w=float(q[3])),
    )


def _reframe_tf(msg: Any, world: str, T: np.ndarray, T_inv: np.ndarray, where: str) -> tuple[Any, int]:
    """The TFMessage with world-parented (and world-child) transforms rewritten; and how many were."""
    out, changed = [], 0
    for tf in msg.transforms:
        parent, child = str(tf.header.frame_id).lstrip("/"), str(tf.child_frame_id).lstrip("/")
        try:
            if parent == world:
                tf = dataclasses.replace(tf, transform=_moved(tf.transform, T))
                changed += 1
            elif child == world:
                pose = np.eye(4)
                r, tr = tf.transform.rotation, tf.transform.translation
                pose[:3, :3] = quaternion_xyzw_to_rotation((r.x, r.y, r.z, r.w))
                pose[:3, 3] = (tr.x, tr.y, tr.z)
                tf = dataclasses.replace(tf, transform=_with_pose(tf.transform, pose @ T_inv))
                changed += 1
        except GeometryError as exc:
            raise BagError(f"{where}: transform {parent} -> {child}: {exc}") from None
        out.append(tf)
    return dataclasses.replace(msg, transforms=out), changed


def _reframe_cloud(msg: Any, T: np.ndarray, where: str) -> tuple[Any, int]:
    """The skeleton cloud with each point's x, y, z mapped by ``T`` in place of the old values; and its points."""
    try:
        read_skeleton_points(msg, where)  # checks the layout and that the buffer matches its sizes
    except AdapterError as exc:
        raise BagError(f"{where}: not a structured skeleton cloud (see docs/bags.md): {exc}") from None
    height, width = int(msg.height), int(msg.width)
    if height * width == 0:
        return msg, 0
    layout = {str(f.name): (int(f.offset), int(f.datatype)) for f in msg.fields}
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype({
        "names": ["x", "y", "z"],
        "formats": [order + _FLOAT_FIELD_TYPES[layout[a][1]] for a in "xyz"],
        "offsets": [layout[a][0] for a in "xyz"],
        "itemsize": int(msg.point_step),
    })
    buffer = bytearray(np.asarray(msg.data, dtype=np.uint8).tobytes())
    points = np.ndarray((height, width), dtype=dtype, buffer=buffer, strides=(int(msg.row_step), int(msg.point_step)))
    xyz_old_m = np.stack([points[a].astype(np.float64) for a in "xyz"], axis=-1)
    xyz_new_m = xyz_old_m @ T[:3, :3].T + T[:3, 3]
    xyz_new_m[~np.all(np.isfinite(xyz_old_m), axis=-1)] = np.nan
    for axis, a in enumerate("xyz"):
        points[a] = xyz_new_m[..., axis]
    cov_index = {"cov_xx": (0, 0), "cov_yy": (1, 1), "cov_zz": (2, 2), "cov_xy": (0, 1), "cov_xz": (0, 2),
                 "cov_yz": (1, 2)}
    if all(n in layout and layout[n][1] in _FLOAT_FIELD_TYPES for n in cov_index):  # R C R^T (sigma_m stays)
        cov_dtype = np.dtype({"names": list(cov_index),
                              "formats": [order + _FLOAT_FIELD_TYPES[layout[n][1]] for n in cov_index],
                              "offsets": [layout[n][0] for n in cov_index], "itemsize": int(msg.point_step)})
        cov_points = np.ndarray((height, width), dtype=cov_dtype, buffer=buffer,
                                strides=(int(msg.row_step), int(msg.point_step)))
        cov = np.zeros((height, width, 3, 3))
        for n, (r, c) in cov_index.items():
            cov[..., r, c] = cov[..., c, r] = cov_points[n].astype(np.float64)
        turned = T[:3, :3] @ cov @ T[:3, :3].T
        for n, (r, c) in cov_index.items():
            cov_points[n] = turned[..., r, c]
    return dataclasses.replace(msg, data=np.frombuffer(bytes(buffer), dtype=np.uint8)), height * width


def reframe_bag(src: str | Path, dst: str | Path, new_from_old: np.ndarray | Sequence[Any], *,
                world_frame: str | None = None, ground_truth_topic: str = GROUND_TRUTH_TOPIC,
                overwrite: bool = False, typestore: Any = None) -> ReframeStats:
    """Write ``src`` to ``dst`` with its world frame moved by ``new_from_old`` (see the module docstring).

    Args:
        src: bag folder or ``.mcap`` file with ``/tf_static`` extrinsics.
        dst: output (``.mcap`` for one file, else a bag folder); never ``src``.
        new_from_old: (4, 4) rigid transform, or ``(R, t)``: a point ``p`` of the old world
            is ``R p + t`` in the new one (:func:`named_transform` gives the named ones).
        world_frame: the world frame id; default the ground truth's ``header.frame_id``,
            else the single root frame of ``/tf_static``.
        ground_truth_topic: the ground-truth skeleton topic (skipped when absent).
        overwrite: replace an existing ``dst``.
        typestore: typestore for bags without embedded definitions.

    Returns:
        :class:`ReframeStats`.

    Raises:
        BagError: unreadable bag, no ``/tf_static`` extrinsics from the world frame, a world
            frame that cannot be told, a ground truth that is not a skeleton cloud in the
            world frame, or ``dst`` exists (without ``overwrite``) or is ``src``.
        ValueError: ``new_from_old`` is not a rigid transform.
    """
    src, dst = Path(src), Path(dst)
    T = as_transform(new_from_old)
    T_inv = invert_transform(T)
    if dst.exists() and dst.resolve() == src.resolve():
        raise BagError(f"{dst}: the output must not be the input bag")
    with BagReader(src, typestore) as reader:
        topics = reader.topics
        tf_topics = [t for t in TF_TOPICS if t in topics and topics[t].msgtype == _TF_TYPE]
        world = _world_frame_of(reader, world_frame, ground_truth_topic)

        serialize = reader.typestore.serialize_cdr
        counts = {"transforms": 0, "tf_messages": 0, "gt_messages": 0, "gt_points": 0, "copied": 0}
        with BagWriter(dst, reader.typestore, overwrite=overwrite) as bag:
            for name, topic in topics.items():
                bag.add_topic(name, topic.msgtype, qos=LATCHED if name == "/tf_static" else RELIABLE,
                              msgdef=topic.msgdef or None, rihs01=topic.digest or None)
            for m in reader.messages():
                where = f"{src}: topic {m.topic!r} at log time {m.log_time_ns} ns"
                if m.topic in tf_topics:
                    msg, changed = _reframe_tf(reader.deserialize(m), world, T, T_inv, where)
                    if changed:
                        counts["transforms"] += changed
                        counts["tf_messages"] += 1
                        bag.write_raw(m.topic, m.log_time_ns, serialize(msg, m.msgtype))
                        continue
                elif m.topic == ground_truth_topic:
                    cloud = reader.deserialize(m)
                    frame = str(cloud.header.frame_id).lstrip("/")
                    if frame != world:
                        raise BagError(f"{where}: ground truth in frame {frame!r}, not the world frame {world!r}")
                    msg, points = _reframe_cloud(cloud, T, where)
                    counts["gt_messages"] += 1
                    counts["gt_points"] += points
                    bag.write_raw(m.topic, m.log_time_ns, serialize(msg, m.msgtype))
                    continue
                counts["copied"] += 1
                bag.write_raw(m.topic, m.log_time_ns, m.raw)
    return ReframeStats(src, dst, world, T, counts["transforms"], counts["tf_messages"], counts["gt_messages"],
                        counts["gt_points"], counts["copied"])
