"""Real rclpy over Fast DDS on loopback: a CameraInfo goes from one node to another.

Checks that the PyPI ROS 2 wheels give a working middleware in this venv, and
that the test-run isolation from ``test/conftest.py`` (domain id, localhost
discovery) lets nodes in one process, and in two processes, find each other.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo

TOPIC = "rumpl_test/camera_info"
TIMEOUT_S = 8.0


def _camera_info() -> CameraInfo:
    msg = CameraInfo()
    msg.header.stamp.sec = 1_700_000_000
    msg.header.stamp.nanosec = 123_456_789
    msg.header.frame_id = "cam0_optical"
    msg.height = 480
    msg.width = 640
    msg.distortion_model = "plumb_bob"
    msg.d = [0.1, -0.05, 0.001, 0.002, 0.0]
    msg.k = [500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [500.0, 0.0, 320.0, 0.0, 0.0, 510.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    msg.binning_x = 1
    msg.binning_y = 2
    msg.roi.x_offset = 10
    msg.roi.y_offset = 20
    msg.roi.width = 300
    msg.roi.height = 200
    msg.roi.do_rectify = True
    return msg


def _fields(msg: CameraInfo) -> dict[str, Any]:
    return {
        "stamp": (msg.header.stamp.sec, msg.header.stamp.nanosec),
        "frame_id": msg.header.frame_id,
        "size": (msg.height, msg.width),
        "distortion_model": msg.distortion_model,
        "d": list(msg.d),
        "k": list(msg.k),
        "r": list(msg.r),
        "p": list(msg.p),
        "binning": (msg.binning_x, msg.binning_y),
        "roi": (msg.roi.x_offset, msg.roi.y_offset, msg.roi.width, msg.roi.height, msg.roi.do_rectify),
    }


def _qos() -> QoSProfile:
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _spin_until(executor: SingleThreadedExecutor, done, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def test_camera_info_between_two_nodes(rclpy_context: Any) -> None:
    sent = _camera_info()
    received: list[CameraInfo] = []
    publisher_node = rclpy.create_node("rumpl_test_publisher", context=rclpy_context)
    subscriber_node = rclpy.create_node("rumpl_test_subscriber", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    try:
        subscriber_node.create_subscription(CameraInfo, TOPIC, received.append, _qos())
        publisher = publisher_node.create_publisher(CameraInfo, TOPIC, _qos())
        # Publish until discovery has matched the pair and one message arrives.
        publisher_node.create_timer(0.05, lambda: publisher.publish(sent))
        executor.add_node(publisher_node)
        executor.add_node(subscriber_node)
        _spin_until(executor, lambda: bool(received), TIMEOUT_S)
    finally:
        executor.shutdown()
        publisher_node.destroy_node()
        subscriber_node.destroy_node()

    assert received, f"no CameraInfo on {TOPIC} within {TIMEOUT_S} s"
    assert _fields(received[0]) == _fields(sent)


PUBLISHER_SCRIPT = textwrap.dedent(
    """
    import sys
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo

    rclpy.init()
    node = rclpy.create_node("rumpl_test_remote_publisher")
    pub = node.create_publisher(CameraInfo, sys.argv[1], QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    msg = CameraInfo()
    msg.header.frame_id = "remote_optical"
    msg.width = 1920
    msg.k = [float(i) for i in range(9)]
    def tick():
        msg.header.stamp.sec += 1
        pub.publish(msg)
    node.create_timer(0.05, tick)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    """
)


def test_camera_info_from_another_process(rclpy_context: Any) -> None:
    received: list[CameraInfo] = []
    node = rclpy.create_node("rumpl_test_remote_subscriber", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    # The child inherits ROS_DOMAIN_ID and the localhost discovery range from conftest.
    child = subprocess.Popen(
        [sys.executable, "-c", PUBLISHER_SCRIPT, TOPIC + "_remote"],
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        node.create_subscription(CameraInfo, TOPIC + "_remote", received.append, _qos())
        executor.add_node(node)
        _spin_until(executor, lambda: bool(received) or child.poll() is not None, TIMEOUT_S)
    finally:
        executor.shutdown()
        node.destroy_node()
        child.terminate()
        try:
            output, _ = child.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            child.kill()
            output, _ = child.communicate()

    assert received, f"no CameraInfo from the publisher process within {TIMEOUT_S} s; its output:\n{output}"
    msg = received[0]
    assert msg.header.frame_id == "remote_optical"
    assert msg.width == 1920
    assert list(msg.k) == [float(i) for i in range(9)]
    assert msg.header.stamp.sec >= 1
