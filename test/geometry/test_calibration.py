"""Calibration builders and loaders."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from rumpl_ros.geometry import (
    CalibrationError,
    Camera,
    CameraError,
    GeometryError,
    camera_from_camera_info,
    load_calibration_toml,
    load_cameras,
    load_cameras_yaml,
    look_at_rotation,
    pose_from_tf,
    project_points_world,
    quaternion_xyzw_to_rotation,
    rotation_to_quaternion_xyzw,
    save_cameras_yaml,
)

TOML_TEMPLATE = """
[cam_a]
name = "left"
size = [ 640.0, 480.0]
matrix = [ [ 500.0, 0.0, 320.0], [ 0.0, 510.0, 240.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.1, 0.01, 0.001, -0.002]
rotation = [ 0.1, -0.2, 0.3]
translation = [ 0.5, -0.25, 3.0]
fisheye = false

[cam_b]
size = [ 1920, 1080]
matrix = [ [ 900.0, 0.0, 960.0], [ 0.0, 900.0, 540.0], [ 0.0, 0.0, 1.0]]
distortions = [ 0.05, -0.01, 0.002, 0.001]
rotation = [ 1.0, 0.0, 0.0]
translation = [ 0.0, 0.0, 2.0]
fisheye = true

[metadata]
adjusted = false
error = 0.0
"""


def test_toml_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "calib.toml"
    path.write_text(TOML_TEMPLATE)
    cams = load_calibration_toml(path)
    assert list(cams) == ["left", "cam_b"]
    left, fish = cams["left"], cams["cam_b"]
    assert left.image_size == (640, 480)
    np.testing.assert_allclose(left.K, [[500, 0, 320], [0, 510, 240], [0, 0, 1]])
    np.testing.assert_allclose(left.D, [-0.1, 0.01, 0.001, -0.002, 0.0])
    assert left.distortion_model == "plumb_bob"
    np.testing.assert_allclose(left.R, cv2.Rodrigues(np.array([0.1, -0.2, 0.3]))[0])
    np.testing.assert_allclose(left.t, [0.5, -0.25, 3.0])
    assert fish.distortion_model == "equidistant"
    assert fish.image_size == (1920, 1080)
    np.testing.assert_allclose(fish.D, [0.05, -0.01, 0.002, 0.001])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[cam\nsize = 3", "not valid TOML"),
        ("[c]\nmatrix = [[1,0,0],[0,1,0],[0,0,1]]\nrotation=[0,0,0]\ntranslation=[0,0,0]", "missing field 'size'"),
        ("[metadata]\nerror = 0.0\n", "no camera tables"),
        (TOML_TEMPLATE.replace("[ 500.0, 0.0, 320.0]", "[ 0.0, 0.0, 320.0]"), "'left'.*'K'"),
        (TOML_TEMPLATE.replace("rotation = [ 0.1, -0.2, 0.3]", "rotation = [ 0.1, -0.2]"), "'left'.*'rotation'"),
        (TOML_TEMPLATE.replace("size = [ 640.0, 480.0]", "size = [ 0.0, 480.0]"), "'left'.*'image_size'"),
    ],
)
def test_toml_bad_file_names_file(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=match) as info:
        load_calibration_toml(path)
    assert str(path) in str(info.value)


def test_toml_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(CalibrationError, match=r"nope\.toml"):
        load_calibration_toml(path)


# --------------------------------------------------------------------------- ROS builders


def _info(**overrides: object) -> SimpleNamespace:
    fields = {
        "header": SimpleNamespace(frame_id="cam0_optical"),
        "width": 640,
        "height": 480,
        "distortion_model": "plumb_bob",
        "d": [0.1, -0.02, 0.001, 0.0, 0.0],
        "k": [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [500.0, 0.0, 320.0, 0.0, 0.0, 500.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
    fields.update(overrides)
    return SimpleNamespace(**fields)


def test_camera_from_camera_info() -> None:
    R = look_at_rotation(np.array([2.0, 1.0, 1.5]), np.zeros(3))
    cam = camera_from_camera_info(_info(), R, np.array([0.1, 0.2, 3.0]))
    assert cam.name == "cam0_optical" and cam.frame_id == "cam0_optical"
    assert cam.image_size == (640, 480)
    np.testing.assert_allclose(cam.K[0], [500.0, 0.0, 320.0])
    np.testing.assert_allclose(cam.D, [0.1, -0.02, 0.001, 0.0, 0.0])
    fish = camera_from_camera_info(_info(distortion_model="equidistant", d=[0.1, 0, 0, 0]), R, np.zeros(3), "fish")
    assert fish.name == "fish" and fish.distortion_model == "equidistant"


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"k": [0.0] * 9}, "k"),
        ({"k": [500.0, 0, 320, 0, np.nan, 240, 0, 0, 1]}, "k"),
        ({"d": [0.1, 0.2]}, "d"),
        ({"distortion_model": "rational_polynomial"}, "d"),
        ({"distortion_model": "kannala"}, "distortion_model"),
        ({"width": 0}, "width/height"),
        ({"p": [np.inf] * 12}, "p"),
    ],
)
def test_camera_from_camera_info_errors(overrides: dict, field: str) -> None:
    with pytest.raises(CameraError, match=rf"camera 'cam0_optical': field '{field}'") as info:
        camera_from_camera_info(_info(**overrides), np.eye(3), np.zeros(3))
    assert info.value.field == field and info.value.camera == "cam0_optical"


def test_camera_from_camera_info_bad_pose() -> None:
    with pytest.raises(CameraError, match=r"'side'.*'R'.*orthonormal"):
        camera_from_camera_info(_info(), np.eye(3) * 1.1, np.zeros(3), name="side")


def test_pose_from_tf_inverts_the_optical_frame_pose() -> None:
    eye, target = np.array([3.0, -1.0, 2.0]), np.array([0.0, 0.5, 1.0])
    R_expected = look_at_rotation(eye, target, 0.3)
    q = rotation_to_quaternion_xyzw(R_expected.T)  # the TF rotation is camera-to-world
    R, t = pose_from_tf(eye, q * 2.0)  # not normalised on purpose
    np.testing.assert_allclose(R, R_expected, atol=1e-12)
    np.testing.assert_allclose(-R.T @ t, eye, atol=1e-12)  # camera centre
    # The optical axis (0, 0, 1) in the camera points at the target.
    z_world = R.T @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(z_world, (target - eye) / np.linalg.norm(target - eye), atol=1e-12)


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[3] >= 0 else -q
        np.testing.assert_allclose(rotation_to_quaternion_xyzw(quaternion_xyzw_to_rotation(q)), q, atol=1e-12)
    with pytest.raises(GeometryError, match="zero quaternion"):
        pose_from_tf([0, 0, 0], [0, 0, 0, 0])


# --------------------------------------------------------------------------- native YAML and OpenCV


def _rig() -> list[Camera]:
    return [
        Camera(
            "front",
            K=[[900, 0, 640], [0, 905, 360], [0, 0, 1]],
            D=[-0.1, 0.03, 0.001, -0.001, 0.002],
            image_size=(1280, 720),
            R=look_at_rotation(np.array([3.0, 0, 2]), np.array([0, 0, 1.0])),
            t=[0.0, 0.3, 3.1],
            frame_id="front_optical",
        ),
        Camera(
            "wide",
            K=[[600, 0.5, 500], [0, 600, 400], [0, 0, 1]],
            D=[0.1, -0.05, 0, 0, 0, 0.4, -0.02, 0],
            distortion_model="rational_polynomial",
            image_size=(1000, 800),
        ),
        Camera(
            "fish",
            K=[[300, 0, 512], [0, 300, 512], [0, 0, 1]],
            D=[0.02, -0.01, 0.001, 0],
            image_size=(1024, 1024),
            distortion_model="equidistant",
        ),
    ]


def _assert_same(a: Camera, b: Camera) -> None:
    assert (a.name, a.image_size, a.distortion_model) == (b.name, b.image_size, b.distortion_model)
    for attr in ("K", "D", "R", "t"):
        np.testing.assert_allclose(getattr(a, attr), getattr(b, attr), atol=1e-12, err_msg=attr)


def test_native_yaml_round_trip(tmp_path: Path) -> None:
    rig = _rig()
    path = tmp_path / "rig.yaml"
    save_cameras_yaml(rig, path)
    loaded = load_cameras(path)
    assert list(loaded) == [c.name for c in rig]
    for cam in rig:
        _assert_same(loaded[cam.name], cam)
    assert loaded["front"].frame_id == "front_optical"


def test_example_config_loads() -> None:
    path = Path(__file__).resolve().parents[2] / "config" / "cameras.example.yaml"
    cams = load_cameras_yaml(path)
    assert len(cams) == 3
    for cam in cams.values():  # every example camera looks at the capture volume
        px, depth = project_points_world(cam, np.array([0.0, 0.0, 1.0]))
        assert depth > 0 and 0 <= px[0] < cam.image_size[0] and 0 <= px[1] < cam.image_size[1]
    np.testing.assert_allclose(cams["cam_front"].centre_world, [3.0, 0.0, 2.0], atol=1e-5)
    np.testing.assert_allclose(cams["cam_left"].centre_world, [-1.5, 2.6, 2.2], atol=1e-5)


NATIVE_ONE = """
format: rumpl_cameras
version: 1
cameras:
  c1:
    image_size: [640, 480]
    K: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]
    D: [0.1, 0, 0, 0, 0]
    pose:
      look_at: {eye: [2, 0, 1], target: [0, 0, 1]}
"""


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("cameras: [1, 2\n", "not valid YAML"),
        ("just: text\n", "'cameras' mapping"),
        (NATIVE_ONE.replace("version: 1", "version: 7"), "'version'"),
        (NATIVE_ONE.replace("    image_size: [640, 480]\n", ""), "'c1'.*missing field 'image_size'"),
        (NATIVE_ONE.replace("[0.1, 0, 0, 0, 0]", "[0.1, 0]"), "'c1'.*'D'"),
        (NATIVE_ONE.replace("[0, 500, 240]", "[0, .nan, 240]"), "'c1'.*'K'.*non-finite"),
        (
            NATIVE_ONE.replace(
                "look_at: {eye: [2, 0, 1], target: [0, 0, 1]}",
                "world_to_camera: {R: [1, 0, 0, 0, 2, 0, 0, 0, 1], t: [0, 0, 0]}",
            ),
            "'c1'.*'R'.*orthonormal",
        ),
        (NATIVE_ONE.replace("look_at", "spherical"), "'c1'.*unknown kind 'spherical'"),
        (NATIVE_ONE.replace("target: [0, 0, 1]", "target: [2, 0, 1]"), "'c1'.*'pose.look_at'"),
        (NATIVE_ONE.replace("eye: [2, 0, 1], ", ""), "'c1'.*'pose.look_at.eye'"),
    ],
)
def test_native_yaml_errors_name_file(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=match) as info:
        load_cameras_yaml(path)
    assert str(path) in str(info.value)


def test_opencv_filestorage_round_trip(tmp_path: Path) -> None:
    cam = _rig()[0]
    path = tmp_path / "front.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_name", "front")
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("camera_matrix", cam.K)
    fs.write("distortion_coefficients", cam.D.reshape(1, -1))
    fs.write("rvec", cv2.Rodrigues(cam.R)[0])
    fs.write("tvec", cam.t.reshape(3, 1))
    fs.release()
    _assert_same(load_cameras(path)["front"], cam)
    xml = tmp_path / "front.xml"
    fs = cv2.FileStorage(str(xml), cv2.FILE_STORAGE_WRITE)
    for key, value in (("image_width", 1280), ("image_height", 720), ("camera_matrix", cam.K), ("R", cam.R)):
        fs.write(key, value)
    fs.write("distortion_coefficients", cam.D)
    fs.write("T", cam.t)
    fs.release()
    _assert_same(load_cameras(xml)["front"], cam.__class__(**{**cam.__dict__, "frame_id": ""}))


def test_ros_camera_info_yaml(tmp_path: Path) -> None:
    path = tmp_path / "narrow.yaml"
    path.write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 501, 240, 0, 0, 1]\n"
        "distortion_model: rational_polynomial\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 8\n  data: [0.1, 0.01, 0, 0, 0, 0.2, 0, 0]\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
    )
    cam = load_cameras(path)["narrow_stereo"]
    assert cam.distortion_model == "rational_polynomial" and cam.image_size == (640, 480)
    np.testing.assert_allclose(cam.K[1, 1], 501.0)
    np.testing.assert_allclose(cam.R, np.eye(3))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("%YAML:1.0\n---\ncamera_matrix: [1, 2\n", "not a valid OpenCV"),
        ("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n", "missing field 'camera_matrix'"),
        (
            "%YAML:1.0\n---\ncamera_matrix: [500, 0, 320, 0, 500, 240, 0, 0, 1]\nimage_width: 640\n",
            "missing field 'image_height'",
        ),
        (
            "%YAML:1.0\n---\ncamera_matrix: [0, 0, 320, 0, 500, 240, 0, 0, 1]\nimage_width: 640\nimage_height: 480\n",
            "'bad'.*'K'",
        ),
        (
            "%YAML:1.0\n---\ncamera_matrix: [500, 0, 320, 0, 500, 240, 0, 0, 1]\nimage_width: 640\nimage_height: 480\n"
            "rvec: [0, 0, 0]\n",
            "both a rotation",
        ),
    ],
)
def test_opencv_errors_name_file(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=match) as info:
        load_cameras(path)
    assert str(path) in str(info.value)


def test_load_cameras_unknown_and_missing(tmp_path: Path) -> None:
    path = tmp_path / "what.yaml"
    path.write_text("hello: world\n")
    with pytest.raises(CalibrationError, match=r"what\.yaml: unknown calibration format"):
        load_cameras(path)
    with pytest.raises(CalibrationError, match=r"missing\.yaml"):
        load_cameras(tmp_path / "missing.yaml")
    with pytest.raises(CalibrationError, match=r"missing\.xml"):
        load_cameras(tmp_path / "missing.xml")
