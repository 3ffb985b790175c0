"""Import a multi-camera recording made outside ROS (OpenPose JSON + a calibration file) as a bag.

Input: one OpenPose JSON folder per camera (``camNN_json/<name>.<frame>.json``,
as OpenPose and Pose2Sim write them), and a calibration with intrinsics and
extrinsics per camera (Pose2Sim / anipose ``Calib*.toml``, or any file
``rumpl_ros.geometry.load_cameras`` reads). JSON folders are paired with the
calibration's cameras in the order given; cameras are named as in the
calibration.

Output: a bag with the topics of ``docs/bags.md``: ``/tf_static``,
``/<cam>/camera_info``, ``/<cam>/keypoints`` (structured keypoint clouds, every
detected person of each frame, untracked) and, from optional TRC files,
``/ground_truth/skeletons`` (one person per TRC; the 13 COCO joints a Pose2Sim
TRC has). All cameras of frame ``i`` share the stamp ``start + i / fps``; TRC
``Frame#`` ``i + 1`` is frame ``i`` (the Pose2Sim convention).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rumpl_ros.geometry import Camera
from rumpl_ros.skeleton import NUM_JOINTS, to_coco17
from rumpl_ros.types import Detections2D, Skeleton3D, SkeletonFrame

from .errors import BagError
from .messages import CAMERA_INFO_TYPE, TF_MESSAGE_TYPE, camera_info_message, tf_message
from .synthetic import GROUND_TRUTH_TOPIC
from .writer import LATCHED, BagWriter

__all__ = ["ConvertedRecording", "openpose_to_bag", "read_openpose_folders"]


class ConvertedRecording(NamedTuple):
    """What :func:`openpose_to_bag` wrote: camera name -> JSON folder, frames per camera, ground-truth frames."""

    cameras: dict[str, Path]
    frames: dict[str, int]
    ground_truth_frames: int
    counts: dict[str, int]


def read_openpose_folders(folders: Sequence[str | Path], skeleton: str = "body25b") -> list[tuple[np.ndarray,
                                                                                                   np.ndarray]]:
    """Per folder ``(pixels (F, P, 17, 2), confidence (F, P, 17))`` in COCO-17, NaN / 0 where missing.

    Folders must be named ``<camera>_json`` (OpenPose / Pose2Sim); frames are ordered
    by the number in the file names (``rumpl_ros.datasets.load_pose2sim_openpose``).

    Raises:
        BagError: a folder is missing, misnamed, or holds malformed JSON.
    """
    from rumpl_ros.datasets import DatasetError, load_pose2sim_openpose
    from rumpl_ros.skeleton import source_format_indices

    try:
        n_src, _ = source_format_indices(skeleton)
    except KeyError as exc:
        raise BagError(str(exc).strip("'\"")) from None
    loaded: dict[Path, dict[str, np.ndarray]] = {}
    out = []
    for folder in map(Path, folders):
        if not folder.is_dir():
            raise BagError(f"{folder}: no such OpenPose JSON folder")
        if not folder.name.endswith("_json"):
            raise BagError(f"{folder}: expected an OpenPose folder named <camera>_json")
        parent = folder.parent.resolve()
        try:
            if parent not in loaded:
                loaded[parent] = load_pose2sim_openpose(parent, keypoints=n_src)
        except DatasetError as exc:
            raise BagError(str(exc)) from None
        data = loaded[parent][folder.name.removesuffix("_json")]
        pixels, conf = to_coco17(data[..., :2], data[..., 2], skeleton)
        out.append((pixels, conf))
    return out


def _trc_truth(paths: Sequence[str | Path]) -> list[np.ndarray]:
    from rumpl_ros.datasets import DatasetError, load_trc, trc_to_coco17

    truth = []
    for path in paths:
        try:
            trc = load_trc(path)
        except DatasetError as exc:
            raise BagError(str(exc)) from None
        joints = np.full((int(trc.frame_numbers.max()), NUM_JOINTS, 3), np.nan)
        coco = trc_to_coco17(trc)
        joints[trc.frame_numbers - 1] = coco  # Frame# i + 1 is frame i
        truth.append(joints)
    return truth


def openpose_to_bag(
    calibration: Mapping[str, Camera],
    folders: Sequence[str | Path],
    out: str | Path,
    *,
    fps: float = 60.0,
    skeleton: str = "body25b",
    trc: Sequence[str | Path] = (),
    start_time_ns: int = 1_700_000_000 * 1_000_000_000,
    world_frame: str = "world",
    typestore: Any = None,
    overwrite: bool = False,
) -> ConvertedRecording:
    """Write a bag from OpenPose JSON folders and a calibration (see the module docstring).

    Args:
        calibration: cameras in calibration order (``load_cameras(path)``).
        folders: one JSON folder per camera, in the calibration's camera order.
        out: output ``.mcap`` (or bag folder).
        fps: frame rate of the recording.
        skeleton: keypoint layout of the JSON (``body25b``, ``body25``, ``coco18``, ``coco17``).
        trc: optional TRC files (one person each) for ground truth.
        start_time_ns: stamp of frame 0.
        world_frame: world frame id.
        typestore: rosbags typestore (default ``msg_adapters.make_typestore()``).
        overwrite: replace an existing bag.

    Raises:
        BagError: counts of folders and cameras differ, or an input is unreadable.
    """
    from msg_adapters import RosbagsTypes, detections2d_to_keypoints_cloud, make_typestore
    from msg_adapters import skeleton_frame_to_pointcloud2 as to_cloud

    cams = list(calibration.values())
    if len(folders) != len(cams):
        raise BagError(f"{len(folders)} OpenPose folders for {len(cams)} calibrated cameras "
                       f"({', '.join(c.name for c in cams)}); give one folder per camera, in that order")
    if not fps > 0:
        raise BagError(f"fps must be > 0, got {fps}")
    cams = [c if c.frame_id else dataclasses.replace(c, frame_id=f"{c.name}_optical_frame") for c in cams]
    detections = read_openpose_folders(folders, skeleton)
    truth = _trc_truth(trc)
    typestore = typestore if typestore is not None else make_typestore()
    factory = RosbagsTypes(typestore)
    n_frames = max(len(p) for p, _ in detections)
    n_truth = max((len(t) for t in truth), default=0)
    stamp = [start_time_ns + round(i * 1e9 / fps) for i in range(max(n_frames, n_truth))]
    with BagWriter(out, typestore, overwrite=overwrite) as bag:
        bag.add_topic("/tf_static", TF_MESSAGE_TYPE, qos=LATCHED)
        for cam in cams:
            bag.add_topic(f"/{cam.name}/camera_info", CAMERA_INFO_TYPE)
            bag.add_topic(f"/{cam.name}/keypoints", "sensor_msgs/msg/PointCloud2")
        if truth:
            bag.add_topic(GROUND_TRUTH_TOPIC, "sensor_msgs/msg/PointCloud2")
        bag.write("/tf_static", start_time_ns - 1_000_000, tf_message(factory, cams, start_time_ns, world_frame))
        for i in range(len(stamp)):
            for cam, (pixels, conf) in zip(cams, detections, strict=True):
                if i >= len(pixels):
                    continue
                bag.write(f"/{cam.name}/camera_info", stamp[i], camera_info_message(factory, cam, stamp[i]))
                det = Detections2D(stamp[i], cam.frame_id, pixels[i], conf[i])
                keep = np.any(det.confidence > 0, axis=1)
                det = Detections2D(det.stamp_ns, det.frame_id, det.pixels[keep], det.confidence[keep])
                bag.write(f"/{cam.name}/keypoints", stamp[i] + 1, detections2d_to_keypoints_cloud(det, factory))
            people = []
            for pid, joints in enumerate(truth):
                if i < len(joints):
                    valid = np.all(np.isfinite(joints[i]), axis=-1)
                    if valid.any():
                        people.append(Skeleton3D(joints[i], valid.astype(float), valid, pid))
            if people:
                bag.write(GROUND_TRUTH_TOPIC, stamp[i] + 2, to_cloud(SkeletonFrame(stamp[i], world_frame,
                                                                                   tuple(people)), factory))
        counts = dict(bag.counts)
    return ConvertedRecording(
        cameras={cam.name: Path(f) for cam, f in zip(cams, folders, strict=True)},
        frames={cam.name: len(p) for cam, (p, _c) in zip(cams, detections, strict=True)},
        ground_truth_frames=counts.get(GROUND_TRUTH_TOPIC, 0),
        counts=counts,
    )
