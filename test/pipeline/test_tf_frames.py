"""Camera and body frames for TF (ROS-free): the camera transforms invert the extrinsics, and a body frame
comes from the person's joints alone (the same in any world frame)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from msg_adapters import RosbagsTypes, make_typestore
from msg_adapters.tf import transforms_to_tf_message
from rumpl_ros.geometry import Camera, look_at_rotation
from rumpl_ros.node_settings import settings_from_values
from rumpl_ros.pipeline.tf_frames import body_frame_transform, body_frame_transforms, camera_frame_transforms
from rumpl_ros.types import Skeleton3D, SkeletonFrame

#: A standing person facing +x in a z-up world (COCO-17, metres): left is +y.
STANDING_M = np.array([
    [0.10, 0.00, 1.62], [0.08, 0.03, 1.66], [0.08, -0.03, 1.66], [0.02, 0.07, 1.64], [0.02, -0.07, 1.64],
    [0.00, 0.19, 1.42], [0.00, -0.19, 1.42], [0.02, 0.24, 1.14], [0.02, -0.24, 1.14], [0.08, 0.25, 0.88],
    [0.08, -0.25, 0.88], [0.00, 0.11, 0.95], [0.00, -0.11, 0.95], [0.03, 0.12, 0.52], [0.03, -0.12, 0.52],
    [0.00, 0.12, 0.09], [0.00, -0.12, 0.09],
])


def _skeleton(joints: np.ndarray, person_id: int = 4, valid: np.ndarray | None = None) -> Skeleton3D:
    valid = np.ones(17, dtype=bool) if valid is None else valid
    return Skeleton3D(np.where(valid[:, None], joints, np.nan), valid.astype(float), valid, person_id=person_id)


def test_camera_transforms_are_the_optical_frames_in_the_world() -> None:
    rng = np.random.default_rng(1)
    cams = {}
    for i in range(3):
        eye = rng.uniform(-4, 4, 3) + np.array([0.0, 0.0, 3.0])
        R = look_at_rotation(eye, np.array([0.0, 0.0, 1.0]))
        cams[f"cam{i}"] = Camera(f"cam{i}", np.eye(3), np.zeros(5), (640, 480), R=R, t=-R @ eye,
                                 frame_id=f"cam{i}_optical_frame" if i else "")
    transforms, problems = camera_frame_transforms(cams, "map", {"cam2": "ceiling_optical"})
    assert problems == []
    assert [t.child_frame for t in transforms] == ["cam0_optical_frame", "cam1_optical_frame", "ceiling_optical"]
    points = rng.uniform(-2, 2, (10, 3))
    for t in transforms:
        cam = cams[{"cam0_optical_frame": "cam0", "cam1_optical_frame": "cam1", "ceiling_optical": "cam2"}[
            t.child_frame]]
        assert t.parent_frame == "map"
        in_camera = (np.linalg.inv(t.matrix()) @ np.c_[points, np.ones(10)].T).T[:, :3]
        np.testing.assert_allclose(in_camera, points @ cam.R.T + cam.t, atol=1e-9)  # x_cam = R x + t


def test_camera_frames_used_twice_or_equal_to_the_world_are_left_out() -> None:
    cam = Camera("a", np.eye(3), np.zeros(5), (640, 480), R=np.eye(3), t=np.zeros(3), frame_id="shared")
    transforms, problems = camera_frame_transforms({"a": cam, "b": cam, "w": cam}, "world", {"w": "world"})
    assert [t.child_frame for t in transforms] == ["shared"]
    assert any("'b'" in p and "camera 'a'" in p for p in problems) and any("'w'" in p for p in problems)


def test_body_frame_of_a_standing_person() -> None:
    t = body_frame_transform(_skeleton(STANDING_M), "world", "body_4")
    m = t.matrix()
    np.testing.assert_allclose(m[:3, 3], (STANDING_M[11] + STANDING_M[12]) / 2)
    np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m[:3, :3]) == pytest.approx(1.0)
    x, y, z = m[:3, 0], m[:3, 1], m[:3, 2]
    assert z @ [0, 0, 1] > 0.99 and y @ [0, 1, 0] > 0.99 and x @ [1, 0, 0] > 0.97  # up, left, forward


@pytest.mark.parametrize("seed", range(4))
def test_body_frame_follows_the_body_in_any_world_frame(seed: int) -> None:
    """The same person in a rotated, shifted world: the same body frame, expressed in that world."""
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed).as_matrix()
    shift = rng.uniform(-5, 5, 3)
    base = body_frame_transform(_skeleton(STANDING_M), "world", "b").matrix()
    moved = body_frame_transform(_skeleton(STANDING_M @ rot.T + shift), "world", "b").matrix()
    world = np.eye(4)
    world[:3, :3], world[:3, 3] = rot, shift
    np.testing.assert_allclose(moved, world @ base, atol=1e-9)


def test_no_body_frame_without_hips_and_shoulders_or_a_track_id() -> None:
    valid = np.ones(17, dtype=bool)
    valid[12] = False
    assert body_frame_transform(_skeleton(STANDING_M, valid=valid), "world", "b") is None
    flat = STANDING_M.copy()
    flat[[5, 6], :] = flat[[11, 12], :]  # shoulders on the hips: no torso
    assert body_frame_transform(_skeleton(flat), "world", "b") is None
    frame = SkeletonFrame(7, "world", (_skeleton(STANDING_M, 2), _skeleton(STANDING_M, -1),
                                       _skeleton(STANDING_M, 3, valid)))
    transforms, missing = body_frame_transforms(frame, "person_")
    assert [t.child_frame for t in transforms] == ["person_2"] and missing == 1


def test_tf_message_holds_every_transform() -> None:
    shifted = STANDING_M + np.array([1.0, 0.0, 0.0])
    transforms, _ = body_frame_transforms(SkeletonFrame(0, "world", (_skeleton(STANDING_M, 1), _skeleton(shifted, 2))))
    msg = transforms_to_tf_message(transforms, 12_000_000_345, RosbagsTypes(make_typestore()))
    assert [m.child_frame_id for m in msg.transforms] == ["body_1", "body_2"]
    assert msg.transforms[1].header.frame_id == "world"
    assert (msg.transforms[1].header.stamp.sec, msg.transforms[1].header.stamp.nanosec) == (12, 345)
    assert msg.transforms[1].transform.translation.x == pytest.approx(1.0)


def test_tf_parameters(tmp_path: Path) -> None:
    calib = tmp_path / "rig.yaml"
    calib.write_text("x: 1\n")
    base = {"cameras": ["a"], "calibration_file": str(calib), "a.keypoints_topic": "/a/kp", "sync.min_views": 1}
    s = settings_from_values(base)
    assert s.publish_camera_tf and not s.publish_body_tf and s.body_frame_prefix == "body_"
    with pytest.raises(ValueError) as err:
        settings_from_values({**base, "tf.publish_bodies": True, "tf.body_frame_prefix": "/bad prefix"})
    assert "tf.publish_bodies needs tracking.enabled" in str(err.value)
    assert "tf.body_frame_prefix" in str(err.value)
    s = settings_from_values({**base, "tf.publish_bodies": True, "tracking.enabled": True,
                              "tf.body_frame_prefix": "human_", "tf.publish_cameras": False})
    assert s.publish_body_tf and not s.publish_camera_tf and s.body_frame_prefix == "human_"
