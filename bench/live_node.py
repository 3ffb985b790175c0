"""The live-node benchmarks' shared set-up: ``lifter_node`` in its own process and a player over Fast DDS.

``bench/node_latency.py`` and ``bench/soak.py`` both start the node on a calibration file with
keypoint-cloud cameras under one topic prefix, publish structured keypoint clouds (and optionally
camera_info) from a player node in this process, and receive the skeletons:

    ros_environment()
    node = start_lifter_node(cams, workdir, "/bench", params=["multi_person.enabled:=true"])
    player = StreamPlayer("rumpl_bench_player", cams, "/bench")
    player.subscribe("/bench/skeletons", "sensor_msgs/msg/PointCloud2", on_skeleton)
    player.wait_for_node(60.0)
    ...  player.keypoints[v].publish(msg); player.spin_until(t_next)
    player.close()
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

__all__ = ["StreamPlayer", "ros_environment", "start_lifter_node"]


def ros_environment() -> None:
    """A ROS domain of this process's own (unless ``ROS_DOMAIN_ID`` is set) and discovery on loopback."""
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def start_lifter_node(cams: Sequence[Any], workdir: Path, prefix: str, *, params: Sequence[str] = (),
                      camera_info: bool = False, stdout: IO[Any] | int | None = None,
                      stderr: IO[Any] | int | None = None) -> subprocess.Popen:
    """``lifter_node`` as a process: ``cams`` saved as ``workdir/rig.yaml``, keypoint clouds on
    ``<prefix>/<cam>/keypoints`` (reliable), skeletons on ``<prefix>/skeletons``, diagnostics off unless
    ``params`` (``name:=value`` strings) say otherwise; with ``camera_info``, ``<prefix>/<cam>/info`` too."""
    from rumpl_ros.geometry.calibration import save_cameras_yaml

    save_cameras_yaml(list(cams), workdir / "rig.yaml")
    args = ["--ros-args", "-p", f"cameras:=[{','.join(c.name for c in cams)}]",
            "-p", f"calibration_file:={workdir / 'rig.yaml'}", "-p", "keypoints_qos:=reliable",
            "-p", f"output.skeletons_topic:={prefix}/skeletons", "-p", "diagnostics_period_s:=0.0"]
    for p in params:
        args += ["-p", p]
    for c in cams:
        args += ["-p", f"{c.name}.keypoints_topic:={prefix}/{c.name}/keypoints", "-p",
                 f"{c.name}.format:=keypoints_cloud"]
        if camera_info:
            args += ["-p", f"{c.name}.camera_info_topic:={prefix}/{c.name}/info"]
    return subprocess.Popen([sys.executable, "-m", "rumpl_ros.cli.lifter_node", *args], env=dict(os.environ),
                            stdout=stdout, stderr=stderr)


class StreamPlayer:
    """A player node (rclpy initialised here): one reliable keypoint-cloud publisher per camera, optional
    camera_info publishers, subscriptions, and a single-threaded executor to spin between frames.

    Attributes:
        factory: the rclpy message factory.
        node: the player's rclpy node.
        keypoints: one ``PointCloud2`` publisher per camera (``<prefix>/<cam>/keypoints``).
        infos: one ``CameraInfo`` publisher per camera (``<prefix>/<cam>/info``), or empty.
    """

    def __init__(self, name: str, cams: Sequence[Any], prefix: str, *, camera_info: bool = False,
                 depth: int = 100) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from msg_adapters import RclpyTypes

        rclpy.init()
        self.factory = RclpyTypes()
        self.qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.node = rclpy.create_node(name)
        cloud = self.factory.message_class("sensor_msgs/msg/PointCloud2")
        self.keypoints = [self.node.create_publisher(cloud, f"{prefix}/{c.name}/keypoints", self.qos) for c in cams]
        info = self.factory.message_class("sensor_msgs/msg/CameraInfo")
        self.infos = [self.node.create_publisher(info, f"{prefix}/{c.name}/info", self.qos)
                      for c in cams] if camera_info else []
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def subscribe(self, topic: str, type_name: str, callback: Callable[[Any], None], depth: int | None = None) -> None:
        """Subscribe ``callback`` to ``topic`` (reliable, the publishers' depth; ``depth`` for a plain depth QoS)."""
        qos = self.qos if depth is None else depth
        self.node.create_subscription(self.factory.message_class(type_name), topic, callback, qos)

    def wait_for_node(self, timeout_s: float, settle_s: float = 1.0) -> bool:
        """Spin until every keypoint publisher has a subscriber (or ``timeout_s``), then sleep ``settle_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not all(p.get_subscription_count() for p in self.keypoints):
            self.executor.spin_once(timeout_sec=0.1)
        time.sleep(settle_s)
        return all(p.get_subscription_count() for p in self.keypoints)

    def spin_until(self, t_monotonic: float) -> None:
        """Handle callbacks until ``time.monotonic()`` reaches ``t_monotonic``."""
        while time.monotonic() < t_monotonic:
            self.executor.spin_once(timeout_sec=max(0.0, t_monotonic - time.monotonic()))

    def spin_for(self, seconds: float) -> None:
        """Handle callbacks for ``seconds`` (e.g. the last skeletons after the stream ends)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Destroy the player node and shut rclpy down."""
        import rclpy

        self.node.destroy_node()
        rclpy.shutdown()
