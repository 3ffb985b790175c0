"""Calibration builders and loaders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rumpl_ros.geometry import CalibrationError, load_calibration_toml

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
