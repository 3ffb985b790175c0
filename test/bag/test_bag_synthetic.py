"""Synthetic scenes: seeded, static rig, per-camera stamp jitter, drop-outs, log time after stamp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bag_helpers import known_motion, make_bag

from rumpl_ros.bag import BagReader, header_stamp_ns
from rumpl_ros.bag.synthetic import Dropout, SyntheticBagConfig, parse_dropout, synthesize_scene, write_scene_bag


def test_parse_dropout() -> None:
    assert parse_dropout("cam2:100-150") == Dropout("cam2", 100, 150)
    for bad in ("cam2", "cam2:5", "cam2:9-3", ":1-2"):
        with pytest.raises(ValueError, match="dropout"):
            parse_dropout(bad)
    with pytest.raises(ValueError, match="dropout camera 'cam7'"):
        SyntheticBagConfig(cameras=3, dropouts=(Dropout("cam7", 1, 2),))


def test_same_seed_same_scene_and_jitter_within_bounds() -> None:
    cfg = SyntheticBagConfig(frames=30, cameras=3, seed=4, stamp_jitter_ms=3.0)
    a = synthesize_scene(cfg, motions=[known_motion(40)])
    b = synthesize_scene(cfg, motions=[known_motion(40)])
    np.testing.assert_array_equal(a.pixels, b.pixels)
    np.testing.assert_array_equal(a.camera_stamps_ns, b.camera_stamps_ns)
    offset_ms = (a.camera_stamps_ns - a.frame_stamps_ns[:, None]) / 1e6
    assert np.abs(offset_ms).max() <= 3.0 and np.ptp(offset_ms, axis=0).max() > 0.1  # jitter per frame, bounded
    assert np.all(a.receive_ns - a.camera_stamps_ns >= 10_000_000)  # log time = stamp + latency
    assert {c.name for c in a.cameras} == {"cam0", "cam1", "cam2"}
    assert all(np.any(c.D != 0) for c in a.cameras)  # mild lens distortion
    c = synthesize_scene(SyntheticBagConfig(frames=30, cameras=3, seed=5), motions=[known_motion(40)])
    assert not np.allclose(a.cameras[0].K, c.cameras[0].K)


def test_dropout_frames_have_no_keypoints_but_camera_info(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "drop.mcap", frames=30, dropouts=(Dropout("cam1", 10, 19),))
    with BagReader(bag) as reader:
        topics = reader.topics
        assert topics["/cam1/keypoints"].count == 20 and topics["/cam1/camera_info"].count == 30
        stamps = [header_stamp_ns(reader.deserialize(m)) for m in reader.messages(["/cam1/keypoints"])]
        log_times = [m.log_time_ns for m in reader.messages()]
    t0, period = 1_700_000_000 * 10**9, 1e9 / 30
    frames = sorted({round((s - t0) / period) for s in stamps})
    assert frames == [*range(10), *range(20, 30)]
    assert log_times == sorted(log_times)


def test_every_format_carries_the_same_keypoints(tmp_path: Path) -> None:
    from rumpl_ros.bag.replay import discover_cameras

    for fmt, topic in (("yolo", "/cam0/yolo/detections"), ("hri_skeleton2d", "/cam0/humans/bodies/body0/skeleton2d")):
        bag = make_bag(tmp_path / f"{fmt}.mcap", fmt, frames=10)
        with BagReader(bag) as reader:
            cams = discover_cameras(reader.topics)
        assert (cams[0].name, cams[0].format, cams[0].keypoints_topics) == ("cam0", fmt, (topic,))


def test_three_person_bag_reads_back_with_person_ids_and_counts(tmp_path: Path) -> None:
    from msg_adapters import keypoints_cloud_to_detections2d, pointcloud2_to_skeleton_frame

    cfg = SyntheticBagConfig(frames=30, cameras=3, seed=2, people=3)
    scene = synthesize_scene(cfg, motions=[known_motion(40)])
    assert scene.people_joints_world_m.shape == (30, 3, 17, 3) and scene.people_pixels.shape == (30, 3, 3, 17, 2)
    again = synthesize_scene(cfg, motions=[known_motion(40)])
    np.testing.assert_array_equal(scene.people_pixels, again.people_pixels)  # seeded
    pelvis = scene.people_joints_world_m[:, :, 11:13, :2].mean(axis=2)
    assert np.ptp(pelvis, axis=0).max() > 0.5  # they walk
    assert {tuple(sorted(row)) for row in scene.track_ids} == {(0, 1, 2)}
    assert np.all(np.isnan(scene.people_pixels[:, :, 0]) == np.isnan(scene.pixels))  # person 0 in the old fields
    counts = write_scene_bag(scene, tmp_path / "crowd.mcap")
    assert counts["/cam0/keypoints"] == 30 and counts["/ground_truth/skeletons"] == 30
    persons, orders = [], set()
    with BagReader(tmp_path / "crowd.mcap") as reader:
        for m in reader.messages(["/cam0/keypoints", "/cam1/keypoints", "/cam2/keypoints"]):
            det = keypoints_cloud_to_detections2d(reader.deserialize(m))
            assert set(det.track_ids) <= {"0", "1", "2"} and len(set(det.track_ids)) == det.num_persons
            persons.append(det.num_persons)
            orders.add(det.track_ids)
        truth = [pointcloud2_to_skeleton_frame(reader.deserialize(m))
                 for m in reader.messages(["/ground_truth/skeletons"])]
    assert len(persons) == 90 and max(persons) == 3 and np.mean(persons) > 2.5
    assert len(orders) > 1  # shuffled order per frame
    assert len(truth) == 30 and all(sorted(s.person_id for s in f.skeletons) == [0, 1, 2] for f in truth)
    np.testing.assert_allclose(truth[7].skeletons[1].joints_world_m, scene.people_joints_world_m[7, 1], atol=1e-5)


def test_torso_occlusion_hides_the_person_behind() -> None:
    from rumpl_ros.bag.synthetic import _torso_occlusion

    px = np.zeros((1, 1, 2, 17, 2))
    px[..., [5, 11], 0], px[..., [6, 12], 0] = -20.0, 20.0  # both torsos around x = 0 ...
    px[..., [5, 6], 1], px[..., [11, 12], 1] = -50.0, 50.0
    px[0, 0, 1, 9] = (300.0, 0.0)  # ... but person 1's left wrist is off to the side
    depth = np.ones((1, 1, 2, 17))
    depth[..., 1, :] = 3.0  # person 1 is behind person 0
    hidden = _torso_occlusion(px, depth, np.array([500.0]))
    assert not hidden[0, 0, 0].any()
    assert hidden[0, 0, 1, 5] and not hidden[0, 0, 1, 9]
    with pytest.raises(ValueError, match="people"):
        SyntheticBagConfig(people=7)
