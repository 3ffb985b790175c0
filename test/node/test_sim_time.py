"""``use_sim_time`` with a looping ``/clock`` (a bag played in a loop with its clock, a simulator reset),
over real rclpy / Fast DDS on loopback.

A clock node publishes ``rosgraph_msgs/Clock`` on ``/clock``, 2 s of simulated time at the real rate, three
times from the same start; a player publishes keypoint clouds stamped with the simulated time for two of
three cameras (the third is silent, so every set is decided at its deadline by the node's poll timer, which
runs on the node's clock: simulated time). Each loop must be lifted; the two backward jumps are counted, and
the per-camera rates of ``/diagnostics`` are those of the last loop.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from node_scenario import known_motion, rig
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from msg_adapters import RclpyTypes, detections2d_to_keypoints_cloud
from rumpl_ros.bag.live import spinning
from rumpl_ros.geometry import project_points_world
from rumpl_ros.geometry.calibration import save_cameras_yaml
from rumpl_ros.node import LifterNode
from rumpl_ros.types import Detections2D

FPS = 30.0
FRAMES_PER_LOOP = 60  # 2 s of simulated time
LOOPS = 3
SIM_START_NS = 1_000 * 10**9  # the simulated clock starts (and restarts) at 1,000 s
QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


class CapturingNode(LifterNode):
    """The lifter node, keeping the frames it publishes."""

    def __init__(self, **kwargs: Any) -> None:
        self.captured: list[Any] = []
        super().__init__(**kwargs)

    def _publish(self, frames: list) -> None:
        self.captured.extend(frames)
        super()._publish(frames)


def _loops(frames: list) -> list[list]:
    """Frames cut where their stamp goes back."""
    parts: list[list] = [[]]
    for frame in frames:
        if parts[-1] and frame.stamp_ns < parts[-1][-1].stamp_ns:
            parts.append([])
        parts[-1].append(frame)
    return parts


def test_node_on_a_looping_sim_clock_lifts_every_loop(rclpy_context: Any, tmp_path: Path,
                                                      lifter_model_path: Path) -> None:
    cams = rig(3)
    save_cameras_yaml(cams, tmp_path / "rig.yaml")
    params = [Parameter("use_sim_time", value=True), Parameter("cameras", value=[c.name for c in cams]),
              Parameter("calibration_file", value=str(tmp_path / "rig.yaml")),
              Parameter("model_path", value=str(lifter_model_path)), Parameter("keypoints_qos", value="reliable"),
              Parameter("sync.min_views", value=2), Parameter("diagnostics_period_s", value=0.0)]
    for c in cams:
        params += [Parameter(f"{c.name}.keypoints_topic", value=f"/rumpl_sim/{c.name}/keypoints"),
                   Parameter(f"{c.name}.format", value="keypoints_cloud")]
    node = CapturingNode(context=rclpy_context, parameter_overrides=params)
    io = rclpy.create_node("rumpl_test_sim_player", context=rclpy_context)
    factory = RclpyTypes()
    clock_pub = io.create_publisher(factory.message_class("rosgraph_msgs/msg/Clock"), "/clock", QOS)
    live = cams[:2]  # cam2 stays silent: every set waits for its deadline
    pubs = {c.name: io.create_publisher(factory.message_class("sensor_msgs/msg/PointCloud2"),
                                        f"/rumpl_sim/{c.name}/keypoints", QOS) for c in live}
    motion = known_motion(FRAMES_PER_LOOP, FPS)
    rng = np.random.default_rng(0)
    node_ex, io_ex = SingleThreadedExecutor(context=rclpy_context), SingleThreadedExecutor(context=rclpy_context)
    node_ex.add_node(node)
    io_ex.add_node(io)
    assert node.get_clock().ros_time_is_active  # the node's clock is /clock's
    sim_seen: list[int] = []
    try:
        with spinning(node_ex), spinning(io_ex):
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not (all(p.get_subscription_count() for p in pubs.values())
                                                       and clock_pub.get_subscription_count()):
                time.sleep(0.05)
            assert all(p.get_subscription_count() for p in pubs.values()) and clock_pub.get_subscription_count()
            for _loop in range(LOOPS):
                for i in range(FRAMES_PER_LOOP + 6):  # (the clock runs on a little after the last frame)
                    sim_ns = SIM_START_NS + round(i * 1e9 / FPS)
                    clock = factory.new("rosgraph_msgs/msg/Clock")
                    clock.clock.sec, clock.clock.nanosec = divmod(sim_ns, 10**9)
                    clock_pub.publish(clock)
                    if i < FRAMES_PER_LOOP:
                        for cam in live:
                            px = project_points_world(cam, motion[i])[0] + rng.normal(0, 1.0, (17, 2))
                            det = Detections2D(sim_ns, cam.frame_id, px[None], np.full((1, 17), 0.9))
                            pubs[cam.name].publish(detections2d_to_keypoints_cloud(det, factory))
                    time.sleep(1.0 / FPS)
                    sim_seen.append(node.get_clock().now().nanoseconds)
            time.sleep(0.5)
        loops = _loops(node.captured)
        jumps = node.session.sync.stats.time_jumps
        rates = node.session.camera_rates(node.get_clock().now().nanoseconds)  # what /diagnostics shows
    finally:
        node.destroy_node()
        io.destroy_node()
    # the node's clock followed /clock: simulated time, back at the start of each loop
    assert min(sim_seen) >= SIM_START_NS and max(sim_seen) < SIM_START_NS + 3 * 10**9
    assert len(loops) == LOOPS, [len(p) for p in loops]
    for k, frames in enumerate(loops):
        with_people = [f for f in frames if f.skeletons]
        assert len(with_people) >= 0.8 * FRAMES_PER_LOOP, (k, len(with_people))
        assert all(SIM_START_NS <= f.stamp_ns < SIM_START_NS + 3 * 10**9 for f in frames)
    assert jumps == LOOPS - 1
    # per-camera rates and ages of the last loop only (the earlier loops' arrivals are in the clock's future)
    for cam in live:
        rate_hz, age_s = rates[cam.name]
        assert 0.5 * FPS <= rate_hz <= 1.15 * FPS and 0.0 <= age_s < 1.0, (cam.name, rates)
    assert rates["cam2"] == (0.0, float("inf"))
