"""Camera validation: every error names the camera and the field."""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.geometry import Camera, CameraError, look_at_rotation

K = [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]]


def _camera(**overrides: object) -> Camera:
    fields: dict[str, object] = {"name": "left", "K": K, "D": [0.1, 0.0, 0.0, 0.0, 0.0], "image_size": (640, 480)}
    fields.update(overrides)
    return Camera(**fields)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("overrides", "field", "problem"),
    [
        ({"K": [[np.nan, 0, 320], [0, 800, 240], [0, 0, 1]]}, "K", "non-finite"),
        ({"K": [[0.0, 0, 320], [0, 800, 240], [0, 0, 1]]}, "K", "uncalibrated"),
        ({"K": [[800, 0, 320], [0, 800, 240], [0, 0, 2]]}, "K", "upper-triangular"),
        ({"K": [1, 2, 3]}, "K", "expected 9 values"),
        ({"D": [0.1, 0.2]}, "D", "plumb_bob needs 0 or 4 or 5"),
        ({"D": [0.1, np.inf, 0, 0]}, "D", "non-finite"),
        ({"D": [0.1] * 5, "distortion_model": "equidistant"}, "D", "equidistant needs 4"),
        ({"D": [0.1] * 5, "distortion_model": "rational_polynomial"}, "D", "rational_polynomial needs 8"),
        ({"D": ["a", "b", "c", "d"]}, "D", "not numeric"),
        ({"distortion_model": "kannala_brandt"}, "distortion_model", "unknown model"),
        ({"image_size": (0, 480)}, "image_size", "must be positive"),
        ({"image_size": (640, -1)}, "image_size", "must be positive"),
        ({"image_size": "big"}, "image_size", "expected"),
        ({"R": np.eye(3) * 1.01}, "R", "not orthonormal"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "R", "reflection"),
        ({"R": np.full((3, 3), np.nan)}, "R", "non-finite"),
        ({"t": [0.0, np.nan, 1.0]}, "t", "non-finite"),
        ({"t": [0.0, 1.0]}, "t", "expected 3 values"),
        ({"rectification": np.ones((3, 3))}, "rectification", "not orthonormal"),
    ],
)
def test_validation_error_names_camera_and_field(overrides: dict, field: str, problem: str) -> None:
    with pytest.raises(CameraError, match=rf"camera 'left': field '{field}': .*{problem}") as info:
        _camera(**overrides)
    assert info.value.camera == "left"
    assert info.value.field == field


def test_valid_camera_normalises_fields() -> None:
    cam = _camera(D=[0.1, 0.0, 0.0, 0.0], rectification=np.zeros((3, 3)))
    assert cam.D.shape == (5,)  # plumb_bob padded to k1 k2 p1 p2 k3
    np.testing.assert_array_equal(cam.rectification, np.eye(3))  # all-zero CameraInfo.r means unset
    assert not cam.K.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        cam.K[0, 0] = 1.0


def test_centre_and_projection_matrix() -> None:
    eye = np.array([2.0, -1.0, 1.5])
    R = look_at_rotation(eye, np.array([0.0, 0.0, 1.0]))
    cam = _camera().with_pose(R, -R @ eye)
    np.testing.assert_allclose(cam.centre_world, eye, atol=1e-12)
    np.testing.assert_allclose(cam.projection_matrix @ np.append(eye, 1.0), 0.0, atol=1e-12)
    assert cam.name == "left" and cam.image_size == (640, 480)


def test_look_at_rotation_axes() -> None:
    eye, target = np.array([3.0, 1.0, 2.0]), np.array([0.0, 0.0, 1.0])
    R = look_at_rotation(eye, target)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    z = (target - eye) / np.linalg.norm(target - eye)
    np.testing.assert_allclose(R[2], z, atol=1e-12)  # optical axis towards the target
    assert R[1] @ np.array([0.0, 0.0, 1.0]) < 0  # image y points down in the world
    assert abs(R[0, 2]) < 1e-12  # no roll: x is horizontal
    straight_down = look_at_rotation(np.array([0.0, 0.0, 3.0]), np.zeros(3))
    np.testing.assert_allclose(straight_down[2], [0.0, 0.0, -1.0], atol=1e-12)
    with pytest.raises(ValueError, match="coincide"):
        look_at_rotation(eye, eye)
