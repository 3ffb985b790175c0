"""Output adapters: skeleton cloud, RViz markers, yolo keypoints3d; rclpy and rosbags messages."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from adapter_helpers import STAMP_NS, skeleton

from msg_adapters import (
    DEFAULT_MARKER_LIFETIME_NS,
    OUTPUT_ADAPTERS,
    POINT_DTYPE,
    AdapterError,
    MessageTypeUnavailableError,
    RclpyTypes,
    RosbagsTypes,
    UnknownAdapterError,
    delete_all_markers,
    get_output_adapter,
    person_color,
    pointcloud2_to_skeleton_frame,
    skeleton_frame_to_markers,
    skeleton_frame_to_pointcloud2,
    skeleton_frame_to_yolo3d,
    yolo3d_to_skeleton_frame,
)
from rumpl_ros.skeleton import COCO17_BONES, NUM_JOINTS
from rumpl_ros.types import Skeleton3D, SkeletonFrame

LINE_LIST, SPHERE_LIST, DELETEALL = 5, 7, 3


def _frame() -> SkeletonFrame:
    return SkeletonFrame(
        STAMP_NS,
        "world",
        (skeleton(1, person_id=4, invalid=(3,)), skeleton(2), skeleton(3, person_id=12, invalid=tuple(range(1, 17)))),
        ("cam0", "cam1"),
    )


def _assert_same_frame(a: SkeletonFrame, b: SkeletonFrame) -> None:
    assert (a.stamp_ns, a.frame_id) == (b.stamp_ns, b.frame_id)
    assert [s.person_id for s in a.skeletons] == [s.person_id for s in b.skeletons]
    for sa, sb in zip(a.skeletons, b.skeletons, strict=True):
        np.testing.assert_array_equal(sa.valid, sb.valid)
        np.testing.assert_allclose(sa.joints_world_m, sb.joints_world_m, atol=1e-6, equal_nan=True)
        np.testing.assert_allclose(sa.confidence, sb.confidence, atol=1e-6)


# --------------------------------------------------------------------------- skeleton cloud


def test_cloud_layout_hand_checked(rosbags_types: RosbagsTypes) -> None:
    joints = np.full((NUM_JOINTS, 3), np.nan)
    joints[0] = [1.0, 2.0, 1.5]
    joints[16] = [1.25, 2.0, 0.05]
    valid = ~np.isnan(joints[:, 0])
    conf = np.where(valid, 0.5, 0.0)
    untracked = Skeleton3D(joints + 1.0, conf, valid, -1)
    frame = SkeletonFrame(STAMP_NS, "world", (Skeleton3D(joints, conf, valid, 4), untracked, untracked))
    msg = skeleton_frame_to_pointcloud2(frame, rosbags_types)

    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 6, 24, 144)
    assert not msg.is_bigendian and msg.is_dense
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ("x", 0, 7, 1),
        ("y", 4, 7, 1),
        ("z", 8, 7, 1),
        ("confidence", 12, 7, 1),
        ("person", 16, 5, 1),
        ("joint", 20, 5, 1),
    ]
    assert msg.header.frame_id == "world"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(STAMP_NS, 10**9)
    points = np.frombuffer(msg.data.tobytes(), dtype=POINT_DTYPE)
    assert points["person"].tolist() == [4, 4, -1, -1, -2, -2]  # untracked people numbered -1, -2
    assert points["joint"].tolist() == [0, 16, 0, 16, 0, 16]
    assert points[1]["x"] == pytest.approx(1.25) and points[1]["z"] == pytest.approx(0.05)

    back = pointcloud2_to_skeleton_frame(msg)
    assert [s.person_id for s in back.skeletons] == [4, -1, -1]
    _assert_same_frame(back, frame)


def test_cloud_round_trip_rclpy(rclpy_types: RclpyTypes) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    frame = _frame()
    msg = skeleton_frame_to_pointcloud2(frame, rclpy_types)
    assert isinstance(msg, PointCloud2) and msg.width == 16 + 17 + 1
    back = pointcloud2_to_skeleton_frame(
        deserialize_message(serialize_message(msg), PointCloud2), cameras=frame.cameras
    )
    _assert_same_frame(back, frame)
    assert back.cameras == ("cam0", "cam1")


def test_cloud_round_trip_rosbags(typestore: Any, rosbags_types: RosbagsTypes) -> None:
    frame = _frame()
    raw = typestore.serialize_cdr(skeleton_frame_to_pointcloud2(frame, rosbags_types), "sensor_msgs/msg/PointCloud2")
    _assert_same_frame(
        pointcloud2_to_skeleton_frame(typestore.deserialize_cdr(raw, "sensor_msgs/msg/PointCloud2")), frame
    )


def test_cloud_leaves_out_non_finite_and_rejects_duplicate_ids(rosbags_types: RosbagsTypes) -> None:
    bad = skeleton(5, person_id=1)
    joints = bad.joints_world_m.copy()
    joints[2] = [np.nan, 0.0, 0.0]  # flagged valid but NaN
    joints[3] = [1e39, 0.0, 0.0]  # finite in float64, inf in float32
    msg = skeleton_frame_to_pointcloud2(
        SkeletonFrame(0, "world", (Skeleton3D(joints, bad.confidence, bad.valid, 1),)), rosbags_types
    )
    points = np.frombuffer(msg.data.tobytes(), dtype=POINT_DTYPE)
    assert 2 not in points["joint"] and 3 not in points["joint"] and msg.width == 15
    assert all(np.isfinite(points[f]).all() for f in ("x", "y", "z", "confidence"))
    with pytest.raises(AdapterError, match="person_id 1 appears for more than one person"):
        skeleton_frame_to_pointcloud2(SkeletonFrame(0, "world", (skeleton(1, 1), skeleton(2, 1))), rosbags_types)
    with pytest.raises(AdapterError, match=r"expected joints_world_m \(17, 3\)"):
        skeleton_frame_to_pointcloud2(
            SkeletonFrame(0, "world", (Skeleton3D(np.zeros((16, 3)), np.ones(16), np.ones(16, bool)),)), rosbags_types
        )


def test_cloud_empty_frame(rosbags_types: RosbagsTypes) -> None:
    msg = skeleton_frame_to_pointcloud2(SkeletonFrame(STAMP_NS, "world"), rosbags_types)
    assert msg.width == 0 and msg.data.size == 0
    assert pointcloud2_to_skeleton_frame(msg).skeletons == ()


# --------------------------------------------------------------------------- markers


def _check_marker_sanity(markers: list[Any]) -> None:
    for m in markers:
        pts = np.array([[p.x, p.y, p.z] for p in m.points]).reshape(-1, 3)
        assert np.all(np.isfinite(pts))
        assert len(m.colors) in (0, len(m.points))
        assert m.color.a > 0
        assert m.pose.orientation.w == 1.0
        if m.type == LINE_LIST:
            assert len(m.points) % 2 == 0


def test_markers_hand_checked(rosbags_types: RosbagsTypes) -> None:
    frame = _frame()
    msg = skeleton_frame_to_markers(frame, rosbags_types)
    keys = [(m.ns, m.id, m.type) for m in msg.markers]
    # person 12 has only the nose: joints but no bones.
    assert keys == [
        ("rumpl/bones", 4, LINE_LIST),
        ("rumpl/joints", 4, SPHERE_LIST),
        ("rumpl/untracked_bones", 0, LINE_LIST),
        ("rumpl/untracked_joints", 0, SPHERE_LIST),
        ("rumpl/joints", 12, SPHERE_LIST),
    ]
    bones = msg.markers[0]
    n_bones = sum(1 for a, b in COCO17_BONES if 3 not in (a, b))
    assert len(bones.points) == 2 * n_bones and len(msg.markers[1].points) == 16
    assert msg.markers[2].points and len(msg.markers[2].points) == 2 * len(COCO17_BONES)
    first = frame.skeletons[0]
    a, b = COCO17_BONES[0]
    assert [bones.points[0].x, bones.points[1].x] == pytest.approx(
        [first.joints_world_m[a, 0], first.joints_world_m[b, 0]]
    )
    lifetime = DEFAULT_MARKER_LIFETIME_NS
    assert all((m.lifetime.sec, m.lifetime.nanosec) == divmod(lifetime, 10**9) for m in msg.markers)
    assert all(m.header.frame_id == "world" for m in msg.markers)
    assert (bones.color.r, bones.color.g, bones.color.b) == pytest.approx(person_color(4))
    assert bones.scale.x == pytest.approx(0.03)
    _check_marker_sanity(msg.markers)


def test_markers_stable_per_track_and_delete_all(rosbags_types: RosbagsTypes) -> None:
    a = skeleton_frame_to_markers(SkeletonFrame(1, "world", (skeleton(1, 8), skeleton(2, 3))), rosbags_types)
    b = skeleton_frame_to_markers(SkeletonFrame(2, "world", (skeleton(7, 3), skeleton(9, 8))), rosbags_types)
    ident = {(m.ns, m.id): (m.color.r, m.color.g, m.color.b) for m in a.markers}
    assert ident == {(m.ns, m.id): (m.color.r, m.color.g, m.color.b) for m in b.markers}
    assert person_color(3) != person_color(8)

    c = skeleton_frame_to_markers(_frame(), rosbags_types, delete_all=True, lifetime_ns=0, ns="x")
    assert c.markers[0].action == DELETEALL and c.markers[1].ns == "x/bones"
    assert (c.markers[1].lifetime.sec, c.markers[1].lifetime.nanosec) == (0, 0)
    only = delete_all_markers(rosbags_types, frame_id="world", stamp_ns=5)
    assert [m.action for m in only.markers] == [DELETEALL]


@pytest.mark.parametrize(
    ("option", "value", "match"),
    [
        ("lifetime_ns", -1, r"lifetime_ns: -1 is outside"),
        ("bone_width_m", 0.0, "positive finite"),
        ("joint_diameter_m", float("nan"), "positive finite"),
        ("alpha", 1.5, r"alpha: expected a value in \(0, 1\]"),
    ],
)
def test_markers_option_errors(rosbags_types: RosbagsTypes, option: str, value: Any, match: str) -> None:
    with pytest.raises(AdapterError, match=match):
        skeleton_frame_to_markers(_frame(), rosbags_types, **{option: value})


def test_markers_serialize_rclpy_and_rosbags(
    typestore: Any, rosbags_types: RosbagsTypes, rclpy_types: RclpyTypes
) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    msg = skeleton_frame_to_markers(_frame(), rclpy_types, delete_all=True)
    back = deserialize_message(serialize_message(msg), MarkerArray)
    assert [(m.ns, m.id, len(m.points)) for m in back.markers] == [(m.ns, m.id, len(m.points)) for m in msg.markers]
    _check_marker_sanity(back.markers)

    bag_msg = skeleton_frame_to_markers(_frame(), rosbags_types, delete_all=True)
    raw = typestore.serialize_cdr(bag_msg, "visualization_msgs/msg/MarkerArray")
    assert deserialize_message(bytes(raw), MarkerArray) == back  # both factories build the same message


# --------------------------------------------------------------------------- yolo keypoints3d


def test_yolo3d_rosbags_round_trip(typestore: Any, rosbags_types: RosbagsTypes) -> None:
    frame = _frame()
    msg = skeleton_frame_to_yolo3d(frame, rosbags_types)
    first = msg.detections[0]
    assert (first.class_id, first.class_name, first.id) == (0, "person", "4")
    assert first.keypoints3d.frame_id == "world" and first.bbox3d.frame_id == "world"
    assert [kp.id for kp in first.keypoints3d.data] == [j + 1 for j in range(NUM_JOINTS) if j != 3]
    assert first.keypoints3d.data[0].score == pytest.approx(frame.skeletons[0].confidence[0])
    assert msg.detections[1].id == ""
    valid = frame.skeletons[0].joints_world_m[frame.skeletons[0].valid]
    assert first.bbox3d.size.z == pytest.approx(np.ptp(valid[:, 2]))
    raw = typestore.serialize_cdr(msg, "yolo_msgs/msg/DetectionArray")
    _assert_same_frame(yolo3d_to_skeleton_frame(typestore.deserialize_cdr(raw, "yolo_msgs/msg/DetectionArray")), frame)


def test_yolo3d_needs_yolo_msgs() -> None:
    factory = RclpyTypes()
    if factory.has("yolo_msgs/msg/DetectionArray"):
        pytest.skip("yolo_msgs is importable in this process")
    with pytest.raises(MessageTypeUnavailableError, match="yolo_msgs"):
        skeleton_frame_to_yolo3d(_frame(), factory)


def test_output_registry() -> None:
    assert {n: a.ros_type for n, a in OUTPUT_ADAPTERS.items()} == {
        "skeleton_cloud": "sensor_msgs/msg/PointCloud2",
        "markers": "visualization_msgs/msg/MarkerArray",
        "yolo3d": "yolo_msgs/msg/DetectionArray",
    }
    with pytest.raises(UnknownAdapterError, match="valid: markers, skeleton_cloud, yolo3d"):
        get_output_adapter("rviz")
