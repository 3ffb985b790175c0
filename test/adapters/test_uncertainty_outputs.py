"""Per-joint uncertainty in the outputs: cloud fields (and back), marker sizes, the yolo box."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from adapter_helpers import STAMP_NS, skeleton

from msg_adapters import (
    POINT_DTYPE,
    UNCERTAINTY_POINT_DTYPE,
    AdapterError,
    RclpyTypes,
    RosbagsTypes,
    pointcloud2_to_skeleton_frame,
    read_skeleton_points,
    skeleton_frame_to_markers,
    skeleton_frame_to_pointcloud2,
    skeleton_frame_to_yolo3d,
)
from rumpl_ros.skeleton import NUM_JOINTS
from rumpl_ros.types import Skeleton3D, SkeletonFrame

SPHERE = 2
COV_FIELDS = ("cov_xx", "cov_yy", "cov_zz", "cov_xy", "cov_xz", "cov_yz")


def _covariances(seed: int) -> np.ndarray:
    """(17, 3, 3) anisotropic covariances, sigmas 1-8 cm, random orientations."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(NUM_JOINTS, 3, 3)))
    sig = rng.uniform(0.01, 0.08, (NUM_JOINTS, 3))
    return np.einsum("nij,nj,nkj->nik", q, sig**2, q)


def _with_cov(base: Skeleton3D, cov: np.ndarray) -> Skeleton3D:
    return Skeleton3D(base.joints_world_m, base.confidence, base.valid, base.person_id, covariance_world_m2=cov)


def _frame() -> SkeletonFrame:
    """Tracked person 4 with a covariance (joint 3 invalid, joint 5 with an unusable one), an untracked
    person without a covariance."""
    cov = _covariances(0)
    cov[3] = np.nan  # not valid: NaN, as the lifter gives it
    cov[5] = np.diag([1e-4, -1e-3, 1e-4])  # not positive semi-definite: unknown
    return SkeletonFrame(STAMP_NS, "world", (_with_cov(skeleton(1, person_id=4, invalid=(3,)), cov), skeleton(2)))


def _points(msg: Any) -> np.ndarray:
    return np.frombuffer(bytes(msg.data), dtype=UNCERTAINTY_POINT_DTYPE, count=msg.width)


def test_cloud_fields_hand_checked(rosbags_types: RosbagsTypes) -> None:
    frame = _frame()
    msg = skeleton_frame_to_pointcloud2(frame, rosbags_types)
    assert (msg.point_step, msg.row_step, msg.width) == (52, 52 * 33, 33) and msg.is_dense
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields][6:] == [
        ("sigma_m", 24, 7, 1), ("cov_xx", 28, 7, 1), ("cov_yy", 32, 7, 1), ("cov_zz", 36, 7, 1),
        ("cov_xy", 40, 7, 1), ("cov_xz", 44, 7, 1), ("cov_yz", 48, 7, 1),
    ]  # fmt: skip
    pts = _points(msg)
    assert all(np.isfinite(pts[name]).all() for name in pts.dtype.names if name not in ("person", "joint"))
    cov = frame.skeletons[0].covariance_world_m2
    first = pts[pts["person"] == 4]
    assert first["joint"].tolist() == [j for j in range(NUM_JOINTS) if j != 3]
    for p in first:
        j = int(p["joint"])
        if j == 5:  # the unusable covariance is written as unknown
            assert p["sigma_m"] == 0 and all(p[n] == 0 for n in COV_FIELDS)
            continue
        assert p["sigma_m"] == pytest.approx(np.sqrt(np.linalg.eigvalsh(cov[j]).max()), rel=1e-5)
        upper = [cov[j][0, 0], cov[j][1, 1], cov[j][2, 2], cov[j][0, 1], cov[j][0, 2], cov[j][1, 2]]
        np.testing.assert_allclose([p[n] for n in COV_FIELDS], upper, rtol=1e-5, atol=1e-10)
    untracked = pts[pts["person"] == -1]
    assert untracked.size == NUM_JOINTS and not untracked["sigma_m"].any()  # no covariance: 0 = unknown
    assert all(not untracked[n].any() for n in COV_FIELDS)


def test_cloud_without_covariance_keeps_the_plain_layout(rosbags_types: RosbagsTypes) -> None:
    msg = skeleton_frame_to_pointcloud2(SkeletonFrame(STAMP_NS, "world", (skeleton(1),)), rosbags_types)
    assert msg.point_step == 24 and [f.name for f in msg.fields] == list(POINT_DTYPE.names)
    assert read_skeleton_points(msg).covariance is None
    back = pointcloud2_to_skeleton_frame(msg)
    assert back.skeletons[0].covariance_world_m2 is None


def _assert_covariance_round_trip(frame: SkeletonFrame, back: SkeletonFrame) -> None:
    cov = frame.skeletons[0].covariance_world_m2
    got = back.skeletons[0].covariance_world_m2
    assert got is not None and got.shape == (NUM_JOINTS, 3, 3)
    known = np.ones(NUM_JOINTS, bool)
    known[[3, 5]] = False
    assert np.isnan(got[~known]).all()
    np.testing.assert_allclose(got[known], cov[known], rtol=1e-5, atol=1e-10)
    assert np.array_equal(got, np.swapaxes(got, -1, -2), equal_nan=True)
    assert back.skeletons[1].covariance_world_m2 is None  # the person without one stays without


def test_cloud_round_trip_rosbags(typestore: Any, rosbags_types: RosbagsTypes) -> None:
    frame = _frame()
    raw = typestore.serialize_cdr(skeleton_frame_to_pointcloud2(frame, rosbags_types), "sensor_msgs/msg/PointCloud2")
    back = pointcloud2_to_skeleton_frame(typestore.deserialize_cdr(raw, "sensor_msgs/msg/PointCloud2"))
    _assert_covariance_round_trip(frame, back)


def test_cloud_round_trip_rclpy(rclpy_types: RclpyTypes) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    frame = _frame()
    msg = deserialize_message(serialize_message(skeleton_frame_to_pointcloud2(frame, rclpy_types)), PointCloud2)
    _assert_covariance_round_trip(frame, pointcloud2_to_skeleton_frame(msg))


def test_cloud_never_nan_with_broken_covariances(rosbags_types: RosbagsTypes) -> None:
    cov = _covariances(1)
    cov[0] = np.inf
    cov[1] = 1e40  # overflows float32
    cov[2] = 0.0  # zero: no information, unknown
    cov[4] = np.nan  # a valid joint without a covariance
    frame = SkeletonFrame(STAMP_NS, "world", (_with_cov(skeleton(1), cov),))
    pts = _points(skeleton_frame_to_pointcloud2(frame, rosbags_types))
    assert all(np.isfinite(pts[name]).all() for name in ("sigma_m", *COV_FIELDS))
    assert (pts["sigma_m"][[0, 1, 2, 4]] == 0).all() and (pts["sigma_m"][[3, 5, 6]] > 0).all()
    back = pointcloud2_to_skeleton_frame(skeleton_frame_to_pointcloud2(frame, rosbags_types))
    assert np.isnan(back.skeletons[0].covariance_world_m2[[0, 1, 2, 4]]).all()
    with pytest.raises(AdapterError, match="covariance_world_m2"):
        skeleton_frame_to_pointcloud2(
            SkeletonFrame(STAMP_NS, "world", (_with_cov(skeleton(1), np.zeros((17, 3))),)), rosbags_types)


def test_reader_takes_foreign_layouts_with_the_fields(rosbags_types: RosbagsTypes) -> None:
    """A writer that puts the covariance fields elsewhere (float64, padded) is read by name."""
    frame = _frame()
    msg = skeleton_frame_to_pointcloud2(frame, rosbags_types)
    pts = _points(msg)
    names = [*POINT_DTYPE.names, *COV_FIELDS]
    wide = np.dtype({"names": names, "formats": ["<f4"] * 4 + ["<i4"] * 2 + ["<f8"] * 6,
                     "offsets": [0, 4, 8, 12, 16, 20, 32, 40, 48, 56, 64, 72], "itemsize": 88})
    out = np.zeros(pts.size, dtype=wide)
    for n in names:
        out[n] = pts[n]
    fields = [rosbags_types.new("sensor_msgs/msg/PointField", name=n, offset=wide.fields[n][1],
                                datatype=8 if wide.fields[n][0] == np.float64 else
                                (5 if n in ("person", "joint") else 7), count=1) for n in names]
    foreign = rosbags_types.new("sensor_msgs/msg/PointCloud2", header=msg.header, height=1, width=pts.size,
                                fields=fields, is_bigendian=False, point_step=88, row_step=88 * pts.size,
                                data=rosbags_types.uint8_array(out.tobytes()), is_dense=True)
    _assert_covariance_round_trip(frame, pointcloud2_to_skeleton_frame(foreign))


def test_markers_sized_by_sigma(rosbags_types: RosbagsTypes) -> None:
    frame = _frame()
    plain = skeleton_frame_to_markers(frame, rosbags_types)
    assert not [m for m in plain.markers if m.type == SPHERE]  # off by default
    msg = skeleton_frame_to_markers(frame, rosbags_types, size_by_sigma=2.0, joint_diameter_m=0.02)
    spheres = [m for m in msg.markers if m.type == SPHERE]
    known = [j for j in range(NUM_JOINTS) if j not in (3, 5)]
    assert [(m.ns, m.id) for m in spheres] == [("rumpl/joint_sigma", 17 * 4 + j) for j in known]
    cov = frame.skeletons[0].covariance_world_m2
    for m, j in zip(spheres, known, strict=True):
        sigma = np.sqrt(np.linalg.eigvalsh(cov[j]).max())
        assert m.scale.x == m.scale.y == m.scale.z == pytest.approx(max(4.0 * sigma, 0.02))
        assert (m.pose.position.x, m.pose.position.y, m.pose.position.z) == pytest.approx(
            tuple(frame.skeletons[0].joints_world_m[j]))
        assert 0 < m.color.a < 1 and not m.points
    assert len(msg.markers) == len(plain.markers) + len(known)  # the bones and joint lists are unchanged
    with pytest.raises(AdapterError, match="size_by_sigma"):
        skeleton_frame_to_markers(frame, rosbags_types, size_by_sigma=-1.0)


def test_yolo_box_holds_each_joints_sigma(typestore: Any, rosbags_types: RosbagsTypes) -> None:
    frame = _frame()
    sk = frame.skeletons[0]
    box = skeleton_frame_to_yolo3d(frame, rosbags_types).detections[0].bbox3d
    plain = skeleton_frame_to_yolo3d(frame, rosbags_types, box_sigmas=0.0).detections[0].bbox3d
    ok = sk.valid
    lo, hi = sk.joints_world_m[ok].min(axis=0), sk.joints_world_m[ok].max(axis=0)
    assert (plain.size.x, plain.size.y, plain.size.z) == pytest.approx(tuple(hi - lo))
    known = ok.copy()
    known[5] = False
    reach = 2.0 * np.sqrt(np.diagonal(sk.covariance_world_m2[known], axis1=-2, axis2=-1))
    lo2 = np.minimum(lo, (sk.joints_world_m[known] - reach).min(axis=0))
    hi2 = np.maximum(hi, (sk.joints_world_m[known] + reach).max(axis=0))
    assert (box.size.x, box.size.y, box.size.z) == pytest.approx(tuple(hi2 - lo2))
    centre = box.center.position
    assert (centre.x, centre.y, centre.z) == pytest.approx(tuple((lo2 + hi2) / 2))
    assert box.size.z > plain.size.z
    # the person without a covariance keeps the joints' box
    other = skeleton_frame_to_yolo3d(frame, rosbags_types).detections[1].bbox3d
    j2 = frame.skeletons[1].joints_world_m
    assert other.size.z == pytest.approx(np.ptp(j2[:, 2]))
    typestore.serialize_cdr(skeleton_frame_to_yolo3d(frame, rosbags_types), "yolo_msgs/msg/DetectionArray")
