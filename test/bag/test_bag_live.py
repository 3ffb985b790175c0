"""The live node fed by the bag player gives the skeletons the offline replay gives; the recorder round-trips.

Both run over real rclpy / Fast DDS on loopback (``rclpy_context`` keeps the
traffic in this test run's ROS domain).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from rumpl_ros.bag import BagReader
from rumpl_ros.bag.live import BagPlayer, BagRecorder, spinning
from rumpl_ros.bag.replay import bag_cameras, discover_cameras, replay_bag
from rumpl_ros.geometry import save_cameras_yaml
from rumpl_ros.node import LifterNode
from rumpl_ros.pipeline.session import SessionConfig

#: Longer than the node's default (0.1 s): the first lifts of a fresh TorchScript model are slow, and a
#: set is decided at its deadline even if its messages wait in the executor; the test is about sameness.
DEADLINE_S = 0.5


class CapturingNode(LifterNode):
    """The real node; also keeps every published ``SkeletonFrame`` (with its camera list)."""

    def __init__(self, **kwargs: Any) -> None:
        self.captured: list[Any] = []
        super().__init__(**kwargs)

    def _publish(self, frames: list) -> None:
        self.captured.extend(frames)
        super()._publish(frames)


def _parameters(bag: Path, calibration: Path, model: Path) -> list[Parameter]:
    with BagReader(bag) as reader:
        cams = discover_cameras(reader.topics)
    params = [Parameter("cameras", value=[c.name for c in cams]), Parameter("calibration_file", value=str(calibration)),
              Parameter("model_path", value=str(model)), Parameter("keypoints_qos", value="reliable"),
              Parameter("diagnostics_period_s", value=0.0), Parameter("sync.deadline_s", value=DEADLINE_S)]
    for c in cams:
        params += [Parameter(f"{c.name}.keypoints_topic", value=c.keypoints_topics[0]),
                   Parameter(f"{c.name}.format", value=c.format),
                   Parameter(f"{c.name}.camera_info_topic", value=c.camera_info_topic)]
    return params


def test_live_node_matches_offline_replay(rclpy_context: Any, small_bag: Path, tmp_path: Path,
                                          lifter_model_path: Path, lifter: Any) -> None:
    calibration = tmp_path / "rig.yaml"
    save_cameras_yaml(list(bag_cameras(small_bag).values()), calibration)
    node = CapturingNode(context=rclpy_context, parameter_overrides=_parameters(small_bag, calibration,
                                                                                lifter_model_path))
    io = rclpy.create_node("rumpl_test_player", context=rclpy_context)
    player = BagPlayer(io, small_bag, rate=1.0)
    node_ex, io_ex = SingleThreadedExecutor(context=rclpy_context), SingleThreadedExecutor(context=rclpy_context)
    node_ex.add_node(node)
    io_ex.add_node(io)
    try:
        with spinning(node_ex), spinning(io_ex):
            assert player.wait_for_subscribers([t.name for t in player.topics if "/cam" in t.name], 10.0) == []
            player.play()
            time.sleep(0.4)
    finally:
        node.destroy_node()
        io.destroy_node()
    config = SessionConfig(deadline_ns=round(DEADLINE_S * 1e9))
    offline = {f.stamp_ns: f for f in replay_bag(small_bag, lifter, config=config).frames}
    same = 0
    for frame in node.captured:
        ref = offline.get(frame.stamp_ns)
        if ref is None or ref.cameras != frame.cameras:
            continue  # a set the live node decided at its deadline (CPU load) differs from the offline one
        a, b = frame.skeletons[0], ref.skeletons[0]
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_allclose(a.joints_world_m[a.valid], b.joints_world_m[b.valid], atol=1e-6)
        same += 1
    assert same >= 0.9 * len(offline), f"only {same} of {len(offline)} sets agree ({len(node.captured)} live)"


def test_recorder_stores_what_the_player_publishes(rclpy_context: Any, small_bag: Path, tmp_path: Path) -> None:
    pub_node = rclpy.create_node("rumpl_test_pub", context=rclpy_context)
    rec_node = rclpy.create_node("rumpl_test_rec", context=rclpy_context)
    topics = ["/cam0/keypoints", "/cam0/camera_info", "/ground_truth/skeletons"]
    player = BagPlayer(pub_node, small_bag, topics=topics, rate=4.0)
    recorder = BagRecorder(rec_node, tmp_path / "recorded.mcap", [*topics, "/never/published"])
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(rec_node)
    try:
        with spinning(ex):
            assert player.wait_for_subscribers(topics, 10.0) == []
            player.play()
            deadline = time.monotonic() + 3.0
            while sum(recorder.counts.values()) < 120 and time.monotonic() < deadline:
                time.sleep(0.05)
        assert recorder.missing == ["/never/published"]
        recorder.close()
    finally:
        pub_node.destroy_node()
        rec_node.destroy_node()
    with BagReader(small_bag) as reader:
        sent = {m.topic: m.raw for m in reader.messages(topics)}  # the last message of each topic
    with BagReader(tmp_path / "recorded.mcap") as reader:
        counts = {name: t.count for name, t in reader.topics.items()}
        got = {m.topic: m.raw for m in reader.messages()}
    assert counts == dict.fromkeys(topics, 40)
    assert got == sent
