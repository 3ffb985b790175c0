"""Entry point of ``lifter_node``: a stop signal that lands during start-up ends it quietly.

Importing the node (rclpy, torch) takes seconds, and rclpy installs its own SIGINT / SIGTERM
handlers only once it is initialised. A launch file or process manager that stops the node in
that window would otherwise get a KeyboardInterrupt traceback (SIGINT) or a kill by signal
(SIGTERM). Here either ends the process with status 0 and one line on stderr.
"""

from __future__ import annotations

import os
import re
import signal
import sys
from types import FrameType


class _StopSignalError(Exception):
    """A SIGINT or SIGTERM arrived before the node was initialised."""


def _request_stop(signum: int, frame: FrameType | None) -> None:
    raise _StopSignalError(signal.Signals(signum).name)


def main() -> int:
    """Import the node with stop signals caught, then hand over to :func:`rumpl_ros.node.main`."""
    stops = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, _request_stop) for s in stops}
    try:
        try:
            from rumpl_ros import node
        finally:  # (a signal that lands while the handlers are put back is caught below too)
            for s, handler in previous.items():
                signal.signal(s, handler)
    except _StopSignalError as stop:
        print(f"lifter_node: {stop} during start-up; stopped before running", file=sys.stderr)
        return 0
    problem = ros_arguments_problem(sys.argv)
    if problem is not None:  # a missing or malformed parameters file, an unknown ROS argument, ...
        print(f"lifter_node: {problem}", file=sys.stderr)
        return 2
    return node.main()


def ros_arguments_problem(argv: list[str]) -> str | None:
    """What is wrong with the ROS arguments of ``argv`` (``--ros-args ...``), in one line; None when nothing is.

    rcl parses them, parameter files included, in ``rclpy.init``; there a missing or malformed
    file ends in an ``RCLError`` traceback after an error line of rcl's own. The same parser
    run first through ``rclpy.utilities.remove_ros_args`` (which logs nothing) says what is
    wrong, and this names the file and the reason without rcl's source locations.
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as impl
    from rclpy.utilities import remove_ros_args

    try:
        remove_ros_args(argv)
    except impl.UnknownROSArgsError as exc:
        return f"unknown ROS argument(s) {exc}"
    except impl.RCLError as exc:  # (RCLInvalidROSArgsError is one)
        text = re.sub(r",? at \S+:\d+", "", str(exc)).removeprefix("Failed to parse ROS arguments: ").strip()
        match = re.match(r"Couldn't parse params file: '--params-file (.*)'\. Error: (.*)$", text)
        if match is None:
            return f"bad ROS arguments: {text}"
        path, reason = match.groups()
        if not os.path.exists(path):
            return f"parameters file {path}: no such file"
        if not os.path.isfile(path) or not os.access(path, os.R_OK):
            return f"parameters file {path}: not a readable file"
        return (f"parameters file {path} is malformed: {reason} (expected <node name>: ros__parameters: "
                f"<name>: <value>, see config/lifter.yaml)")
    return None


if __name__ == "__main__":
    sys.exit(main())
