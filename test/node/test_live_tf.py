"""TF from the live lifter node over rclpy / Fast DDS on loopback: the rig on ``/tf_static`` and body frames
on ``/tf``.

``tf2_msgs`` is not on PyPI; it is built from its definition (``tf_interface_prefix``, cached; skips with
the reason where the build cannot run) and only importable in a process started with it on
``PYTHONPATH`` / ``LD_LIBRARY_PATH``, so the test runs this file as a script in a subprocess
(``interface_environment``). The script starts a ``LifterNode`` with three calibrated cameras (one with
an ``optical_frame`` of its own), tracking and ``tf.publish_bodies`` on; then a listener that joins
late (the rig must still reach it: ``/tf_static`` is latched) and a player of keypoint clouds of a known
motion. It prints one JSON line: the static transforms received, and per body transform the matching
ground-truth frame's hips' midpoint and torso direction.

    .venv/bin/python test/node/test_live_tf.py --model M.ts --workdir DIR   # needs the environment
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

FPS = 30.0
FRAMES = 60
RESULT_PREFIX = "LIVE_TF_RESULT "
OWN_OPTICAL_FRAME = "ceiling_optical"  # cam2's optical_frame parameter


def run_scenario(model: Path, workdir: Path, frames: int) -> dict[str, Any]:
    import rclpy
    from node_scenario import known_motion, rig
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from msg_adapters import RclpyTypes, detections2d_to_keypoints_cloud
    from rumpl_ros.bag.live import spinning
    from rumpl_ros.geometry import project_points_world
    from rumpl_ros.geometry.calibration import save_cameras_yaml
    from rumpl_ros.node import LifterNode
    from rumpl_ros.types import Detections2D

    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    factory = RclpyTypes()
    cams = rig(3)
    save_cameras_yaml(cams, workdir / "rig.yaml")
    motion = known_motion(frames, FPS)
    params = [Parameter("cameras", value=[c.name for c in cams]),
              Parameter("calibration_file", value=str(workdir / "rig.yaml")),
              Parameter("model_path", value=str(model)), Parameter("keypoints_qos", value="reliable"),
              Parameter("diagnostics_period_s", value=0.0), Parameter("tracking.enabled", value=True),
              Parameter("tf.publish_bodies", value=True), Parameter("cam2.optical_frame", value=OWN_OPTICAL_FRAME)]
    for c in cams:
        params += [Parameter(f"{c.name}.keypoints_topic", value=f"/rumpl_tf/{c.name}/keypoints"),
                   Parameter(f"{c.name}.format", value="keypoints_cloud")]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    lifter = LifterNode(context=ctx, parameter_overrides=params)
    tf_available = lifter.pub_tf_static is not None
    node_ex, io_ex = SingleThreadedExecutor(context=ctx), SingleThreadedExecutor(context=ctx)
    node_ex.add_node(lifter)
    listener = rclpy.create_node("rumpl_tf_listener", context=ctx)
    player = rclpy.create_node("rumpl_tf_player", context=ctx)
    static: list[Any] = []
    dynamic: list[Any] = []
    tf_class = factory.message_class("tf2_msgs/msg/TFMessage")
    pubs = {c.name: player.create_publisher(factory.message_class("sensor_msgs/msg/PointCloud2"),
                                            f"/rumpl_tf/{c.name}/keypoints", qos) for c in cams}
    rng = np.random.default_rng(0)
    stamps: dict[int, int] = {}
    try:
        with spinning(node_ex), spinning(io_ex):
            time.sleep(0.5)  # the node runs a while before anyone listens: the rig must reach a late listener
            listener.create_subscription(tf_class, "/tf_static", static.append, QoSProfile(
                depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
            listener.create_subscription(tf_class, "/tf", dynamic.append, QoSProfile(
                depth=200, reliability=ReliabilityPolicy.RELIABLE))
            io_ex.add_node(listener)
            io_ex.add_node(player)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not (all(p.get_subscription_count() for p in pubs.values())
                                                       and static):
                time.sleep(0.05)
            for i in range(frames):
                stamp = time.time_ns()  # (stamped at capture, as a camera driver does)
                stamps[stamp] = i
                for cam in cams:
                    px = project_points_world(cam, motion[i])[0] + rng.normal(0, 1.0, (17, 2))
                    frame_id = OWN_OPTICAL_FRAME if cam.name == "cam2" else cam.frame_id
                    det = Detections2D(stamp, frame_id, px[None], np.full((1, 17), 0.9))
                    pubs[cam.name].publish(detections2d_to_keypoints_cloud(det, factory))
                time.sleep(1.0 / FPS)
            time.sleep(1.0)
        published = lifter.published
        stats = lifter.session.sync.stats
        counters = {k: int(v) for k, v in (lifter.session.counters | lifter.session.pipeline.counters).items()}
        counters.update({k: int(getattr(stats, k)) for k in ("sets_full", "sets_partial", "dropped_stale",
                                                             "dropped_overflow", "dropped_unmatched", "time_jumps")})
    finally:
        for n in (player, listener, lifter):
            n.destroy_node()
        if ctx.ok():
            rclpy.shutdown(context=ctx)

    def pose(t: Any) -> dict[str, Any]:
        tr, q = t.transform.translation, t.transform.rotation
        return {"parent": t.header.frame_id, "child": t.child_frame_id, "t": [tr.x, tr.y, tr.z],
                "q": [q.x, q.y, q.z, q.w], "stamp_ns": t.header.stamp.sec * 10**9 + t.header.stamp.nanosec}

    bodies = []
    for msg in dynamic:
        for t in msg.transforms:
            body = pose(t)
            frame = stamps.get(body["stamp_ns"])
            if frame is not None:
                joints = motion[frame]
                body["truth_origin"] = ((joints[11] + joints[12]) / 2).tolist()
                body["truth_up"] = ((joints[5] + joints[6]) / 2 - (joints[11] + joints[12]) / 2).tolist()
            bodies.append(body)
    return {"tf_available": tf_available, "static_messages": len(static), "skeleton_messages": published,
            "counters": counters,
            "static": [pose(t) for msg in static for t in msg.transforms], "bodies": bodies}


def _main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--workdir", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=FRAMES)
    args = parser.parse_args(argv)
    print(RESULT_PREFIX + json.dumps(run_scenario(args.model, args.workdir, args.frames)), flush=True)
    return 0


# ----------------------------------------------------------------------------- the test (pytest side)


def test_live_node_publishes_the_rig_and_body_frames(tf_interface_prefix: Path, lifter_model_path: Path,
                                                     tmp_path: Path) -> None:
    from node_scenario import rig

    from msg_adapters.interface_build import interface_environment
    from rumpl_ros.geometry.calibration import quaternion_xyzw_to_rotation

    env = interface_environment(tf_interface_prefix, Path(sys.prefix))
    env["PYTHONUNBUFFERED"] = "1"
    command = [sys.executable, str(Path(__file__).resolve()), "--model", str(lifter_model_path),
               "--workdir", str(tmp_path)]
    proc = subprocess.run(command, env=env, capture_output=True, text=True, timeout=150)
    tail = (proc.stdout + proc.stderr)[-4000:]
    assert proc.returncode == 0, f"scenario failed (rc={proc.returncode}):\n{tail}"
    lines = [line for line in proc.stdout.splitlines() if line.startswith(RESULT_PREFIX)]
    assert lines, f"no result line from the scenario:\n{tail}"
    got = json.loads(lines[-1][len(RESULT_PREFIX):])
    assert got["tf_available"], tail

    # the rig: one latched message, reaching a listener that joined later, one transform per camera
    assert got["static_messages"] == 1
    by_child = {t["child"]: t for t in got["static"]}
    cams = rig(3)
    expected = {"cam0_optical_frame": cams[0], "cam1_optical_frame": cams[1], OWN_OPTICAL_FRAME: cams[2]}
    assert set(by_child) == set(expected)
    for child, cam in expected.items():
        t = by_child[child]
        assert t["parent"] == "world"
        np.testing.assert_allclose(t["t"], -cam.R.T @ cam.t, atol=1e-9)  # the camera centre
        np.testing.assert_allclose(quaternion_xyzw_to_rotation(t["q"]), cam.R.T, atol=1e-9)  # optical axes

    # body frames: the tracked person's, near the true hips' midpoint, z along the true torso
    bodies = [b for b in got["bodies"] if "truth_origin" in b]
    assert len(bodies) >= 0.8 * (FRAMES - 5), f"{len(bodies)} body transforms for {FRAMES} frames"
    assert {b["child"] for b in bodies} == {"body_0"} or len({b["child"] for b in bodies}) == 1
    assert all(b["child"].startswith("body_") and b["parent"] == "world" for b in bodies)
    origin_err = [np.linalg.norm(np.subtract(b["t"], b["truth_origin"])) for b in bodies]
    up_err = [np.degrees(np.arccos(np.clip(quaternion_xyzw_to_rotation(b["q"])[:, 2] @ np.asarray(b["truth_up"])
                                           / np.linalg.norm(b["truth_up"]), -1, 1))) for b in bodies]
    assert max(origin_err) < 0.05, f"body origin up to {max(origin_err):.3f} m from the hips' midpoint"
    assert max(up_err) < 10.0, f"body z up to {max(up_err):.1f} deg from the torso"


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(_main())
