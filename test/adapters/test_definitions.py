"""Bundled yolo_msgs / hri_msgs definitions: typestore registration, bags written and read without ROS."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from adapter_helpers import STAMP_NS

from msg_adapters import (
    AdapterError,
    RosbagsTypes,
    detections2d_to_skeleton2d,
    detections2d_to_yolo,
    hri_skeleton2d_to_detections2d,
    make_typestore,
    message_definitions,
    register_custom_types,
    yolo_to_detections2d,
)
from rumpl_ros.skeleton import COCO18_NAMES, NUM_JOINTS
from rumpl_ros.types import Detections2D

YOLO_TYPES = {
    "BoundingBox2D",
    "BoundingBox3D",
    "Detection",
    "DetectionArray",
    "KeyPoint2D",
    "KeyPoint2DArray",
    "KeyPoint3D",
    "KeyPoint3DArray",
    "Mask",
    "Point2D",
    "Pose2D",
    "Vector2",
}


def test_definitions_present() -> None:
    defs = message_definitions()
    assert {n.split("/")[-1] for n in defs if n.startswith("yolo_msgs/")} == YOLO_TYPES
    assert {n for n in defs if n.startswith("hri_msgs/")} == {
        "hri_msgs/msg/IdsList",
        "hri_msgs/msg/NormalizedPointOfInterest2D",
        "hri_msgs/msg/Skeleton2D",
    }
    assert "NormalizedPointOfInterest2D[18] skeleton" in defs["hri_msgs/msg/Skeleton2D"]
    assert "KeyPoint3DArray keypoints3d" in defs["yolo_msgs/msg/Detection"]


def test_skeleton2d_constants_and_fixed_array(typestore: Any) -> None:
    cls = typestore.types["hri_msgs/msg/Skeleton2D"]
    names = [n.upper() for n in COCO18_NAMES]
    assert [getattr(cls, n) for n in names] == list(range(18))
    _consts, fields = typestore.fielddefs["hri_msgs/msg/Skeleton2D"]
    assert fields[1][1][1][1] == 18  # fixed-size array, ROS 2 branch


def test_register_is_idempotent_and_detects_conflicts() -> None:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = make_typestore()
    register_custom_types(store)  # again: no error
    other = get_typestore(Stores.ROS2_JAZZY)
    other.register(get_types_from_msg("float64 x", "hri_msgs/msg/NormalizedPointOfInterest2D"))
    with pytest.raises(AdapterError, match="cannot register hri_msgs, yolo_msgs types"):
        register_custom_types(other)


def _detections() -> Detections2D:
    pixels = np.full((1, NUM_JOINTS, 2), np.nan)
    conf = np.zeros((1, NUM_JOINTS))
    pixels[0, [0, 5, 6, 15]] = [[320.0, 100.0], [300.0, 150.0], [340.0, 150.0], [310.0, 400.0]]
    conf[0, [0, 5, 6, 15]] = [0.9, 0.8, 0.85, 0.4]
    return Detections2D(STAMP_NS, "cam0_optical", pixels, conf, ("3",))


def test_mcap_bag_without_ros(tmp_path: Path, typestore: Any, rosbags_types: RosbagsTypes) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    dets = _detections()
    bag = tmp_path / "bag"
    with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        yolo = writer.add_connection("/cam0/yolo/detections", "yolo_msgs/msg/DetectionArray", typestore=typestore)
        hri = writer.add_connection("/cam0/humans/bodies/b3/skeleton2d", "hri_msgs/msg/Skeleton2D", typestore=typestore)
        msg = detections2d_to_yolo(dets, rosbags_types)
        writer.write(yolo, STAMP_NS, typestore.serialize_cdr(msg, "yolo_msgs/msg/DetectionArray"))
        msg = detections2d_to_skeleton2d(dets, rosbags_types, image_size=(640, 480))
        writer.write(hri, STAMP_NS, typestore.serialize_cdr(msg, "hri_msgs/msg/Skeleton2D"))

    from rosbags.typesys import Stores, get_typestore

    # A plain Jazzy store: the bag's embedded schemas are enough to read it.
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        got = {c.topic: reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages()}
    from_yolo = yolo_to_detections2d(got["/cam0/yolo/detections"])
    from_hri = hri_skeleton2d_to_detections2d(got["/cam0/humans/bodies/b3/skeleton2d"], image_size=(640, 480))
    for back in (from_yolo, from_hri):
        np.testing.assert_allclose(back.pixels, dets.pixels, atol=1e-3, equal_nan=True)
        np.testing.assert_allclose(back.confidence, dets.confidence, atol=1e-6)
        assert back.stamp_ns == STAMP_NS
