"""Shared-data readers and the real-data triangulation check (Pose2Sim demo, 4 cameras, OpenPose)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rumpl_ros import datasets
from rumpl_ros.datasets import (
    DatasetError,
    load_pose2sim_openpose,
    load_trc,
    pose2sim_demo_dir,
    pose2sim_select_person,
    trc_to_coco17,
)
from rumpl_ros.geometry import load_calibration_toml, pixels_to_normalized, project_points_world
from rumpl_ros.geometry.triangulation import DEFAULT_CONF_THRESHOLD, triangulate_dlt, triangulate_pixels

TRIAL = Path("S00_P00_SingleParticipant") / "S00_P00_T01_BalancingTrial"


# --------------------------------------------------------------------------- readers on built files


def test_shared_data_dir_env_override(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(datasets.SHARED_DATA_ENV, str(tmp_path))
    assert datasets.shared_data_dir() == tmp_path
    assert datasets.pose2sim_demo_dir() is None  # no pose2sim_demo inside
    monkeypatch.setenv(datasets.SHARED_DATA_ENV, str(tmp_path / "missing"))
    assert datasets.shared_data_dir() is None


def _person(points: dict[int, tuple[float, float, float]]) -> dict:
    kp = np.zeros((25, 3))
    for i, value in points.items():
        kp[i] = value
    return {"person_id": [-1], "pose_keypoints_2d": kp.ravel().tolist()}


def test_load_pose2sim_openpose(tmp_path: Path) -> None:
    for cam in ("cam01", "cam02"):
        folder = tmp_path / "pose" / f"{cam}_json"
        folder.mkdir(parents=True)
        frames = [
            [_person({0: (10.0, 20.0, 0.9)}), {"pose_keypoints_2d": []}],
            [_person({5: (1.0, 2.0, 0.5)}), _person({5: (3.0, 4.0, 0.6)})],
        ]
        if cam == "cam02":
            frames[1] = []
        for i, people in enumerate(frames):  # frame 10 sorts after frame 9 numerically
            (folder / f"{cam}.{i + 9:04d}.json").write_text(json.dumps({"version": 1.3, "people": people}))
    det = load_pose2sim_openpose(tmp_path)
    assert list(det) == ["cam01", "cam02"]
    assert det["cam01"].shape == (2, 2, 25, 3) and det["cam02"].shape == (2, 1, 25, 3)
    np.testing.assert_allclose(det["cam01"][0, 0, 0], (10.0, 20.0, 0.9))
    assert np.isnan(det["cam01"][0, 0, 1, 0]) and det["cam01"][0, 0, 1, 2] == 0.0  # undetected keypoint
    assert np.all(np.isnan(det["cam01"][0, 1, :, 0]))  # empty keypoint list: padding
    np.testing.assert_allclose(det["cam01"][1, 1, 5], (3.0, 4.0, 0.6))
    assert np.all(det["cam02"][1, :, :, 2] == 0.0)  # no people in that frame


def test_load_pose2sim_openpose_errors(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no camNN_json"):
        load_pose2sim_openpose(tmp_path)
    folder = tmp_path / "cam01_json"
    folder.mkdir()
    (folder / "cam01.0000.json").write_text("{not json")
    with pytest.raises(DatasetError, match=r"cam01\.0000\.json"):
        load_pose2sim_openpose(tmp_path)


TRC_TEXT = (
    "PathFileType\t4\t(X/Y/Z)\tdemo.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
    "30\t30\t2\t2\tmm\t30\t0\t2\n"
    "Frame#\tTime\tNose\t\t\tLWrist\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
    "1\t0.0\t100\t1700\t300\t-200\t1000\t50\n"
    "2\t0.033\t110\t1690\t310\t\t\t\n"
)


def test_load_trc_converts_y_up_to_z_up(tmp_path: Path) -> None:
    path = tmp_path / "demo.trc"
    path.write_text(TRC_TEXT)
    trc = load_trc(path)
    assert trc.marker_names == ("Nose", "LWrist") and trc.rate_hz == 30.0
    np.testing.assert_array_equal(trc.frame_numbers, [1, 2])
    # (X, Y, Z)_trc = (Y, Z, X)_world and millimetres -> metres.
    np.testing.assert_allclose(trc.points_world_m[0, 0], (0.3, 0.1, 1.7))
    assert np.all(np.isnan(trc.points_world_m[1, 1]))
    coco = trc_to_coco17(trc)
    assert coco.shape == (2, 17, 3)
    np.testing.assert_allclose(coco[0, 9], (0.05, -0.2, 1.0))  # left wrist
    assert np.all(np.isnan(coco[:, 1]))  # no eyes in the TRC
    with pytest.raises(DatasetError, match=r"bad\.trc"):
        bad = tmp_path / "bad.trc"
        bad.write_text("PathFileType\n")
        load_trc(bad)


def test_select_person() -> None:
    det = np.full((2, 3, 25, 3), np.nan)
    det[..., 2] = 0.0
    det[:, 0, :17] = (100.0, 100.0, 0.9)  # confident, far from the reference
    det[:, 1, :17] = (500.0, 500.0, 0.5)  # matches the reference
    ref = np.full((2, 17, 2), 505.0)
    picked = pose2sim_select_person(det, ref)
    np.testing.assert_allclose(picked[:, 0, :2], 500.0)
    picked = pose2sim_select_person(det)  # without a reference: most confident
    np.testing.assert_allclose(picked[:, 0, :2], 100.0)


# --------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def demo() -> dict:
    root = pose2sim_demo_dir()
    if root is None:
        pytest.skip(
            "Pose2Sim demo data not found: set RUMPL_SHARED_DATA to the shared data folder "
            "(containing pose2sim_demo/S00_Demo_Session)"
        )
    cams = list(load_calibration_toml(root / "S00_Calibration" / "Calib_qualisys.toml").values())
    det = load_pose2sim_openpose(root / TRIAL)
    trc = load_trc(root / TRIAL / "pose-3d" / "S00_P00_T01_BalancingTrial_0-100.trc")
    ref = trc_to_coco17(trc)
    # Main subject per camera and frame: the person closest to the TRC reprojection.
    picked = [
        pose2sim_select_person(det[name], project_points_world(cam, ref)[0])[:, :17]
        for cam, name in zip(cams, sorted(det), strict=True)
    ]
    kp = np.stack(picked, axis=1)  # (F, V, 17, 3), BODY_25B 0-16 = COCO-17
    return {"cams": cams, "pixels": kp[..., :2], "conf": kp[..., 2], "ref": ref}


def test_real_data_robust_at_least_as_good_as_plain_dlt(demo: dict) -> None:
    cams, px, conf = demo["cams"], demo["pixels"], demo["conf"]
    f, v, j, _ = px.shape
    assert (f, v, j) == (100, 4, 17)
    res = triangulate_pixels(cams, px, conf)
    robust_median = float(np.nanmedian(np.where(res.inliers, res.view_error_px, np.nan)))

    # Plain DLT over the views that pass the same confidence threshold.
    norm = np.stack([pixels_to_normalized(c, px[:, i]) for i, c in enumerate(cams)], axis=1)
    flat = norm.transpose(0, 2, 1, 3).reshape(-1, v, 2)
    used = conf.transpose(0, 2, 1).reshape(-1, v) >= DEFAULT_CONF_THRESHOLD
    plain, _ = triangulate_dlt(flat, np.stack([c.projection_matrix for c in cams]), used.astype(float))
    plain = plain.reshape(f, j, 3)
    err = np.stack(
        [np.linalg.norm(project_points_world(c, plain)[0] - px[:, i], axis=-1) for i, c in enumerate(cams)], -1
    )
    plain_median = float(np.nanmedian(np.where(used.reshape(f, j, v), err, np.nan)))

    print(f"median reprojection error: plain DLT {plain_median:.2f} px, robust {robust_median:.2f} px")
    assert 10.0 < plain_median < 14.0  # the known ~12 px of plain DLT on this recording
    assert robust_median <= plain_median
    assert res.valid.mean() > 0.99
    # Pose2Sim's own triangulation (the TRC) agrees to a few millimetres on its 13 joints.
    dist = np.linalg.norm(res.points_world - demo["ref"], axis=-1)
    assert np.nanmedian(dist) < 0.01
