"""Synthetic scenes: seeded, static rig, per-camera stamp jitter, drop-outs, log time after stamp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bag_helpers import known_motion, make_bag

from rumpl_ros.bag import BagReader, header_stamp_ns
from rumpl_ros.bag.synthetic import Dropout, SyntheticBagConfig, parse_dropout, synthesize_scene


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
