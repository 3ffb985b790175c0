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
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_block import Report, write_block
from docs_block import stamp as docs_stamp
from live_node import StreamPlayer, ros_environment, start_lifter_node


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
    ros_environment()
    from msg_adapters import detections2d_to_keypoints_cloud
    from rumpl_ros.model.runtime import Lifter, PersonViews
    from rumpl_ros.types import Detections2D

    frames = int(args.seconds * args.fps)
    cams, _joints, px, conf = _scene(args.cameras, frames, args.seed)
    node = start_lifter_node(cams, Path(tempfile.mkdtemp()), "/bench",
                             params=[f"model_path:={args.model}"] if args.model else [])
    player = StreamPlayer("rumpl_bench_player", cams, "/bench")
    factory = player.factory
    sent_ns: dict[int, int] = {}
    latencies: list[float] = []

    def on_skeleton(msg) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if stamp in sent_ns:
            latencies.append((time.time_ns() - sent_ns.pop(stamp)) / 1e6)

    player.subscribe("/bench/skeletons", "sensor_msgs/msg/PointCloud2", on_skeleton)
    player.wait_for_node(60.0)
    period = 1.0 / args.fps
    t_next = time.monotonic()
    base_ns = time.time_ns()
    for f in range(frames):
        stamp = base_ns + int(f * period * 1e9)
        msgs = [detections2d_to_keypoints_cloud(Detections2D(stamp, c.frame_id, px[f, v][None], conf[f, v][None]),
                                                factory) for v, c in enumerate(cams)]
        for p, m in zip(player.keypoints, msgs, strict=True):
            p.publish(m)
        sent_ns[stamp] = time.time_ns()
        t_next += period
        player.spin_until(t_next)
    player.spin_for(2.0)
    node.terminate()
    node.wait(timeout=10)
    player.close()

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
