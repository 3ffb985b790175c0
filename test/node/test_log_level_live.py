"""A log level set at run time through the node's logger service reaches the project's Python loggers.

The lifter node runs in process over real rclpy; a client calls ``/lifter_node/set_logger_levels``
(``rcl_interfaces/srv/SetLoggerLevels``, what ``ros2 service call`` or rqt_logger_level send): DEBUG, then
WARN. Within a few seconds the ``rumpl`` Python loggers follow, and a DEBUG line of ``rumpl.session``
reaches ``/rosout`` as ``lifter_node.session``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import rclpy
from node_scenario import rig
from rcl_interfaces.msg import LoggerLevel
from rcl_interfaces.srv import SetLoggerLevels
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import LoggingSeverity
from rclpy.parameter import Parameter
from test_node_logging import RosoutListener

from rumpl_ros.bag.live import spinning
from rumpl_ros.geometry.calibration import save_cameras_yaml
from rumpl_ros.node import LifterNode


def _wait(condition: Any, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


def _set_level(client: Any, level: LoggingSeverity) -> None:
    request = SetLoggerLevels.Request(levels=[LoggerLevel(name="lifter_node", level=int(level))])
    future = client.call_async(request)
    assert _wait(future.done), "no answer from /lifter_node/set_logger_levels"
    assert all(r.successful for r in future.result().results), future.result()


def test_runtime_log_level_change_reaches_the_python_loggers(rclpy_context: Any, tmp_path: Path,
                                                             lifter_model_path: Path) -> None:
    cams = rig(2)
    save_cameras_yaml(cams, tmp_path / "rig.yaml")
    params = [Parameter("cameras", value=[c.name for c in cams]),
              Parameter("calibration_file", value=str(tmp_path / "rig.yaml")),
              Parameter("model_path", value=str(lifter_model_path)), Parameter("diagnostics_period_s", value=0.0)]
    for c in cams:
        params += [Parameter(f"{c.name}.keypoints_topic", value=f"/rumpl_level/{c.name}/keypoints"),
                   Parameter(f"{c.name}.format", value="keypoints_cloud")]
    listener = RosoutListener(rclpy_context)
    node = LifterNode(context=rclpy_context, parameter_overrides=params)
    caller = rclpy.create_node("rumpl_level_caller", context=rclpy_context)
    client = caller.create_client(SetLoggerLevels, "/lifter_node/set_logger_levels")
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(caller)
    python = logging.getLogger("rumpl.session")
    try:
        with spinning(executor):
            assert client.wait_for_service(timeout_sec=10.0)
            assert python.isEnabledFor(logging.INFO) and not python.isEnabledFor(logging.DEBUG)
            _set_level(client, LoggingSeverity.DEBUG)
            assert _wait(lambda: python.isEnabledFor(logging.DEBUG)), "the Python loggers did not follow DEBUG"
            python.debug("a debug line after the level change")
            line = listener.wait_for("lifter_node.session", "a debug line after the level change")
            assert line is not None and line.level == int(LoggingSeverity.DEBUG)
            _set_level(client, LoggingSeverity.WARN)
            assert _wait(lambda: not python.isEnabledFor(logging.INFO)), "the Python loggers did not follow WARN"
            assert python.isEnabledFor(logging.WARNING)
    finally:
        node.destroy_node()
        caller.destroy_node()
        listener.close()
    assert logging.getLogger("rumpl").handlers == [] or all(
        type(h).__name__ != "RosLogHandler" for h in logging.getLogger("rumpl").handlers)
