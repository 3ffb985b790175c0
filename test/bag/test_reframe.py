"""``rumpl reframe``: a bag in another world frame moves cameras and ground truth only, and scores the same."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_helpers import make_bag

from msg_adapters import make_typestore, pointcloud2_to_skeleton_frame
from rumpl_ros.bag import BagError, BagReader, BagWriter
from rumpl_ros.bag.reframe import (
    NAMED_FRAMES,
    as_transform,
    find_world_frame,
    invert_transform,
    named_transform,
    reframe_bag,
)
from rumpl_ros.bag.replay import bag_cameras, replay_bag
from rumpl_ros.bag.synthetic import GROUND_TRUTH_TOPIC
from rumpl_ros.cli.main import main
from rumpl_ros.evaluation.replay_report import match_ground_truth, score
from rumpl_ros.geometry import Camera
from rumpl_ros.types import SkeletonFrame

#: Ground truth is float32 in the bag: a re-expressed coordinate is rounded to float32 again (a few 1e-7 m).
GT_FLOAT32_TOL_M = 2e-6


@pytest.fixture(scope="module")
def source_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 frames, 3 cameras, keypoints_cloud, ground truth (read-only)."""
    return make_bag(tmp_path_factory.mktemp("reframe") / "src.mcap", frames=20)


@pytest.fixture(scope="module")
def source_cameras(source_bag: Path) -> dict[str, Camera]:
    return bag_cameras(source_bag)


@pytest.fixture(scope="module")
def reframed(source_bag: Path, source_cameras: dict[str, Camera]) -> dict[str, tuple[Path, np.ndarray]]:
    """Named frame -> (reframed bag, its new_from_old)."""
    out = {}
    for name in NAMED_FRAMES:
        T = named_transform(name, source_cameras)
        out[name] = (source_bag.with_name(f"{name}.mcap"), T)
        reframe_bag(source_bag, out[name][0], T)
    return out


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with BagReader(path) as reader:
        return [(m.topic, m.log_time_ns, m.raw) for m in reader.messages()]


def _truth(path: Path) -> list[SkeletonFrame]:
    with BagReader(path) as reader:
        return [pointcloud2_to_skeleton_frame(reader.deserialize(m)) for m in reader.messages([GROUND_TRUTH_TOPIC])]


def _moved(frames: list[SkeletonFrame], T: np.ndarray) -> list[SkeletonFrame]:
    """Ground-truth frames with every joint mapped by T in float64 (NaN stays NaN)."""
    out = []
    for f in frames:
        skeletons = tuple(dataclasses.replace(s, joints_world_m=s.joints_world_m @ T[:3, :3].T + T[:3, 3])
                          for s in f.skeletons)
        out.append(dataclasses.replace(f, skeletons=skeletons))
    return out


def test_named_frames_move_cameras_and_ground_truth_only(source_bag: Path, source_cameras: dict[str, Camera],
                                                         reframed: dict[str, tuple[Path, np.ndarray]]) -> None:
    before = _messages(source_bag)
    truth = _truth(source_bag)
    with BagReader(source_bag) as reader:
        topics = reader.topics
    for name, (path, T) in reframed.items():
        R, t = T[:3, :3], T[:3, 3]
        with BagReader(path) as reader:
            assert reader.topics == topics, name  # names, types, counts, definitions, type hashes
        after = _messages(path)
        assert [(topic, log) for topic, log, _ in after] == [(topic, log) for topic, log, _ in before], name
        for (topic, _, old), (_, _, new) in zip(before, after, strict=True):
            if topic not in ("/tf_static", GROUND_TRUTH_TOPIC):
                assert new == old, (name, topic)  # keypoints and camera_info byte for byte
        cams = bag_cameras(path)
        assert sorted(cams) == sorted(source_cameras)
        for cam, old_cam in source_cameras.items():
            np.testing.assert_allclose(cams[cam].centre_world, R @ old_cam.centre_world + t, atol=1e-9)
            np.testing.assert_allclose(cams[cam].R, old_cam.R @ R.T, atol=1e-9)
            np.testing.assert_array_equal(cams[cam].K, old_cam.K)
        moved = _truth(path)
        assert [f.stamp_ns for f in moved] == [f.stamp_ns for f in truth]
        for new_f, want_f in zip(moved, _moved(truth, T), strict=True):
            for a, b in zip(new_f.skeletons, want_f.skeletons, strict=True):
                assert a.person_id == b.person_id and np.array_equal(a.valid, b.valid)
                np.testing.assert_allclose(a.joints_world_m, b.joints_world_m, atol=GT_FLOAT32_TOL_M)
                np.testing.assert_array_equal(a.confidence, b.confidence)


def test_identity_keeps_ground_truth_bytes_and_camera0_is_the_origin(
        source_bag: Path, reframed: dict[str, tuple[Path, np.ndarray]]) -> None:
    assert [m for m in _messages(reframed["zup"][0]) if m[0] == GROUND_TRUTH_TOPIC] == \
        [m for m in _messages(source_bag) if m[0] == GROUND_TRUTH_TOPIC]
    cam0 = bag_cameras(reframed["camera0"][0])["cam0"]
    np.testing.assert_allclose(cam0.centre_world, np.zeros(3), atol=1e-9)
    np.testing.assert_allclose(cam0.R, np.eye(3), atol=1e-9)
    yup = reframed["yup"][1][:3, :3]
    np.testing.assert_array_equal(yup @ [0.0, 0.0, 1.0], [0.0, 1.0, 0.0])  # old z up is new y up
    tilted = reframed["tilted"][1]
    angle = np.degrees(np.arccos((np.trace(tilted[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(25.0) and np.allclose(tilted[:3, 3], [1.5, -0.7, 0.4])


def test_reframing_back_with_the_inverse_restores_the_poses(
        source_bag: Path, source_cameras: dict[str, Camera], reframed: dict[str, tuple[Path, np.ndarray]],
        tmp_path: Path) -> None:
    for name in ("tilted", "camera0"):
        path, T = reframed[name]
        back = tmp_path / f"{name}_back.mcap"
        stats = reframe_bag(path, back, invert_transform(T))
        assert stats.transforms == 3 and stats.ground_truth_messages == 20
        cams = bag_cameras(back)
        for cam, old in source_cameras.items():
            np.testing.assert_allclose(cams[cam].R, old.R, atol=1e-9)
            np.testing.assert_allclose(cams[cam].t, old.t, atol=1e-9)
        for a, b in zip(_truth(back), _truth(source_bag), strict=True):
            np.testing.assert_allclose(a.skeletons[0].joints_world_m, b.skeletons[0].joints_world_m,
                                       atol=2 * GT_FLOAT32_TOL_M)


def test_triangulation_scores_the_same_in_every_frame(
        source_bag: Path, reframed: dict[str, tuple[Path, np.ndarray]], lifter: Any) -> None:
    def run(path: Path) -> tuple[Any, float]:
        result = replay_bag(path, lifter)
        rows = match_ground_truth(result.frames, result.ground_truth, slop_ns=15_000_000,
                                  triangulated=result.triangulated, span_ns=result.keypoint_span_ns)
        return result, score(rows)["triangulation"]["mpjpe_mm"]

    base, base_mpjpe = run(source_bag)
    assert len(base.frames) == 20 and 0 < base_mpjpe < 100
    old_tri = np.stack([t[0] for t in base.triangulated])
    for name, (path, T) in reframed.items():
        result, mpjpe = run(path)
        tri = np.stack([t[0] for t in result.triangulated])
        np.testing.assert_allclose(tri, old_tri @ T[:3, :3].T + T[:3, 3], atol=1e-9, err_msg=name)
        # against the bag's own (float32) ground truth: equal up to its rounding
        assert mpjpe == pytest.approx(base_mpjpe, abs=1e-4), name
        # against the source truth moved in float64: the geometry itself is frame-invariant
        rows = match_ground_truth(result.frames, _moved(base.ground_truth, T), slop_ns=15_000_000,
                                  triangulated=result.triangulated, span_ns=result.keypoint_span_ns)
        assert score(rows)["triangulation"]["mpjpe_mm"] == pytest.approx(base_mpjpe, abs=1e-6), name


def test_chained_frames_move_only_the_edge_at_the_world(source_bag: Path, tmp_path: Path) -> None:
    """A root above the world (map -> world) and the stated world frame: the camera chain stays consistent."""
    from msg_adapters import RosbagsTypes

    typestore = make_typestore()
    factory = RosbagsTypes(typestore)
    chained = tmp_path / "chained.mcap"
    with BagReader(source_bag) as reader, BagWriter(chained, typestore) as out:
        for topic in reader.topics.values():
            out.add_topic(topic.name, topic.msgtype)
        for m in reader.messages():
            if m.topic != "/tf_static":
                out.write_raw(m.topic, m.log_time_ns, m.raw)
                continue
            msg = reader.deserialize(m)
            root = dataclasses.replace(msg.transforms[0], child_frame_id="world")
            root = dataclasses.replace(root, header=dataclasses.replace(root.header, frame_id="map"))
            root = dataclasses.replace(root, transform=factory.new(
                "geometry_msgs/msg/Transform",
                translation=factory.new("geometry_msgs/msg/Vector3", x=3.0, y=0.0, z=0.0),
                rotation=factory.new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0)))
            out.write(m.topic, m.log_time_ns, dataclasses.replace(msg, transforms=[root, *msg.transforms]))
    assert find_world_frame(chained) == "world"  # the ground truth's frame, not the root "map"
    T = named_transform("tilted")
    moved = tmp_path / "chained_tilted.mcap"
    stats = reframe_bag(chained, moved, T)
    assert stats.transforms == 4 and stats.world_frame == "world"
    for cam, old in bag_cameras(chained, world_frame="map").items():  # cameras have not moved in "map"
        new = bag_cameras(moved, world_frame="map")[cam]
        np.testing.assert_allclose(new.R, old.R, atol=1e-9)
        np.testing.assert_allclose(new.t, old.t, atol=1e-9)


def test_bag_without_tf_static_is_refused(source_bag: Path, tmp_path: Path) -> None:
    typestore = make_typestore()
    stripped = tmp_path / "calibration_only.mcap"
    with BagReader(source_bag) as reader, BagWriter(stripped, typestore) as out:
        names = [t for t in reader.topics if t != "/tf_static"]
        for name in names:
            out.add_topic(name, reader.topics[name].msgtype)
        for m in reader.messages(names):
            out.write_raw(m.topic, m.log_time_ns, m.raw)
    with pytest.raises(BagError, match=r"calibration_only\.mcap: no /tf_static extrinsics"):
        reframe_bag(stripped, tmp_path / "out.mcap", np.eye(4))
    assert not (tmp_path / "out.mcap").exists()
    with pytest.raises(BagError, match="no /tf_static transform has the parent frame 'map'"):
        reframe_bag(source_bag, tmp_path / "out.mcap", np.eye(4), world_frame="map")


def test_transform_forms_and_errors(source_cameras: dict[str, Camera]) -> None:
    T = named_transform("tilted")
    np.testing.assert_array_equal(as_transform((T[:3, :3], T[:3, 3])), T)
    np.testing.assert_array_equal(as_transform(T[:3]), T)
    np.testing.assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-15)
    np.testing.assert_array_equal(named_transform("camera0", list(source_cameras.values())[::-1])[:3, :3],
                                  source_cameras["cam0"].R)  # first by name, whatever the order given
    with pytest.raises(ValueError, match="unknown world frame 'xup'"):
        named_transform("xup")
    with pytest.raises(ValueError, match="needs the bag's calibrated cameras"):
        named_transform("camera0")
    with pytest.raises(ValueError, match="reflection"):
        as_transform(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="not a rotation"):
        as_transform((np.full((3, 3), 0.5), np.zeros(3)))


def test_cli_reframes_and_reports_errors_on_one_line(source_bag: Path, reframed: dict[str, tuple[Path, np.ndarray]],
                                                     tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "cli_yup.mcap"
    assert main(["reframe", str(source_bag), str(out), "--frame", "yup"]) == 0
    line = capsys.readouterr().out.strip()
    assert "rewrote 3 TF transform(s)" in line and "340 ground-truth points in 20 message(s)" in line
    assert _messages(out) == _messages(reframed["yup"][0])
    T = reframed["yup"][1]
    matrix = ",".join(f"{v:g}" for v in [*T[:3, :3].reshape(-1), *T[:3, 3]])
    back = tmp_path / "cli_back.mcap"
    assert main(["reframe", str(out), str(back), f"--matrix={matrix}", "--inverse"]) == 0
    capsys.readouterr()
    for cam, old in bag_cameras(source_bag).items():
        np.testing.assert_allclose(bag_cameras(back)[cam].t, old.t, atol=1e-9)
    for args, message in (([str(source_bag), str(out), "--frame", "yup"], "exists already"),
                          ([str(source_bag), str(tmp_path / "x.mcap"), "--matrix", "1,0,0"], "expected 12 numbers"),
                          ([str(tmp_path / "none.mcap"), str(tmp_path / "y.mcap"), "--frame", "camera0"],
                           "no such bag")):
        assert main(["reframe", *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith("rumpl reframe: error: ") and message in err and err.count("\n") == 1
