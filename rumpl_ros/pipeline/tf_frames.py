"""Coordinate frames the node publishes on TF: the rig's camera optical frames and people's body frames (ROS-free).

* **Camera frames** (:func:`camera_frame_transforms`): for each calibrated camera, the pose of its
  optical frame (REP-103 optical: z forward, x right, y down) in the world frame, from the
  calibration's extrinsics ``x_cam = R x_world + t``: rotation ``R^T``, translation the camera
  centre ``-R^T t``. Static: published once on ``/tf_static``.
* **Body frames** (:func:`body_frame_transform`), ROS4HRI style (REP-155 ``body_<id>``): origin
  at the hips' midpoint, z along the torso (hips' midpoint to shoulders' midpoint), y to the
  person's left (from the right hip and shoulder to the left ones, made perpendicular to z),
  x = y cross z, out of the chest. The frame comes from the person's own joints only, never from
  the world frame's axes, so it is the same body frame in a z-up, y-up or tilted world.

A transform is a :class:`FrameTransform`: the child frame's origin and axes in the parent frame.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from rumpl_ros.geometry import Camera
from rumpl_ros.geometry.calibration import rotation_to_quaternion_xyzw
from rumpl_ros.types import FrameTransform, Skeleton3D, SkeletonFrame

__all__ = [
    "MIN_TORSO_M",
    "FrameTransform",
    "body_frame_transform",
    "body_frame_transforms",
    "camera_frame_transforms",
]

#: COCO-17 indices of the joints a body frame is built from.
_L_SHOULDER, _R_SHOULDER, _L_HIP, _R_HIP = 5, 6, 11, 12
#: Torso height and width below which no body frame is given (a degenerate torso), metres.
MIN_TORSO_M = 0.05


def _transform(parent: str, child: str, rotation: np.ndarray, translation: np.ndarray) -> FrameTransform:
    q = rotation_to_quaternion_xyzw(rotation)
    return FrameTransform(parent, child, (float(translation[0]), float(translation[1]), float(translation[2])),
                          (float(q[0]), float(q[1]), float(q[2]), float(q[3])))


def camera_frame_transforms(cameras: Mapping[str, Camera], world_frame: str,
                            frame_ids: Mapping[str, str] | None = None) -> tuple[list[FrameTransform], list[str]]:
    """One static transform ``world_frame -> optical frame`` per camera, from its extrinsics.

    Args:
        cameras: camera name -> calibrated camera (``R``, ``t``: world -> camera).
        world_frame: the calibration's world frame id (the parent).
        frame_ids: camera name -> optical frame id to publish; default the camera's
            ``frame_id``, else ``<name>_optical_frame``.

    Returns:
        (transforms, problems): one transform per camera, in name order, and one line per
        camera left out (a frame id used twice, or equal to the world frame).
    """
    out: list[FrameTransform] = []
    problems: list[str] = []
    used: dict[str, str] = {}
    for name in sorted(cameras):
        cam = cameras[name]
        child = (frame_ids or {}).get(name) or cam.frame_id or f"{name}_optical_frame"
        if child == world_frame:
            problems.append(f"camera {name!r}: its optical frame id {child!r} is the world frame; not published")
            continue
        if child in used:
            problems.append(f"camera {name!r}: optical frame id {child!r} is camera {used[child]!r}'s too; "
                            "not published (set <camera>.optical_frame)")
            continue
        used[child] = name
        rotation = np.asarray(cam.R, dtype=np.float64).T  # optical axes in world coordinates
        out.append(_transform(world_frame, child, rotation, -rotation @ np.asarray(cam.t, dtype=np.float64)))
    return out, problems


def body_frame_transform(skeleton: Skeleton3D, world_frame: str, child_frame: str) -> FrameTransform | None:
    """The body frame of one person (module docstring), or None without both hips and shoulders or with
    a torso shorter or narrower than :data:`MIN_TORSO_M`."""
    joints = np.asarray(skeleton.joints_world_m, dtype=np.float64)
    needed = [_L_SHOULDER, _R_SHOULDER, _L_HIP, _R_HIP]
    if not (np.asarray(skeleton.valid)[needed].all() and np.isfinite(joints[needed]).all()):
        return None
    origin = (joints[_L_HIP] + joints[_R_HIP]) / 2
    up = (joints[_L_SHOULDER] + joints[_R_SHOULDER]) / 2 - origin
    height = float(np.linalg.norm(up))
    if height < MIN_TORSO_M:
        return None
    z = up / height
    left = (joints[_L_HIP] - joints[_R_HIP]) + (joints[_L_SHOULDER] - joints[_R_SHOULDER])
    left = left - z * float(left @ z)
    width = float(np.linalg.norm(left))
    if width < MIN_TORSO_M:
        return None
    y = left / width
    x = np.cross(y, z)
    return _transform(world_frame, child_frame, np.column_stack([x, y, z]), origin)


def body_frame_transforms(frame: SkeletonFrame, prefix: str = "body_",
                          skeletons: Iterable[Skeleton3D] | None = None) -> tuple[list[FrameTransform], int]:
    """Body frames ``<prefix><person_id>`` of a set's tracked people (``person_id >= 0``), in ``frame.frame_id``.

    Returns:
        (transforms, left out): the frames, and how many tracked people had none (no hips and
        shoulders, or a degenerate torso). Untracked people (``person_id`` -1) get no frame.
    """
    out: list[FrameTransform] = []
    missing = 0
    for skeleton in frame.skeletons if skeletons is None else skeletons:
        if skeleton.person_id < 0:
            continue
        transform = body_frame_transform(skeleton, frame.frame_id, f"{prefix}{skeleton.person_id}")
        if transform is None:
            missing += 1
        else:
            out.append(transform)
    return out, missing
