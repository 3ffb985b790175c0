"""``lifter_node`` as its own process, under fault load, stopped at random moments: always status 0, no traceback.

The test process publishes keypoints and camera_info of two cameras at 30 Hz with faults: cam1
goes silent and comes back (its publishers destroyed and created again, so the node's
subscriptions lose and regain their match), and cam0's camera_info switches resolution
(1280x720 <-> 640x360, the intrinsics scaled with it). Node processes are stopped by SIGINT or
SIGTERM after a random delay, some started with SIGINT ignored (as a shell's ``cmd &`` starts
them). A stop used to crash the node (segmentation fault in ``Subscription.destroy``): rclpy's
signal handler shut the context down from its own thread while the main thread, woken by the
same signal, destroyed the node's subscriptions. The node now handles the signals itself
(``rumpl_ros.stop_signals``) and tears down in one thread.

The schedule is random on purpose (it is printed with each failure, with its seed).
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from node_scenario import camera_info_msg, known_motion, rig
from rclpy.qos import QoSProfile, ReliabilityPolicy

from msg_adapters import RclpyTypes, detections2d_to_keypoints_cloud
from rumpl_ros.geometry import Camera, project_points_world
from rumpl_ros.geometry.calibration import save_cameras_yaml
from rumpl_ros.types import Detections2D

#: Node processes stopped, how many run at once, the latest stop after one is up (s).
RUNS, AT_ONCE, MAX_DELAY_S = 6, 3, 2.5
#: The node's command line (``python -m rumpl_ros.cli.lifter_node``, as ``lifter_node`` runs it).
NODE_COMMAND = [sys.executable, "-m", "rumpl_ros.cli.lifter_node"]
#: The node's log line once it is built, before it spins.
READY = "publishing skeletons on"
TOPIC_ROOT = "/rumpl_fault_test"
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _half_resolution(cam: Camera) -> Camera:
    """The same camera at half the image size (intrinsics halved), as a camera driver mode change gives."""
    K = cam.K.copy()
    K[:2] *= 0.5
    return Camera(cam.name, K, cam.D, (cam.image_size[0] // 2, cam.image_size[1] // 2), R=cam.R, t=cam.t,
                  frame_id=cam.frame_id)


class FaultyCameras:
    """Publishes two cameras from a thread: cam1 silent for 0.4 s of every 1.2 s, cam0 changing resolution."""

    def __init__(self, context: Any, cams: list[Camera]) -> None:
        self.node = rclpy.create_node("rumpl_fault_cameras", context=context)
        self.factory = RclpyTypes()
        self.cams = cams
        self.half = _half_resolution(cams[0])
        self.motion = known_motion(300)
        self.pubs: dict[str, tuple[Any, Any]] = {c.name: self._publishers(c.name) for c in cams}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="fault-cameras", daemon=True)

    def _publishers(self, name: str) -> tuple[Any, Any]:
        kp = self.node.create_publisher(self.factory.message_class("sensor_msgs/msg/PointCloud2"),
                                        f"{TOPIC_ROOT}/{name}/keypoints", QOS)
        info = self.node.create_publisher(self.factory.message_class("sensor_msgs/msg/CameraInfo"),
                                          f"{TOPIC_ROOT}/{name}/camera_info", QOS)
        return kp, info

    def _run(self) -> None:
        rng = np.random.default_rng(0)
        t0, frame = time.monotonic(), 0
        while not self.stop.wait(1 / 30):
            phase = (time.monotonic() - t0) % 1.2
            silent = 0.4 <= phase < 0.8
            name1 = self.cams[1].name
            if silent and self.pubs.get(name1) is not None:  # cam1 goes away ...
                for pub in self.pubs[name1]:
                    self.node.destroy_publisher(pub)
                self.pubs[name1] = None
            elif not silent and self.pubs.get(name1) is None:  # ... and comes back
                self.pubs[name1] = self._publishers(name1)
            stamp = self.node.get_clock().now().nanoseconds
            joints = self.motion[frame % len(self.motion)]
            for i, cam in enumerate(self.cams):
                pubs = self.pubs.get(cam.name)
                if pubs is None:
                    continue
                if i == 0 and phase >= 0.6:
                    cam = self.half
                px = project_points_world(cam, joints)[0] + rng.normal(0, 1.0, (17, 2))
                det = Detections2D(stamp, cam.frame_id, px[None], np.full((1, 17), 0.9))
                pubs[1].publish(camera_info_msg(self.factory, cam, stamp))
                pubs[0].publish(detections2d_to_keypoints_cloud(det, self.factory))
            frame += 1

    def __enter__(self) -> FaultyCameras:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5.0)
        self.node.destroy_node()


def _node_args(tmp_path: Path, cams: list[Camera], index: int) -> list[str]:
    args = ["--ros-args", "-r", f"__node:=lifter_node_fault_{index}",
            "-p", f"cameras:=[{','.join(c.name for c in cams)}]",
            "-p", f"calibration_file:={tmp_path / 'rig.yaml'}", "-p", "diagnostics_period_s:=0.01"]
    for c in cams:
        args += ["-p", f"{c.name}.keypoints_topic:={TOPIC_ROOT}/{c.name}/keypoints",
                 "-p", f"{c.name}.camera_info_topic:={TOPIC_ROOT}/{c.name}/camera_info",
                 "-p", f"{c.name}.format:=keypoints_cloud"]
    return args


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # what a shell does for `cmd &`


def _stop_once(args: list[str], sig: signal.Signals, delay_s: float, sigint_ignored: bool) -> tuple[int, str]:
    """Start the node, wait until it is up, wait ``delay_s``, send ``sig``; (exit status, output)."""
    proc = subprocess.Popen([*NODE_COMMAND, *args], env=dict(os.environ), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_ignore_sigint if sigint_ignored else None)
    lines: list[str] = []
    up = threading.Event()

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)
            if READY in line:
                up.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        if not up.wait(timeout=90.0):
            return -1000, "the node did not come up within 90 s:\n" + "".join(lines)
        time.sleep(delay_s)
        if proc.poll() is not None:
            return -1001, "the node stopped by itself:\n" + "".join(lines)
        proc.send_signal(sig)
        proc.wait(timeout=20.0)
    except subprocess.TimeoutExpired:
        return -1002, f"the node did not stop within 20 s of {sig.name}:\n" + "".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(timeout=5.0)
    return proc.returncode, "".join(lines)


def test_node_stops_cleanly_under_fault_load_at_random_moments(rclpy_context: Any, tmp_path: Path) -> None:
    cams = rig(2)
    save_cameras_yaml(cams, tmp_path / "rig.yaml")
    seed = int.from_bytes(os.urandom(4), "little")
    rng = random.Random(seed)
    plan = [(rng.choice([signal.SIGINT, signal.SIGTERM]), rng.uniform(0.0, MAX_DELAY_S), rng.random() < 0.25)
            for _ in range(RUNS)]
    with FaultyCameras(rclpy_context, cams), ThreadPoolExecutor(max_workers=AT_ONCE) as pool:
        results = list(pool.map(lambda job: _stop_once(_node_args(tmp_path, cams, job[0]), *job[1]),
                                enumerate(plan)))
    failures = []
    for (sig, delay, ignored), (rc, out) in zip(plan, results, strict=True):
        if rc != 0 or "Traceback" in out or "Segmentation" in out:
            failures.append(f"--- {sig.name} {delay:.2f} s after start-up"
                            f"{' (SIGINT ignored on entry)' if ignored else ''}: exit status {rc}\n{out}")
    assert not failures, f"seed {seed}: {len(failures)} of {RUNS} stops failed\n" + "\n".join(failures)
