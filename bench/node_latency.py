#!/usr/bin/env python3
"""Live node latency: 4 cameras at 30 Hz into ``lifter_node`` over Fast DDS.

Starts ``lifter_node`` in its own process, publishes camera_info and
structured keypoint clouds for N cameras (a CMU test-subject motion through a
fixed rig, 2D noise from the synthetic error model) and receives the skeletons.
Reports the latency from publishing the *last* camera message of a set to
receiving its skeleton (p50 / p99), its ratio to the lifter-only time measured
in this run (``Lifter.lift`` on the same inputs), and dropped sets.

    python bench/node_latency.py [--cameras 4] [--fps 30] [--seconds 30] [--model M]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_block import Report, write_block
from docs_block import stamp as docs_stamp


def _scene(num_cams: int, frames: int, seed: int):
    from rumpl_ros.synth import motion, scene
    from rumpl_ros.synth.noise import ErrorModelConfig, corrupt_keypoints

    motions = motion.load_cmu_corpus(None, subjects=motion.split_subjects().test, target_fps=30,
                                     cache_dir=".cache/motion")
    poses = np.concatenate([m.joints_world_m for m in motions])
    rng = np.random.default_rng(seed)
    start = int(rng.integers(0, max(1, len(poses) - frames)))
    joints = np.resize(poses[start:start + frames], (frames, 17, 3)).astype(np.float64)
    joints[..., :2] -= joints[:, :, :2].mean(axis=(0, 1))
    rig = scene.sample_rig(rng, scene.SceneConfig(), np.array([num_cams]), joints[:1].mean(axis=1))
    rig_f = type(rig)(*[np.repeat(a, frames, axis=0) for a in rig])
    px, depth = scene.project_batch(rig_f, joints)
    noisy, conf = corrupt_keypoints(rng, px, depth, rig_f.image_wh, rig_f.view_mask, joints, rig_f,
                                    ErrorModelConfig())
    return scene.rig_to_cameras(rig, 0), joints, noisy, conf


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cameras", type=int, default=4, help="number of cameras")
    ap.add_argument("--fps", type=float, default=30.0, help="frame rate per camera")
    ap.add_argument("--seconds", type=float, default=30.0, help="duration of the stream")
    ap.add_argument("--model", default="", help="TorchScript model ('' = shipped default)")
    ap.add_argument("--seed", type=int, default=0, help="scene seed")
    ap.add_argument("--write-docs", nargs="+", default=[], metavar="FILE",
                    help="fill the <!-- latency:begin --> ... <!-- latency:end --> block of these files")
    args = ap.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from msg_adapters import RclpyTypes, detections2d_to_keypoints_cloud
    from rumpl_ros.geometry.calibration import save_cameras_yaml
    from rumpl_ros.model.runtime import Lifter, PersonViews
    from rumpl_ros.types import Detections2D

    frames = int(args.seconds * args.fps)
    cams, _joints, px, conf = _scene(args.cameras, frames, args.seed)
    tmp = Path(tempfile.mkdtemp())
    save_cameras_yaml(cams, tmp / "rig.yaml")
    node_args = ["--ros-args", "-p", f"cameras:=[{','.join(c.name for c in cams)}]",
                 "-p", f"calibration_file:={tmp / 'rig.yaml'}", "-p", "keypoints_qos:=reliable",
                 "-p", "output.skeletons_topic:=/bench/skeletons", "-p", "diagnostics_period_s:=0.0"]
    if args.model:
        node_args += ["-p", f"model_path:={args.model}"]
    for c in cams:
        node_args += ["-p", f"{c.name}.keypoints_topic:=/bench/{c.name}/keypoints", "-p",
                      f"{c.name}.format:=keypoints_cloud"]
    node = subprocess.Popen([sys.executable, "-m", "rumpl_ros.cli.lifter_node", *node_args], env=dict(os.environ))
    rclpy.init()
    factory = RclpyTypes()
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    bench = rclpy.create_node("rumpl_bench_player")
    pubs = [bench.create_publisher(factory.message_class("sensor_msgs/msg/PointCloud2"),
                                   f"/bench/{c.name}/keypoints", qos) for c in cams]
    sent_ns: dict[int, int] = {}
    latencies: list[float] = []

    def on_skeleton(msg) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if stamp in sent_ns:
            latencies.append((time.time_ns() - sent_ns.pop(stamp)) / 1e6)

    bench.create_subscription(factory.message_class("sensor_msgs/msg/PointCloud2"), "/bench/skeletons",
                              on_skeleton, qos)
    ex = SingleThreadedExecutor()
    ex.add_node(bench)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not all(p.get_subscription_count() for p in pubs):
        ex.spin_once(timeout_sec=0.1)
    time.sleep(1.0)
    period = 1.0 / args.fps
    t_next = time.monotonic()
    base_ns = time.time_ns()
    for f in range(frames):
        stamp = base_ns + int(f * period * 1e9)
        msgs = [detections2d_to_keypoints_cloud(Detections2D(stamp, c.frame_id, px[f, v][None], conf[f, v][None]),
                                                factory) for v, c in enumerate(cams)]
        for p, m in zip(pubs, msgs, strict=True):
            p.publish(m)
        sent_ns[stamp] = time.time_ns()
        t_next += period
        while time.monotonic() < t_next:
            ex.spin_once(timeout_sec=max(0.0, t_next - time.monotonic()))
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    node.terminate()
    node.wait(timeout=10)
    bench.destroy_node()
    rclpy.shutdown()

    lifter = Lifter(args.model or None, threads=1)
    persons = [PersonViews(cams, px[f], conf[f]) for f in range(min(frames, 300))]
    for p in persons[:20]:
        lifter.lift([p])
    t = []
    for p in persons:
        t0 = time.perf_counter()
        lifter.lift([p])
        t.append((time.perf_counter() - t0) * 1000)
    lat = np.asarray(latencies)
    lift_p50 = float(np.percentile(t, 50))
    report = Report()
    report(docs_stamp("python bench/node_latency.py " + " ".join(sys.argv[1:])))
    report()
    report(f"{args.cameras} cameras x {args.fps:.0f} Hz for {args.seconds:.0f} s: {frames} sets sent, "
          f"{len(lat)} skeletons received, {frames - len(lat)} dropped")
    if len(lat):
        p50, p99 = np.percentile(lat, 50), np.percentile(lat, 99)
        report(f"latency (last camera message published -> skeleton received): p50 {p50:.2f} ms, p99 {p99:.2f} ms")
        report(f"lifter only (Lifter.lift, same inputs, this run): p50 {lift_p50:.2f} ms, "
              f"p99 {np.percentile(t, 99):.2f} ms; node p50 / lifter p50 = {p50 / lift_p50:.2f}x")
    if args.write_docs:
        write_block(args.write_docs, "latency", report.lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
