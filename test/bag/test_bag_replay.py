"""Offline replay through LiftingSession: cameras and formats from the bag, stamp order, triangulation, truth."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_helpers import make_bag

from msg_adapters import RosbagsTypes, make_typestore
from rumpl_ros.bag import BagError, BagReader, BagWriter
from rumpl_ros.bag.replay import (
    MARKERS_TOPIC,
    SKELETONS_TOPIC,
    discover_cameras,
    pose_in_frame,
    replay_bag,
    static_transforms,
    write_replay_bag,
)
from rumpl_ros.evaluation.replay_report import match_ground_truth, score


def test_replay_lifts_every_frame_close_to_ground_truth(small_bag: Path, lifter: Any) -> None:
    result = replay_bag(small_bag, lifter)
    assert [c.name for c in result.cameras] == ["cam0", "cam1", "cam2"]
    assert len(result.frames) == 40 and all(f.skeletons for f in result.frames)
    assert all(cam is not None for cam in result.calibrated.values())
    assert len(result.ground_truth) == 40
    stamps = [f.stamp_ns for f in result.frames]
    assert stamps == sorted(stamps)
    rows = match_ground_truth(result.frames, result.ground_truth, slop_ns=15_000_000,
                              triangulated=result.triangulated, span_ns=result.keypoint_span_ns)
    scores = score(rows)
    assert scores["rows"] == scores["matched"] == 40
    assert scores["lifter"]["mpjpe_mm"] < 100 and scores["triangulation"]["mpjpe_mm"] < 100
    assert scores["lifter"]["coverage"] > 90
    tri = np.stack([t[0] for t in result.triangulated])
    assert np.isfinite(tri).any(axis=-1).mean() > 0.9  # the triangulation of each set is kept


def test_camera_subset_uses_only_those_cameras(small_bag: Path, lifter: Any) -> None:
    result = replay_bag(small_bag, lifter, cameras=["cam0", "cam2"])
    assert [c.name for c in result.cameras] == ["cam0", "cam2"]
    assert result.frames and all(set(f.cameras) <= {"cam0", "cam2"} for f in result.frames)
    with pytest.raises(BagError, match=r"small\.mcap: camera\(s\) cam7 not in the bag"):
        replay_bag(small_bag, lifter, cameras=["cam7"])


def test_formats_come_from_message_types_and_agree(tmp_path: Path, lifter: Any) -> None:
    results = {fmt: replay_bag(make_bag(tmp_path / f"{fmt}.mcap", fmt, frames=12), lifter)
               for fmt in ("keypoints_cloud", "yolo", "hri_skeleton2d")}
    assert {fmt: r.cameras[0].format for fmt, r in results.items()} == {f: f for f in results}
    base = {f.stamp_ns: f for f in results["keypoints_cloud"].frames}
    for fmt in ("yolo", "hri_skeleton2d"):
        compared = 0
        for frame in results[fmt].frames:
            ref = base[frame.stamp_ns]
            if ref.cameras != frame.cameras:
                continue  # hri publishes nothing for an unseen body, so a set can differ
            a, b = frame.skeletons[0], ref.skeletons[0]
            np.testing.assert_allclose(a.joints_world_m[a.valid], b.joints_world_m[a.valid], atol=2e-3)
            compared += 1
        assert compared >= 10, fmt


def test_without_ground_truth_the_output_bag_is_still_written(small_bag: Path, tmp_path: Path, lifter: Any) -> None:
    typestore = make_typestore()
    stripped = tmp_path / "no_truth.mcap"
    with BagReader(small_bag) as reader, BagWriter(stripped, typestore) as out:
        for topic in reader.topics.values():
            if topic.name != "/ground_truth/skeletons":
                out.add_topic(topic.name, topic.msgtype)
        for m in reader.messages([t for t in reader.topics if t != "/ground_truth/skeletons"]):
            out.write_raw(m.topic, m.log_time_ns, m.raw)
    result = replay_bag(stripped, lifter)
    assert not result.ground_truth and len(result.frames) == 40
    lifted = write_replay_bag(result, tmp_path / "lifted.mcap")
    with BagReader(lifted) as reader:
        counts = {name: t.count for name, t in reader.topics.items()}
    assert counts == {SKELETONS_TOPIC: 40, MARKERS_TOPIC: 40, "/tf_static": 1}


def test_tf_chains_are_composed(small_bag: Path, tmp_path: Path, lifter: Any) -> None:
    """world -> camN_link -> camN_optical_frame gives the same result as the direct transforms."""
    typestore = make_typestore()
    factory = RosbagsTypes(typestore)
    chained = tmp_path / "chained.mcap"
    with BagReader(small_bag) as reader, BagWriter(chained, typestore) as out:
        for topic in reader.topics.values():
            out.add_topic(topic.name, topic.msgtype)
        for m in reader.messages():
            if m.topic != "/tf_static":
                out.write_raw(m.topic, m.log_time_ns, m.raw)
                continue
            msg = reader.deserialize(m)
            transforms = []
            for tf in msg.transforms:
                link = tf.child_frame_id.replace("optical_frame", "link")
                up = factory.new("geometry_msgs/msg/TransformStamped", header=tf.header, child_frame_id=link,
                                 transform=factory.new("geometry_msgs/msg/Transform",
                                                       translation=tf.transform.translation,
                                                       rotation=tf.transform.rotation))
                down = factory.new("geometry_msgs/msg/TransformStamped", child_frame_id=tf.child_frame_id,
                                   header=factory.new("std_msgs/msg/Header", stamp=tf.header.stamp, frame_id=link),
                                   transform=factory.new("geometry_msgs/msg/Transform",
                                                         rotation=factory.new("geometry_msgs/msg/Quaternion", w=1.0)))
                transforms += [up, down]
            out.write("/tf_static", m.log_time_ns, factory.new("tf2_msgs/msg/TFMessage", transforms=transforms))
    with BagReader(chained) as reader:
        edges = static_transforms(reader.deserialize(m) for m in reader.messages(["/tf_static"]))
    assert pose_in_frame(edges, "world", "cam1_optical_frame") is not None
    assert pose_in_frame(edges, "elsewhere", "cam1_optical_frame") is None
    a, b = replay_bag(chained, lifter), replay_bag(small_bag, lifter)
    assert len(a.frames) == len(b.frames)
    np.testing.assert_allclose(a.frames[5].skeletons[0].joints_world_m, b.frames[5].skeletons[0].joints_world_m,
                               atol=1e-9)


def test_discovery_rejects_a_camera_with_two_formats(small_bag: Path, tmp_path: Path) -> None:
    from rumpl_ros.bag.reader import BagTopic

    with BagReader(small_bag) as reader:
        topics = dict(reader.topics)
    topics["/cam0/yolo/detections"] = BagTopic("/cam0/yolo/detections", "yolo_msgs/msg/DetectionArray", 1, "", "")
    with pytest.raises(BagError, match="camera 'cam0' has keypoints in several formats"):
        discover_cameras(topics)
    topics.pop("/cam0/yolo/detections")
    topics["/other/keypoints"] = BagTopic("/other/keypoints", "sensor_msgs/msg/PointCloud2", 1, "", "")
    assert [c.name for c in discover_cameras(topics)] == ["cam0", "cam1", "cam2"]  # no camera_info: not a camera


def test_bag_without_cameras_is_refused(small_bag: Path, tmp_path: Path, lifter: Any) -> None:
    only_truth = tmp_path / "truth_only"
    typestore = make_typestore()
    with BagReader(small_bag) as reader, BagWriter(only_truth, typestore) as out:
        out.add_topic("/ground_truth/skeletons", "sensor_msgs/msg/PointCloud2")
        for m in reader.messages(["/ground_truth/skeletons"]):
            out.write_raw(m.topic, m.log_time_ns, m.raw)
    with pytest.raises(BagError, match="truth_only: no camera found"):
        replay_bag(only_truth, lifter)


def test_multi_person_replay_records_each_sets_people(tmp_path: Path, lifter: Any) -> None:
    from rumpl_ros.bag.replay import ground_truth_people
    from rumpl_ros.bag.synthetic import SyntheticBagConfig, builtin_motion, synthesize_scene, write_scene_bag
    from rumpl_ros.pipeline.lifting import PipelineConfig
    from rumpl_ros.pipeline.session import SessionConfig
    from rumpl_ros.pipeline.tracking import TrackerConfig

    bag = tmp_path / "crowd.mcap"
    write_scene_bag(synthesize_scene(SyntheticBagConfig(frames=20, cameras=3, people=3, seed=4),
                                     motions=[builtin_motion(30)]), bag, "yolo")
    assert ground_truth_people(bag) == 3 and ground_truth_people(tmp_path / "crowd.mcap", "/nothing") == 0
    cfg = SessionConfig(pipeline=PipelineConfig(multi_person=True, tracking=TrackerConfig(min_hits=2)))
    plain = replay_bag(bag, lifter, config=cfg)
    assert plain.sets == [] and len(plain.frames) == 20  # nothing kept unless asked
    result = replay_bag(bag, lifter, config=cfg, record_sets=True)
    assert len(result.sets) == len(result.frames) == 20
    for frame, record in zip(result.frames, result.sets, strict=True):
        assert record.stamp_ns == frame.stamp_ns and len(record.members) == len(frame.skeletons)
    assert max(len(f.skeletons) for f in result.frames) == 3
    assert {s.person_id for s in result.frames[-1].skeletons} == {0, 1, 2}  # tracked
