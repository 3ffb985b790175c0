"""``rumpl record`` and ``rumpl play`` as real processes, stopped by signals: status 0, no traceback, data kept.

The test publishes numbered ``std_msgs/String`` messages at 50 Hz on a topic that ``rumpl record``
records. SIGTERM (and SIGINT, also when the process started with SIGINT ignored, as a
shell's ``cmd &`` starts it) ends the recording with a complete file holding every message;
SIGKILL after about 3 s leaves a file without its footer that the bag reader still reads,
with at least every message older than 1.5 s (the recorder syncs about every second).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from rumpl_ros.bag import BagReader
from rumpl_ros.bag.recovery import has_footer

TOPIC = "/rumpl_record_test/chatter"
RUMPL = [sys.executable, "-m", "rumpl_ros.cli.main"]


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # what a shell does for `cmd &`


class _Process:
    """A ``rumpl`` subprocess whose merged output is collected by a thread."""

    def __init__(self, args: list[str], *, sigint_ignored: bool = False) -> None:
        self.proc = subprocess.Popen([*RUMPL, *args], env=dict(os.environ), stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True,
                                     preexec_fn=_ignore_sigint if sigint_ignored else None)
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def wait_for(self, text: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while text not in self.output:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                pytest.fail(f"no {text!r} in the output (exit status {self.proc.returncode}):\n{self.output}")
            time.sleep(0.05)

    def stop(self, sig: signal.Signals, timeout_s: float = 20.0) -> int:
        self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"did not stop within {timeout_s:g} s of {sig.name}:\n{self.output}")
        self._thread.join(timeout=5.0)
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._thread.join(timeout=5.0)


class _Talker:
    """Publishes ``message <i>`` on :data:`TOPIC` at 50 Hz from a thread, keeping each send time."""

    def __init__(self, context: Any) -> None:
        from std_msgs.msg import String

        self.node = rclpy.create_node("rumpl_record_test_talker", context=context)
        self.pub = self.node.create_publisher(String, TOPIC, QoSProfile(depth=100,
                                                                         reliability=ReliabilityPolicy.RELIABLE))
        self.cls = String
        self.sent: list[float] = []  # monotonic send time of message i
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def wait_matched(self, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the recorder never subscribed"
            time.sleep(0.05)
        time.sleep(0.3)  # (discovery completes on the recorder's side too)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.pub.publish(self.cls(data=f"message {len(self.sent)}"))
            self.sent.append(time.monotonic())

    def halt(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()


def _recorded(path: Path) -> tuple[list[str], BagReader]:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    reader = BagReader(path)
    with reader:
        texts = [deserialize_message(m.raw, String).data for m in reader.messages([TOPIC])]
    return texts, reader


def _numbered(n: int) -> list[str]:
    return [f"message {i}" for i in range(n)]


@pytest.mark.parametrize(("sig", "sigint_ignored"), [(signal.SIGTERM, False), (signal.SIGINT, True)],
                         ids=["SIGTERM", "SIGINT-ignored-on-entry"])
def test_record_stops_on_signal_with_a_complete_file(rclpy_context: Any, tmp_path: Path, sig: signal.Signals,
                                                     sigint_ignored: bool) -> None:
    out = tmp_path / "rec.mcap"
    talker = _Talker(rclpy_context)
    rec = _Process(["record", "-o", str(out), TOPIC], sigint_ignored=sigint_ignored)
    try:
        rec.wait_for("recording")
        talker.wait_matched()
        talker.start()
        time.sleep(1.5)
    finally:
        talker.halt()
    time.sleep(0.3)  # the last messages arrive
    rc = rec.stop(sig)
    assert rc == 0, f"exit status {rc} after {sig.name}:\n{rec.output}"
    assert "Traceback" not in rec.output, rec.output
    assert f"stopped by {sig.name}" in rec.output
    texts, reader = _recorded(out)
    assert has_footer(out) and reader.recovered is None
    assert texts == _numbered(len(talker.sent)) and len(texts) > 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.mcap"]


def test_killed_recording_is_readable_up_to_the_last_second(rclpy_context: Any, tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    talker = _Talker(rclpy_context)
    rec = _Process(["record", "-o", str(out), TOPIC])
    try:
        rec.wait_for("recording")
        talker.wait_matched()
        talker.start()
        time.sleep(3.0)
        killed_at = time.monotonic()
        rec.proc.send_signal(signal.SIGKILL)
        rec.proc.wait(timeout=10.0)
    finally:
        talker.halt()
        rec.kill()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.mcap"]  # no staging file: the file itself
    texts, reader = _recorded(out)
    assert reader.recovered is not None and reader.recovered.messages == len(texts)
    older = sum(t < killed_at - 1.5 for t in talker.sent)
    assert len(texts) >= older > 50, f"{len(texts)} recovered, {older} sent more than 1.5 s before the kill"
    assert texts == _numbered(len(texts))


@pytest.mark.parametrize(("sig", "sigint_ignored"), [(signal.SIGTERM, False), (signal.SIGINT, True)],
                         ids=["SIGTERM", "SIGINT-ignored-on-entry"])
def test_play_stops_on_signal_cleanly(small_bag: Path, sig: signal.Signals, sigint_ignored: bool) -> None:
    play = _Process(["play", str(small_bag), "--loop", "--wait-subscribers", "0"], sigint_ignored=sigint_ignored)
    play.wait_for("playing")
    time.sleep(0.5)
    rc = play.stop(sig)
    assert rc == 0, f"exit status {rc} after {sig.name}:\n{play.output}"
    assert "Traceback" not in play.output, play.output
    assert f"stopped by {sig.name}" in play.output


@pytest.mark.parametrize(("command", "sig"), [("record", signal.SIGTERM), ("play", signal.SIGINT)],
                         ids=["record-SIGTERM", "play-SIGINT"])
def test_stop_signal_during_start_up_ends_cleanly(small_bag: Path, tmp_path: Path, command: str,
                                                 sig: signal.Signals) -> None:
    """A signal while ``rumpl`` still imports its subcommands (seconds) is kept: the command ends at once, status 0."""
    args = ["record", "-o", str(tmp_path / "rec.mcap"), TOPIC] if command == "record" else ["play", str(small_bag)]
    proc = _Process(args)
    time.sleep(0.3)
    rc = proc.stop(sig)
    assert rc == 0, f"exit status {rc} after {sig.name}:\n{proc.output}"
    assert "Traceback" not in proc.output, proc.output
    if command == "record":
        texts, reader = _recorded(tmp_path / "rec.mcap")
        assert texts == [] and reader.recovered is None
