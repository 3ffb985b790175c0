"""The project's Python loggers (``rumpl.*``) go through the node's ROS logger.

In process, with a plain rclpy node: a warning and an INFO line of ``rumpl.session`` reach
``/rosout`` (``rcl_interfaces/msg/Log``) as ``<node>.session`` with their severities, DEBUG
stays below the node's level, and the ``rumpl`` logger is put back when the handler goes.
``lifter_node`` as a real process: the session's INFO and WARN lines (a valid and an
uncalibrated camera_info) are printed in the ROS console format (severity, time, logger name)
and reach ``/rosout``; with ``--ros-args --log-level warn`` the INFO lines are gone.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import rclpy
from node_scenario import camera_info_msg, rig
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import LoggingSeverity
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from msg_adapters import RclpyTypes
from rumpl_ros.geometry.calibration import save_cameras_yaml
from rumpl_ros.node import RosLogHandler

Log = pytest.importorskip("rcl_interfaces.msg").Log

#: /rosout as rcl publishes it (reliable, transient local): a late subscriber still gets recent lines.
ROSOUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


class RosoutListener:
    """Collects ``/rosout`` messages on its own executor thread."""

    def __init__(self, context: Any) -> None:
        self.node = rclpy.create_node("rumpl_rosout_listener", context=context)
        self.logs: list[Any] = []
        self.node.create_subscription(Log, "/rosout", self.logs.append, ROSOUT_QOS)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def wait_for(self, name: str, text: str, timeout_s: float = 20.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for log in list(self.logs):
                if log.name == name and text in log.msg:
                    return log
            time.sleep(0.05)
        return None

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=5.0)
        self.node.destroy_node()


def test_python_log_records_reach_rosout_with_severity(rclpy_context: Any) -> None:
    source = rclpy.create_node("rumpl_log_source", context=rclpy_context)
    listener = RosoutListener(rclpy_context)
    root = logging.getLogger("rumpl")
    before = (root.level, root.propagate, list(root.handlers))
    try:
        handler = RosLogHandler.install(source)
        assert root.getEffectiveLevel() == logging.INFO and not root.propagate  # the node logger's level
        log = logging.getLogger("rumpl.session")
        log.warning("camera %r: a test warning", "cam9")
        log.info("a test info line")
        log.debug("a test debug line")
        warn = listener.wait_for("rumpl_log_source.session", "camera 'cam9': a test warning")
        info = listener.wait_for("rumpl_log_source.session", "a test info line")
        assert warn is not None and warn.level == int(LoggingSeverity.WARN), [(m.name, m.msg) for m in listener.logs]
        assert info is not None and info.level == int(LoggingSeverity.INFO)
        assert not any("a test debug line" in m.msg for m in listener.logs)
        handler.remove()
        assert (root.level, root.propagate, list(root.handlers)) == before
        handler.remove()  # a second call does nothing
    finally:
        listener.close()
        source.destroy_node()


def test_python_log_level_follows_the_node_logger(rclpy_context: Any) -> None:
    source = rclpy.create_node("rumpl_quiet_source", context=rclpy_context)
    source.get_logger().set_level(LoggingSeverity.WARN)
    handler = RosLogHandler.install(source)
    try:
        root = logging.getLogger("rumpl")
        assert root.isEnabledFor(logging.WARNING) and not root.isEnabledFor(logging.INFO)
    finally:
        handler.remove()
        source.destroy_node()


# ---------------------------------------------------------------------- lifter_node as a process
#: rcutils' default console format: ``[SEVERITY] [seconds.nanoseconds] [logger name]: message``.
CONSOLE = re.compile(r"^\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[\d+\.\d+\] \[([\w.]+)\]: (.*)$")
INFO_TEXT = "camera 'cam0': calibration"
WARN_TEXT = "camera 'cam1': invalid camera_info"


def _start_node(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, list[str]]:
    cams = rig(2)
    save_cameras_yaml(cams, tmp_path / "rig.yaml")
    args = ["--ros-args", "-p", "cameras:=[cam0,cam1]", "-p", f"calibration_file:={tmp_path / 'rig.yaml'}",
            "-p", "diagnostics_period_s:=0.0", *extra]
    for c in cams:
        args += ["-p", f"{c.name}.keypoints_topic:=/rumpl_log_test/{c.name}/keypoints",
                 "-p", f"{c.name}.format:=keypoints_cloud",
                 "-p", f"{c.name}.camera_info_topic:=/rumpl_log_test/{c.name}/camera_info"]
    env = dict(os.environ, RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("RCUTILS_CONSOLE_OUTPUT_FORMAT", None)
    proc = subprocess.Popen([sys.executable, "-m", "rumpl_ros.cli.lifter_node", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)

    threading.Thread(target=read, daemon=True).start()
    return proc, lines


def _run_with_camera_infos(tmp_path: Path, context: Any, *extra: str) -> tuple[list[str], RosoutListener]:
    """Start the node, publish a valid camera_info for cam0 and an uncalibrated one (k = 0) for cam1
    until the node logs the warning (or 90 s pass), stop it; its output lines and the /rosout listener."""
    listener = RosoutListener(context)
    node = rclpy.create_node("rumpl_log_test_player", context=context)
    factory = RclpyTypes()
    info_type = factory.message_class("sensor_msgs/msg/CameraInfo")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {c: node.create_publisher(info_type, f"/rumpl_log_test/{c}/camera_info", qos) for c in ("cam0", "cam1")}
    cams = rig(2)
    good = camera_info_msg(factory, cams[0], 1_000_000_000)
    bad = camera_info_msg(factory, cams[1], 1_000_000_000)
    bad.k = [0.0] * 9
    proc, lines = _start_node(tmp_path, *extra)
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and proc.poll() is None:
            pubs["cam0"].publish(good)
            pubs["cam1"].publish(bad)
            if any(WARN_TEXT in line for line in lines):
                break
            time.sleep(0.2)
        time.sleep(0.5)  # the INFO line, when printed, comes with it
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=30)
        node.destroy_node()
    time.sleep(0.2)  # the reader thread takes the last lines
    return list(lines), listener


def _console(lines: list[str], text: str) -> list[tuple[str, str]]:
    found = []
    for line in lines:
        m = CONSOLE.match(line.rstrip("\n"))
        if m and text in m.group(3):
            found.append((m.group(1), m.group(2)))
    return found


def test_lifter_node_session_lines_in_ros_format_and_on_rosout(tmp_path: Path, rclpy_context: Any) -> None:
    lines, listener = _run_with_camera_infos(tmp_path, rclpy_context)
    try:
        out = "".join(lines)
        assert _console(lines, WARN_TEXT) == [("WARN", "lifter_node.session")], out
        assert _console(lines, INFO_TEXT) == [("INFO", "lifter_node.session")], out
        assert "Traceback" not in out, out
        log = listener.wait_for("lifter_node.session", WARN_TEXT, timeout_s=5.0)
        assert log is not None and log.level == int(LoggingSeverity.WARN)
        assert listener.wait_for("lifter_node.session", INFO_TEXT, timeout_s=1.0) is not None
    finally:
        listener.close()


def test_lifter_node_log_level_warn_hides_info(tmp_path: Path, rclpy_context: Any) -> None:
    lines, listener = _run_with_camera_infos(tmp_path, rclpy_context, "--log-level", "warn")
    listener.close()
    out = "".join(lines)
    assert _console(lines, WARN_TEXT) == [("WARN", "lifter_node.session")], out
    assert not _console(lines, INFO_TEXT) and INFO_TEXT not in out, out
    assert "lifter model:" not in out  # the node's own INFO lines too
