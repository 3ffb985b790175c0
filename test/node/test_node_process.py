"""``lifter_node`` as its own process: a SIGTERM (what ``ros2 launch`` and process managers send)
or a SIGINT ends it cleanly, exit status 0 and no traceback: while it still imports, while it builds
the node, just after it is up, and while it spins.

The diagnostics timer at 500 Hz keeps the executor rebuilding its wait set, so a signal often
lands there: rclpy's handler shuts the context down and rcl then reports the shut-down
context as an error, which the node used to end on with a traceback (``RCLError``). A signal
just after start-up used to land while rclpy built its executor, whose half-built finaliser then
printed a traceback; one during the imports (seconds of torch and rclpy) raised a
KeyboardInterrupt traceback or killed the process (SIGTERM); one while the node created its
subscriptions shut the context down under it, so the node failed to start (exit 1, found by a
fresh-clone CI run).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from node_scenario import rig

from rumpl_ros.geometry.calibration import save_cameras_yaml
from rumpl_ros.node import STOPPED_DURING_START


def _start(tmp_path: Path) -> subprocess.Popen:
    cams = rig(2)
    save_cameras_yaml(cams, tmp_path / "rig.yaml")
    args = ["--ros-args", "-p", f"cameras:=[{','.join(c.name for c in cams)}]",
            "-p", f"calibration_file:={tmp_path / 'rig.yaml'}", "-p", "diagnostics_period_s:=0.002"]  # fmt: skip
    for c in cams:
        args += ["-p", f"{c.name}.keypoints_topic:=/rumpl_signal_test/{c.name}/keypoints",
                 "-p", f"{c.name}.format:=keypoints_cloud"]
    return subprocess.Popen([sys.executable, "-m", "rumpl_ros.cli.lifter_node", *args], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


#: The node's log line once it is built (after rclpy's signal handlers are installed), before it spins.
READY = "publishing skeletons on"
#: Its first log line, while it builds the node (before the subscriptions and timers).
BUILDING = "lifter model:"


def _read_lines(proc: subprocess.Popen, lines: list[str], marker: str | None, seen: threading.Event) -> None:
    for line in proc.stdout:  # until the process closes its output
        lines.append(line)
        if marker is not None and marker in line:
            seen.set()


#: When each signal is sent: (None, seconds after the process starts, while it still imports torch
#: and rclpy), or (a log line, seconds after the node logs it).
MOMENTS = [(None, 1.5), (BUILDING, 0.0), (READY, 0.0), (READY, 0.7)]


def _stop_at(tmp_path: Path, sig: signal.Signals, marker: str | None, delay_s: float) -> str:
    proc = _start(tmp_path)
    lines: list[str] = []
    seen = threading.Event()
    reader = threading.Thread(target=_read_lines, args=(proc, lines, marker, seen), daemon=True)
    reader.start()
    if marker is not None and not seen.wait(timeout=90.0):  # (a cold start, e.g. a fresh venv, takes seconds)
        proc.kill()
        reader.join(timeout=5.0)
        pytest.fail(f"the node did not log {marker!r} within 90 s:\n" + "".join(lines))
    time.sleep(delay_s)
    assert proc.poll() is None, "the node stopped by itself:\n" + "".join(lines)
    proc.send_signal(sig)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        reader.join(timeout=5.0)
        pytest.fail(f"the node did not stop within 20 s of {sig.name}:\n" + "".join(lines))
    reader.join(timeout=5.0)
    out = "".join(lines)
    assert proc.returncode == 0, f"exit status {proc.returncode} after {sig.name}:\n{out}"
    assert "Traceback" not in out, f"traceback after {sig.name}:\n{out}"
    return out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_ends_the_node_cleanly(sig: signal.Signals, tmp_path: Path) -> None:
    outputs = [_stop_at(tmp_path, sig, *moment) for moment in MOMENTS]
    assert all(BUILDING in out for out in outputs[1:])  # it had started and logged
    # While the node is built (or, on a fast machine, just after): it says it stopped, or it was up.
    assert READY in outputs[1] or STOPPED_DURING_START in outputs[1]
    early = outputs[0]  # while it imports: the entry point says so with the signal's name
    assert READY in early or f"{sig.name} during start-up" in early or STOPPED_DURING_START in early
