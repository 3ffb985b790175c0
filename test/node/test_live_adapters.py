"""The live lifter node fed with real ``yolo_msgs`` / ``hri_msgs`` messages over rclpy / Fast DDS.

The interface packages are built with colcon (``interface_prefix``, cached; skips
with the reason where the build cannot run). Their Python modules and libraries
are only importable in a process started with them on ``PYTHONPATH`` /
``LD_LIBRARY_PATH``, so the test runs this file as a script in a subprocess
(``interface_environment``). The script starts a ``LifterNode`` with three
cameras: ``cam0`` and ``cam1`` send yolo_ros ``DetectionArray`` (pixels,
``KeyPoint2D.id`` = COCO-17 index + 1, a few keypoints omitted per frame, as
yolo_ros does under its threshold) with ``camera_info``; ``cam2`` sends ROS4HRI
``Skeleton2D`` on a per-body topic (normalised coordinates, COCO-18 order with
the neck) and has no ``camera_info``, so the image size that hri needs comes from
the calibration file. The messages are built here from the known motion projected
through the rig, independently of ``msg_adapters``' encoders. A listener receives
the ``PointCloud2`` skeletons and the ``DetectionArray`` with ``keypoints3d``
(``output.yolo_topic``); the script prints one JSON line that the test checks.

    .venv/bin/python test/node/test_live_adapters.py --model M.ts --workdir DIR   # needs the environment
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
import pytest

FPS = 30.0
FRAMES = 45
SKELETONS_TOPIC = "/rumpl_live/skeletons"
YOLO3D_TOPIC = "/rumpl_live/yolo3d"
YOLO_CAMERAS = ("cam0", "cam1")
HRI_CAMERA = "cam2"
HRI_TOPIC = f"/{HRI_CAMERA}/humans/bodies/b1/skeleton2d"
RESULT_PREFIX = "LIVE_ADAPTERS_RESULT "

#: COCO-17 index of each COCO-18 (OpenPose) point; ``None`` for the neck. Written from the
#: REP-155 order (nose, neck, r_shoulder, r_elbow, r_wrist, l_shoulder, l_elbow, l_wrist,
#: r_hip, r_knee, r_ankle, l_hip, l_knee, l_ankle, l_eye, r_eye, l_ear, r_ear).
COCO17_OF_COCO18 = (0, None, 6, 8, 10, 5, 7, 9, 12, 14, 16, 11, 13, 15, 1, 2, 3, 4)


def omitted_joints(camera_index: int, frame: int) -> set[int]:
    """COCO-17 joints a yolo camera leaves out in a frame: two per camera, never the same joint in both.

    cam0 omits ``{a, a + 7}``, cam1 ``{a + 3, a + 11}`` (mod 17): no two of these are equal,
    so every joint is still seen by at least two of the three cameras.
    """
    a = frame % 17
    offsets = (0, 7) if camera_index == 0 else (3, 11)
    return {(a + o) % 17 for o in offsets}


# ----------------------------------------------------------------------------- the script (subprocess side)


def _stamp(header: Any, stamp_ns: int, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(stamp_ns), 10**9)
    header.frame_id = frame_id


def _detection_array(stamp_ns: int, frame_id: str, px: np.ndarray, score: np.ndarray, omit: set[int]) -> Any:
    from yolo_msgs.msg import Detection, DetectionArray, KeyPoint2D

    msg = DetectionArray()
    _stamp(msg.header, stamp_ns, frame_id)
    det = Detection(class_id=0, class_name="person", score=float(score.mean()), id="")
    kept = [j for j in range(17) if j not in omit]
    lo, hi = px[kept].min(axis=0), px[kept].max(axis=0)
    det.bbox.center.position.x, det.bbox.center.position.y = (float(v) for v in (lo + hi) / 2)
    det.bbox.size.x, det.bbox.size.y = (float(v) for v in hi - lo)
    for j in kept:
        kp = KeyPoint2D(id=j + 1, score=float(score[j]))
        kp.point.x, kp.point.y = float(px[j, 0]), float(px[j, 1])
        det.keypoints.data.append(kp)
    msg.detections.append(det)
    return msg


def _skeleton2d(stamp_ns: int, frame_id: str, px: np.ndarray, neck_px: np.ndarray, score: np.ndarray,
                image_size: tuple[int, int]) -> Any:
    from hri_msgs.msg import Skeleton2D

    msg = Skeleton2D()
    _stamp(msg.header, stamp_ns, frame_id)
    width, height = image_size
    for k, j in enumerate(COCO17_OF_COCO18):
        u, v = neck_px if j is None else px[j]
        point = msg.skeleton[k]
        point.x, point.y = float(u / width), float(v / height)
        point.c = float(score.min() if j is None else score[j])
    return msg


class AdapterPlayer:
    """Publishes one frame per tick: DetectionArray for the yolo cameras, Skeleton2D for the hri camera."""

    def __init__(self, ctx: Any, cams: list, motion: np.ndarray, qos: Any, seed: int = 0) -> None:
        import rclpy
        from hri_msgs.msg import Skeleton2D
        from yolo_msgs.msg import DetectionArray

        from msg_adapters import RclpyTypes

        self.node = rclpy.create_node("rumpl_live_adapters_player", context=ctx)
        self.factory = RclpyTypes()
        self.cams, self.motion = {c.name: c for c in cams}, motion
        self.rng = np.random.default_rng(seed)
        self.kp_pubs = {name: self.node.create_publisher(DetectionArray, f"/{name}/yolo/detections", qos)
                        for name in YOLO_CAMERAS}
        self.kp_pubs[HRI_CAMERA] = self.node.create_publisher(Skeleton2D, HRI_TOPIC, qos)
        info_type = self.factory.message_class("sensor_msgs/msg/CameraInfo")
        self.info_pubs = {name: self.node.create_publisher(info_type, f"/{name}/camera_info", qos)
                          for name in YOLO_CAMERAS}
        self.frame = 0
        self.stamps: dict[int, int] = {}
        self.omitted = 0
        #: (camera, header stamp) -> (pixels sent, COCO-17 joints left out), to check the node's conversion
        self.sent: dict[tuple[str, int], tuple[np.ndarray, set[int]]] = {}

    def matched(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in (*self.kp_pubs.values(), *self.info_pubs.values()))

    def send_camera_info(self, stamp_ns: int) -> None:
        from node_scenario import camera_info_msg

        for name, pub in self.info_pubs.items():
            pub.publish(camera_info_msg(self.factory, self.cams[name], stamp_ns))

    def tick(self) -> None:
        from rumpl_ros.geometry import project_points_world

        if self.frame >= len(self.motion):
            return
        stamp = self.node.get_clock().now().nanoseconds
        self.stamps[stamp] = self.frame
        joints = self.motion[self.frame]
        self.send_camera_info(stamp)
        for index, name in enumerate(YOLO_CAMERAS):
            cam = self.cams[name]
            px = project_points_world(cam, joints)[0] + self.rng.normal(0, 1.5, (17, 2))
            score = self.rng.uniform(0.6, 0.95, 17)
            omit = omitted_joints(index, self.frame)
            self.omitted += len(omit)
            jitter = int(self.rng.integers(-2_000_000, 2_000_000))
            self.sent[(name, stamp + jitter)] = (px, omit)
            self.kp_pubs[name].publish(_detection_array(stamp + jitter, cam.frame_id, px, score, omit))
        cam = self.cams[HRI_CAMERA]
        px = project_points_world(cam, joints)[0] + self.rng.normal(0, 1.5, (17, 2))
        neck = project_points_world(cam, (joints[5] + joints[6]) / 2)[0]
        score = self.rng.uniform(0.6, 0.95, 17)
        jitter = int(self.rng.integers(-2_000_000, 2_000_000))
        self.sent[(HRI_CAMERA, stamp + jitter)] = (px, set())
        self.kp_pubs[HRI_CAMERA].publish(_skeleton2d(stamp + jitter, cam.frame_id, px, neck, score, cam.image_size))
        self.frame += 1


def _node_parameters(calib: Path, model: Path, yolo_topic: str) -> list:
    from rclpy.parameter import Parameter

    p = [
        Parameter("cameras", value=[*YOLO_CAMERAS, HRI_CAMERA]),
        Parameter("calibration_file", value=str(calib)),
        Parameter("model_path", value=str(model)),
        Parameter("keypoints_qos", value="reliable"),
        Parameter("sync.min_views", value=2),
        Parameter("output.skeletons_topic", value=SKELETONS_TOPIC),
        Parameter("output.markers_topic", value=""),
        Parameter("output.yolo_topic", value=yolo_topic),
        Parameter("diagnostics_period_s", value=0.0),
    ]
    for name in YOLO_CAMERAS:
        p += [
            Parameter(f"{name}.keypoints_topic", value=f"/{name}/yolo/detections"),
            Parameter(f"{name}.format", value="yolo"),
            Parameter(f"{name}.camera_info_topic", value=f"/{name}/camera_info"),
        ]
    p += [  # no camera_info: intrinsics and the image size (hri needs it) come from the calibration file
        Parameter(f"{HRI_CAMERA}.keypoints_topic", value=HRI_TOPIC),
        Parameter(f"{HRI_CAMERA}.format", value="hri_skeleton2d"),
    ]
    return p


def _compare_yolo3d(clouds: dict[int, Any], yolo3d: list) -> dict[str, Any]:
    """Check each yolo3d DetectionArray against the skeleton cloud with the same stamp."""
    out: dict[str, Any] = {"received": len(yolo3d), "matched": 0, "same_joints": True, "max_diff_m": 0.0,
                           "finite": True, "frame_ids": sorted({m.header.frame_id for m in yolo3d}), "problems": []}
    for msg in yolo3d:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        frame = clouds.get(stamp)
        if frame is None:
            continue
        out["matched"] += 1
        if len(msg.detections) != len(frame.skeletons):
            out["same_joints"] = False
            out["problems"].append(f"{stamp}: {len(msg.detections)} detections, {len(frame.skeletons)} skeletons")
            continue
        for det, sk in zip(msg.detections, frame.skeletons, strict=True):
            ids = [kp.id for kp in det.keypoints3d.data]
            xyz = np.array([[kp.point.x, kp.point.y, kp.point.z] for kp in det.keypoints3d.data]).reshape(-1, 3)
            out["finite"] &= bool(np.isfinite(xyz).all())
            want = [int(j) + 1 for j in np.flatnonzero(sk.valid)]
            if sorted(ids) != want or det.class_name != "person" or det.keypoints3d.frame_id != frame.frame_id:
                out["same_joints"] = False
                out["problems"].append(f"{stamp}: ids {sorted(ids)} vs cloud {want}, class {det.class_name!r}, "
                                       f"frame {det.keypoints3d.frame_id!r} vs {frame.frame_id!r}")
                continue
            cloud_xyz = sk.joints_world_m[[i - 1 for i in ids]]
            out["max_diff_m"] = max(out["max_diff_m"], float(np.abs(xyz - cloud_xyz).max(initial=0.0)))
    out["problems"] = out["problems"][:5]
    return out


def _compare_views(sent: dict, converted: list) -> dict[str, Any]:
    """Per camera: the node's ``Detections2D`` (what the input adapter made of a message) vs the pixels sent."""
    out: dict[str, Any] = {}
    for name, det in converted:
        view = out.setdefault(name, {"converted": 0, "unknown_stamp": 0, "max_px_error": 0.0,
                                     "missing_as_sent": True, "people": []})
        view["converted"] += 1
        entry = sent.get((name, det.stamp_ns))
        if entry is None:
            view["unknown_stamp"] += 1
            continue
        px, omit = entry
        view["people"] = sorted({*view["people"], det.num_persons})
        if det.num_persons != 1:
            continue
        valid = det.confidence[0] > 0
        view["missing_as_sent"] &= set(np.flatnonzero(~valid).tolist()) == omit
        err = np.abs(det.pixels[0][valid] - px[valid])
        view["max_px_error"] = max(view["max_px_error"], float(err.max(initial=0.0)))
    return out


def run_scenario(model: Path, workdir: Path, frames: int) -> dict[str, Any]:
    """Lifter node + player + listener in one executor; returns what was lifted and how well."""
    import rclpy
    from node_scenario import known_motion, rig
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from msg_adapters import RclpyTypes, pointcloud2_to_skeleton_frame
    from rumpl_ros.geometry.calibration import save_cameras_yaml
    from rumpl_ros.node import LifterNode

    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    factory = RclpyTypes()
    yolo_available = factory.has("yolo_msgs/msg/DetectionArray")
    cams = rig(3)
    calib = workdir / "rig.yaml"
    save_cameras_yaml(cams, calib)
    motion = known_motion(frames, FPS)

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    player = AdapterPlayer(ctx, cams, motion, qos)
    lifter = LifterNode(context=ctx, parameter_overrides=_node_parameters(
        calib, model, YOLO3D_TOPIC if yolo_available else ""))
    listener = rclpy.create_node("rumpl_live_adapters_listener", context=ctx)
    clouds: list[Any] = []
    yolo3d: list[Any] = []
    listener.create_subscription(factory.message_class("sensor_msgs/msg/PointCloud2"), SKELETONS_TOPIC,
                                 clouds.append, qos)
    if yolo_available:
        listener.create_subscription(factory.message_class("yolo_msgs/msg/DetectionArray"), YOLO3D_TOPIC,
                                     yolo3d.append, qos)
    converted: list[tuple[str, Any]] = []
    push = lifter.session.sync.push

    def recording_push(name: str, stamp_ns: int, view: Any) -> Any:  # what the input adapters produced
        converted.append((name, view.detections))
        return push(name, stamp_ns, view)

    lifter.session.sync.push = recording_push
    ex = SingleThreadedExecutor(context=ctx)
    for n in (player.node, lifter, listener):
        ex.add_node(n)
    started = time.monotonic()
    try:
        deadline = time.monotonic() + 10
        while not player.matched() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        if not player.matched():
            raise RuntimeError("the lifter node's keypoint / camera_info subscriptions were not discovered")
        for _ in range(3):  # camera_info first, so the yolo cameras are calibrated before keypoints arrive
            player.send_camera_info(0)
            ex.spin_once(timeout_sec=0.05)
        player.node.create_timer(1.0 / FPS, player.tick)
        end = time.monotonic() + frames / FPS + 8
        while time.monotonic() < end and (player.frame < frames or len(clouds) < player.frame * 0.95
                                          or (yolo_available and len(yolo3d) < len(clouds))):
            ex.spin_once(timeout_sec=0.01)
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown()
        counters = dict(lifter.session.counters | lifter.session.pipeline.counters)
        sync_stats = lifter.session.sync.stats
        for n in (player.node, lifter, listener):
            n.destroy_node()
        if ctx.ok():
            rclpy.shutdown(context=ctx)

    stamps = np.array(sorted(player.stamps), dtype=np.int64)
    by_stamp: dict[int, Any] = {}
    errors, valid_counts, people = [], [], []
    lifted: set[int] = set()
    all_finite = True
    for msg in clouds:
        data = np.frombuffer(bytes(msg.data), dtype=np.float32).reshape(-1, msg.point_step // 4)[:, :4] if (
            msg.data) else ()
        all_finite &= bool(np.isfinite(data).all())
        frame = pointcloud2_to_skeleton_frame(msg)
        by_stamp[frame.stamp_ns] = frame
        people.append(len(frame.skeletons))
        k = int(np.argmin(np.abs(stamps - frame.stamp_ns)))
        if abs(int(stamps[k]) - frame.stamp_ns) >= 10_000_000 or len(frame.skeletons) != 1:
            continue
        index = player.stamps[int(stamps[k])]
        sk = frame.skeletons[0]
        valid_counts.append(int(sk.valid.sum()))
        if sk.valid.any():
            lifted.add(index)
            errors.append(np.linalg.norm(sk.joints_world_m[sk.valid] - motion[index][sk.valid], axis=-1))
    return {
        "frames": frames,
        "published_frames": player.frame,
        "clouds": len(clouds),
        "lifted": len(lifted),
        "mpjpe_mm": float(np.mean(np.concatenate(errors)) * 1000) if errors else None,
        "all_finite": all_finite,
        "people_per_cloud": sorted(set(people)),
        "valid_joints_min": min(valid_counts) if valid_counts else 0,
        "world_frames": sorted({f.frame_id for f in by_stamp.values()}),
        "yolo_omitted_keypoints": player.omitted,
        "views": _compare_views(player.sent, converted),
        "sets_full": int(sync_stats.sets_full),
        "sets_partial": int(sync_stats.sets_partial),
        "yolo_available": yolo_available,
        "yolo3d": _compare_yolo3d(by_stamp, yolo3d) if yolo_available else None,
        "counters": {k: int(v) for k, v in counters.items()},
        "seconds": round(time.monotonic() - started, 2),
    }


def _main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--workdir", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=FRAMES)
    args = parser.parse_args(argv)
    result = run_scenario(args.model, args.workdir, args.frames)
    print(RESULT_PREFIX + json.dumps(result), flush=True)
    return 0


# ----------------------------------------------------------------------------- the test (pytest side)


def test_omitted_joints_leave_two_views_per_joint() -> None:
    for frame in range(17):
        assert len(omitted_joints(0, frame)) == 2
        assert not omitted_joints(0, frame) & omitted_joints(1, frame)


@pytest.mark.slow
def test_live_node_lifts_yolo_and_hri_messages(interface_prefix: Path, lifter_model_path: Path,
                                               tmp_path: Path) -> None:
    from msg_adapters.interface_build import interface_environment

    env = interface_environment(interface_prefix, Path(sys.prefix))
    env["PYTHONUNBUFFERED"] = "1"
    command = [sys.executable, str(Path(__file__).resolve()), "--model", str(lifter_model_path),
               "--workdir", str(tmp_path), "--frames", str(FRAMES)]
    started = time.monotonic()
    try:
        proc = subprocess.run(command, env=env, capture_output=True, text=True, timeout=150)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"live adapter scenario timed out after 150 s; stderr tail:\n{(exc.stderr or b'')[-3000:]!r}")
    took = time.monotonic() - started
    tail = (proc.stdout + proc.stderr)[-4000:]
    assert proc.returncode == 0, f"scenario failed (rc={proc.returncode}):\n{tail}"
    lines = [line for line in proc.stdout.splitlines() if line.startswith(RESULT_PREFIX)]
    assert lines, f"no result line from the scenario:\n{tail}"
    got = json.loads(lines[-1][len(RESULT_PREFIX):])
    print(f"live adapters: {took:.1f} s in all, {json.dumps(got)}")

    assert got["published_frames"] == FRAMES
    assert got["yolo_omitted_keypoints"] == 2 * 2 * FRAMES
    assert got["lifted"] >= 0.8 * FRAMES, f"only {got['lifted']} of {FRAMES} frames lifted: {got}"
    assert got["all_finite"], "NaN or inf in a published skeleton cloud"
    assert got["people_per_cloud"] == [1], got
    assert got["world_frames"] == ["world"]
    assert got["valid_joints_min"] == 17, "every joint is seen by two cameras, so every joint should be lifted"
    assert got["mpjpe_mm"] is not None and got["mpjpe_mm"] < 50.0, f"MPJPE {got['mpjpe_mm']} mm"
    for name in ("cam0", "cam1", "cam2"):  # the node's conversion of each real message matches what was sent
        view = got["views"].get(name)
        assert view is not None, f"no {name} message reached the synchroniser: {got['views']}"
        assert view["converted"] >= 0.9 * FRAMES and view["unknown_stamp"] == 0 and view["people"] == [1], view
        assert view["missing_as_sent"], f"{name}: missing keypoints differ from the omitted ones"
        assert view["max_px_error"] < 0.01, f"{name}: converted pixels differ from those sent by {view}"
    assert got["sets_full"] >= 0.8 * FRAMES, f"few sets with all three cameras: {got}"
    rejected = {k: v for k, v in got["counters"].items() if k.startswith(("bad_keypoints", "no_image_size"))}
    assert not rejected, f"keypoint messages rejected or waiting: {rejected}"

    assert got["yolo_available"], "yolo_msgs is built but the node could not import it"
    y3 = got["yolo3d"]
    assert y3["received"] >= 0.8 * FRAMES and y3["matched"] >= 0.95 * y3["received"], y3
    assert y3["same_joints"], y3["problems"]
    assert y3["finite"]
    assert y3["max_diff_m"] < 1e-5, "keypoints3d differ from the skeleton cloud's joints"
    assert y3["frame_ids"] == ["world"]


if __name__ == "__main__":
    sys.exit(_main())
