"""Input adapters against hand-checked messages, and round trips through rclpy / rosbags messages."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from adapter_helpers import STAMP_NS, cloud, hri_skeleton, yolo_array, yolo_detection, yolo_keypoint

from msg_adapters import (
    INPUT_ADAPTERS,
    AdapterError,
    RclpyTypes,
    RosbagsTypes,
    UnknownAdapterError,
    body_id_from_topic,
    detections2d_to_keypoints_cloud,
    detections2d_to_skeleton2d,
    detections2d_to_yolo,
    get_input_adapter,
    hri_skeleton2d_to_detections2d,
    keypoints_cloud_to_detections2d,
    yolo_to_detections2d,
)
from msg_adapters.layout import SkeletonPoints, person_rows
from rumpl_ros.skeleton import NUM_JOINTS, joint_index
from rumpl_ros.types import Detections2D

IMAGE = (640, 480)


def _assert_same(a: Detections2D, b: Detections2D) -> None:
    assert a.stamp_ns == b.stamp_ns
    assert a.frame_id == b.frame_id
    assert a.track_ids == b.track_ids
    np.testing.assert_allclose(a.confidence, b.confidence, atol=1e-6)
    np.testing.assert_allclose(a.pixels, b.pixels, atol=1e-3, equal_nan=True)


def _sample_detections() -> Detections2D:
    pixels = np.full((2, NUM_JOINTS, 2), np.nan)
    conf = np.zeros((2, NUM_JOINTS))
    pixels[0, [0, 5, 9, 16]] = [[100.0, 50.0], [210.5, 140.25], [700.0, -5.0], [320.0, 470.0]]
    conf[0, [0, 5, 9, 16]] = [0.9, 0.8, 0.6, 0.3]
    pixels[1, [5, 6]] = [[400.0, 200.0], [430.0, 205.0]]
    conf[1, [5, 6]] = [0.7, 0.75]
    return Detections2D(STAMP_NS, "cam0_optical", pixels, conf, ("7", ""), "cam0")


# --------------------------------------------------------------------------- yolo


def _yolo_example() -> Any:
    return yolo_array(
        [
            yolo_detection(
                [
                    yolo_keypoint(1, 100.0, 50.0, 0.9),
                    yolo_keypoint(10, 700.0, -5.0, 0.6),
                    yolo_keypoint(17, 320.5, 470.25, 0.3),
                ],
                det_id="7",
            ),
            yolo_detection([yolo_keypoint(1, 5.0, 5.0, 0.9)], class_name="car", class_id=2),
            yolo_detection([yolo_keypoint(6, 200.0, 200.0, 0.8)], class_name="", class_id=0),
            yolo_detection([], det_id="9"),
            yolo_detection([yolo_keypoint(2, math.nan, 10.0, 0.9), yolo_keypoint(3, 10.0, 10.0, 0.0)], det_id="11"),
        ]
    )


def test_yolo_hand_checked() -> None:
    dets = yolo_to_detections2d(_yolo_example(), camera="cam0")

    # car ignored; the keypoint-less person and the one with only NaN / zero-score keypoints dropped.
    assert dets.num_persons == 2
    assert dets.track_ids == ("7", "")
    assert dets.stamp_ns == STAMP_NS and dets.frame_id == "cam0_optical" and dets.camera == "cam0"
    assert dets.pixels[0, joint_index("nose")].tolist() == [100.0, 50.0]
    assert dets.pixels[0, joint_index("left_wrist")].tolist() == [700.0, -5.0]  # outside the image: kept
    assert dets.pixels[0, joint_index("right_ankle")].tolist() == [320.5, 470.25]
    assert dets.confidence[0].tolist() == pytest.approx([0.9] + [0.0] * 8 + [0.6] + [0.0] * 6 + [0.3])
    omitted = [j for j in range(NUM_JOINTS) if j not in (0, 9, 16)]
    assert np.all(np.isnan(dets.pixels[0, omitted]))
    assert dets.pixels[1, joint_index("left_shoulder")].tolist() == [200.0, 200.0]
    assert np.count_nonzero(dets.confidence[1]) == 1


def test_yolo_drop_outside_needs_and_uses_image_size() -> None:
    dets = yolo_to_detections2d(_yolo_example(), image_size=IMAGE, drop_outside=True)
    assert dets.confidence[0, joint_index("left_wrist")] == 0.0
    assert np.isnan(dets.pixels[0, joint_index("left_wrist")]).all()
    assert dets.confidence[0, joint_index("right_ankle")] == pytest.approx(0.3)
    with pytest.raises(AdapterError, match="needs image_size"):
        yolo_to_detections2d(_yolo_example(), drop_outside=True)


@pytest.mark.parametrize(
    ("keypoints", "match"),
    [
        ([yolo_keypoint(0, 1.0, 1.0, 0.5)], r"data\[0\]\.id: 0 is outside 1\.\.17"),
        ([yolo_keypoint(18, 1.0, 1.0, 0.5)], r"18 is outside 1\.\.17"),
        ([yolo_keypoint(-3, 1.0, 1.0, 0.5)], r"-3 is outside"),
        (
            [yolo_keypoint(4, 1.0, 1.0, 0.5), yolo_keypoint(4, 2.0, 2.0, 0.5)],
            r"data\[1\]\.id: keypoint id 4 appears twice",
        ),
        ([yolo_keypoint(4.0, 1.0, 1.0, 0.5)], r"expected an integer"),  # type: ignore[arg-type]
        ([yolo_keypoint(4, "1", 1.0, 0.5)], r"point\.x: expected a number"),  # type: ignore[arg-type]
    ],
)
def test_yolo_structural_errors(keypoints: list[Any], match: str) -> None:
    with pytest.raises(AdapterError, match=match):
        yolo_to_detections2d(yolo_array([yolo_detection(keypoints)]))


def test_yolo_empty_and_missing_fields() -> None:
    assert yolo_to_detections2d(yolo_array([])).num_persons == 0
    msg = yolo_array([yolo_detection([])])
    del msg.detections[0].keypoints
    with pytest.raises(AdapterError, match=r"DetectionArray\.detections\[0\]: no field 'keypoints'"):
        yolo_to_detections2d(msg)


def test_yolo_round_trip_rosbags(typestore: Any, rosbags_types: RosbagsTypes) -> None:
    dets = _sample_detections()
    msg = detections2d_to_yolo(dets, rosbags_types)
    assert [kp.id for kp in msg.detections[0].keypoints.data] == [1, 6, 10, 17]  # COCO index + 1
    assert msg.detections[0].class_name == "person" and msg.detections[0].id == "7"
    assert msg.detections[1].bbox.center.position.x == pytest.approx(415.0)
    raw = typestore.serialize_cdr(msg, "yolo_msgs/msg/DetectionArray")
    back = typestore.deserialize_cdr(raw, "yolo_msgs/msg/DetectionArray")
    _assert_same(yolo_to_detections2d(back), dets)


# --------------------------------------------------------------------------- hri_msgs/Skeleton2D


def _hri_points() -> list[tuple[float, float, float]]:
    points = [(0.0, 0.0, 0.0)] * 18
    points[0] = (0.5, 0.25, 0.9)  # nose
    points[1] = (0.5, 0.3, 1.0)  # neck: not in COCO-17
    points[2] = (0.4, 0.4, 0.8)  # right shoulder
    points[16] = (0.6, 0.2, 0.7)  # left ear
    points[10] = (1.1, 0.9, 0.5)  # right ankle, outside the image
    return points


def test_hri_hand_checked() -> None:
    dets = hri_skeleton2d_to_detections2d(hri_skeleton(_hri_points()), image_size=IMAGE, track_id="b1")
    assert dets.num_persons == 1 and dets.track_ids == ("b1",)
    assert dets.pixels[0, joint_index("nose")].tolist() == pytest.approx([320.0, 120.0])
    assert dets.pixels[0, joint_index("right_shoulder")].tolist() == pytest.approx([256.0, 192.0])
    assert dets.pixels[0, joint_index("left_ear")].tolist() == pytest.approx([384.0, 96.0])
    assert dets.pixels[0, joint_index("right_ankle")].tolist() == pytest.approx([704.0, 432.0])
    assert np.count_nonzero(dets.confidence) == 4  # zero c = missing, neck dropped
    assert dets.confidence[0, joint_index("left_ear")] == pytest.approx(0.7)

    dropped = hri_skeleton2d_to_detections2d(hri_skeleton(_hri_points()), image_size=IMAGE, drop_outside=True)
    assert dropped.confidence[0, joint_index("right_ankle")] == 0.0 and dropped.track_ids == ("",)


def test_hri_errors_and_empty() -> None:
    with pytest.raises(AdapterError, match="image_size"):
        hri_skeleton2d_to_detections2d(hri_skeleton(_hri_points()))
    with pytest.raises(AdapterError, match="positive finite"):
        hri_skeleton2d_to_detections2d(hri_skeleton(_hri_points()), image_size=(0, 480))
    with pytest.raises(AdapterError, match=r"17 points, expected 18"):
        hri_skeleton2d_to_detections2d(hri_skeleton(_hri_points()[:17]), image_size=IMAGE)
    empty = hri_skeleton2d_to_detections2d(hri_skeleton([(0.0, 0.0, 0.0)] * 18), image_size=IMAGE)
    assert empty.num_persons == 0


def test_body_id_from_topic() -> None:
    assert body_id_from_topic("/humans/bodies/a1b2/skeleton2d") == "a1b2"
    assert body_id_from_topic("/cam0/humans/bodies/x9/skeleton2d") == "x9"
    with pytest.raises(AdapterError, match="not a ROS4HRI body topic"):
        body_id_from_topic("/humans/bodies/tracked")


def test_hri_round_trip_rosbags(typestore: Any, rosbags_types: RosbagsTypes) -> None:
    dets = _sample_detections()
    one = Detections2D(dets.stamp_ns, dets.frame_id, dets.pixels[1:], dets.confidence[1:], ("b2",))
    msg = detections2d_to_skeleton2d(one, rosbags_types, image_size=IMAGE)
    assert len(msg.skeleton) == 18
    neck = msg.skeleton[msg.NECK]  # both shoulders valid: midpoint, lower confidence
    assert (neck.x, neck.y, neck.c) == pytest.approx(((400 + 430) / 2 / 640, (200 + 205) / 2 / 480, 0.7))
    back = typestore.deserialize_cdr(typestore.serialize_cdr(msg, "hri_msgs/msg/Skeleton2D"), "hri_msgs/msg/Skeleton2D")
    _assert_same(hri_skeleton2d_to_detections2d(back, image_size=IMAGE, track_id="b2"), one)


# --------------------------------------------------------------------------- structured keypoints cloud


def test_keypoints_cloud_hand_checked() -> None:
    msg = cloud(
        [
            (100.0, 50.0, 0.0, 0.9, 3, 0),
            (110.0, 60.0, 0.0, 0.8, 3, 5),
            (200.0, 210.0, 0.0, 0.7, -1, 16),
            (300.0, 310.0, 0.0, 0.6, -2, 16),
            (math.nan, 5.0, 0.0, 0.5, 3, 7),
            (-20.0, 900.0, 0.0, 0.4, 3, 9),
        ]
    )
    dets = keypoints_cloud_to_detections2d(msg, camera="cam0")
    assert dets.track_ids == ("3", "", "")
    assert dets.pixels[0, 0].tolist() == [100.0, 50.0]
    assert dets.pixels[0, 9].tolist() == [-20.0, 900.0]  # outside the image: kept
    assert dets.confidence[0, 7] == 0.0  # NaN pixel: missing
    assert dets.pixels[1, 16].tolist() == [200.0, 210.0] and dets.pixels[2, 16].tolist() == [300.0, 310.0]
    assert keypoints_cloud_to_detections2d(msg, image_size=IMAGE, drop_outside=True).confidence[0, 9] == 0.0


def test_keypoints_cloud_duplicate_joint() -> None:
    with pytest.raises(AdapterError, match="person 3 has joint 5 more than once"):
        keypoints_cloud_to_detections2d(cloud([(1.0, 1.0, 0.0, 0.9, 3, 5), (2.0, 2.0, 0.0, 0.9, 3, 5)]))


def _person_rows_reference(person: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Person ids in order of first appearance and each point's index into them, one point at a time."""
    ids: list[int] = []
    for pid in person.tolist():
        if pid not in ids:
            ids.append(pid)
    return np.array(ids, dtype=np.int64), np.array([ids.index(p) for p in person.tolist()], dtype=np.int64)


@pytest.mark.parametrize("layout", ["runs_ascending", "runs_descending", "runs_any_order", "shuffled"])
def test_person_rows_matches_reference(layout: str) -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        ids = rng.choice(np.arange(-6, 9), size=rng.integers(1, 6), replace=False)
        ids = {"runs_ascending": np.sort(ids), "runs_descending": np.sort(ids)[::-1]}.get(layout, ids)
        joints = [np.sort(rng.choice(NUM_JOINTS, rng.integers(1, NUM_JOINTS + 1), replace=False)) for _ in ids]
        person = np.concatenate([[pid] * len(js) for pid, js in zip(ids, joints, strict=True)]).astype(np.int64)
        joint = np.concatenate(joints).astype(np.int64)
        if layout == "shuffled":
            order = rng.permutation(person.size)
            person, joint = person[order], joint[order]
        points = SkeletonPoints(STAMP_NS, "cam0", np.zeros((person.size, 3)), np.ones(person.size), person, joint,
                                None, None)
        got, want = person_rows(points), _person_rows_reference(person)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        dup = np.concatenate([joint[:1], joint])  # the first point's joint again, same person
        with pytest.raises(AdapterError, match="more than once"):
            person_rows(SkeletonPoints(STAMP_NS, "cam0", np.zeros((dup.size, 3)), np.ones(dup.size),
                                       np.concatenate([person[:1], person]), dup, None, None))


def test_keypoints_cloud_round_trip_rclpy(rclpy_types: RclpyTypes) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    dets = _sample_detections()
    msg = detections2d_to_keypoints_cloud(dets, rclpy_types)
    assert isinstance(msg, PointCloud2) and msg.width == 6 and msg.is_dense
    back = deserialize_message(serialize_message(msg), PointCloud2)
    _assert_same(keypoints_cloud_to_detections2d(back), dets)


def test_keypoints_cloud_round_trip_rosbags(typestore: Any, rosbags_types: RosbagsTypes) -> None:
    dets = _sample_detections()
    msg = detections2d_to_keypoints_cloud(dets, rosbags_types)
    raw = typestore.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2")
    _assert_same(keypoints_cloud_to_detections2d(typestore.deserialize_cdr(raw, "sensor_msgs/msg/PointCloud2")), dets)


def test_keypoints_cloud_rejects_non_integer_track_ids(rosbags_types: RosbagsTypes) -> None:
    dets = _sample_detections()
    named = Detections2D(dets.stamp_ns, dets.frame_id, dets.pixels, dets.confidence, ("seven", ""))
    with pytest.raises(AdapterError, match="'seven' is not an integer"):
        detections2d_to_keypoints_cloud(named, rosbags_types)


# --------------------------------------------------------------------------- registry


def test_registry_names_and_types() -> None:
    assert {name: a.ros_type for name, a in INPUT_ADAPTERS.items()} == {
        "yolo": "yolo_msgs/msg/DetectionArray",
        "hri_skeleton2d": "hri_msgs/msg/Skeleton2D",
        "keypoints_cloud": "sensor_msgs/msg/PointCloud2",
    }
    assert get_input_adapter("hri_skeleton2d").needs_image_size
    assert get_input_adapter("hri_skeleton2d").per_body
    with pytest.raises(
        UnknownAdapterError, match="unknown input format 'openpose'; valid: hri_skeleton2d, keypoints_cloud, yolo"
    ):
        get_input_adapter("openpose")


def test_registry_common_signature() -> None:
    messages = {
        "yolo": _yolo_example(),
        "hri_skeleton2d": hri_skeleton(_hri_points()),
        "keypoints_cloud": cloud([(1.0, 2.0, 0.0, 0.5, 0, 0)]),
    }
    for name, adapter in INPUT_ADAPTERS.items():
        dets = adapter.convert(messages[name], camera="c", image_size=IMAGE, drop_outside=False, track_id="1")
        assert isinstance(dets, Detections2D) and dets.camera == "c" and dets.num_persons >= 1


def test_with_rows_gives_a_plain_record_of_the_same_image() -> None:
    dets = keypoints_cloud_to_detections2d(cloud([(5.0, 6.0, 0.0, 0.9, 4, 1), (7.0, 8.0, 0.0, 2.0, 5, 2)]), camera="c")
    assert dets.confidence_out_of_range == 1  # an adapter's record carries its counts
    kept = dets.with_rows(dets.pixels[1:], dets.confidence[1:], dets.track_ids[1:])
    assert type(kept) is Detections2D and not hasattr(kept, "confidence_out_of_range")  # counted once, upstream
    assert (kept.stamp_ns, kept.frame_id, kept.camera, kept.track_ids) == (dets.stamp_ns, dets.frame_id, "c", ("5",))
    assert kept.pixels[0, 2].tolist() == [7.0, 8.0] and kept.confidence[0, 2] == 1.0 and kept.num_persons == 1
