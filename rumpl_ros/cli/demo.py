"""``rumpl demo``: the whole system on the shipped demo recording, in about half a minute.

1. Reads the demo bag (resource/bags/demo.mcap: 4 synthetic cameras, 10 s,
   one camera drops out for 1.7 s, ground truth; see docs/bags.md) and writes
   its rig as a calibration file for the node.
2. Starts the live lifter_node (in this process, real rclpy / Fast DDS) with
   parameters derived from the bag, plays the bag into it at the recorded rate
   and records the node's output (/lifter_node/skeletons, /lifter_node/markers)
   to runs/demo/lifted.mcap.
3. Scores the recorded output against the bag's ground truth, beside the offline
   `rumpl eval` replay of the same bag (same core) and robust triangulation.

No ROS installation is needed beyond the Python wheels. Without a trained model
(none ships yet) it says so and runs with a zero-correction export of the
network, whose output is the robust triangulation, so every number is honest.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["add_parser", "run"]

_DROP_REASONS = ("dropped_stale", "dropped_duplicate", "dropped_overflow", "dropped_unmatched", "dropped_superseded")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the end-to-end demo (node + demo bag + evaluation)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bag", default=None, help="bag to use instead of the shipped demo bag")
    p.add_argument("--model", default=None, help="TorchScript lifter (default: the shipped model)")
    p.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS domain id (default: ROS_DOMAIN_ID or 0)")
    p.set_defaults(func=run)


def _demo_bag(args: argparse.Namespace, out: Path) -> Path:
    from rumpl_ros import resources

    if args.bag:
        return Path(args.bag)
    try:
        bag = resources.demo_bag_path()
        print(f"  [ok] demo bag: {bag}")
        return bag
    except resources.ResourceNotFoundError:
        from rumpl_ros.bag.synthetic import SyntheticBagConfig, parse_dropout, synthesize_scene, write_scene_bag

        bag = out / "demo.mcap"
        print(f"  [missing] demo bag resource/bags/demo.mcap: not installed; generating {bag} the same way "
              "(rumpl make-bag --frames 300 --cameras 4 --trial 02_07 --dropout cam2:120-170 --seed 0)")
        from rumpl_ros.bag.errors import BagError

        cfg = SyntheticBagConfig(frames=300, cameras=4, seed=0, trial="02_07",
                                 dropouts=(parse_dropout("cam2:120-170"),))
        try:
            scene = synthesize_scene(cfg)
        except BagError as exc:  # no CMU data here
            print(f"  [note] {exc}: using the built-in motion instead")
            scene = synthesize_scene(replace(cfg, trial="", motion="builtin"))
        write_scene_bag(scene, bag, overwrite=True)
        return bag


def _node_parameters(cameras: list[Any], calibration: Path, model: Path) -> list[Any]:
    from rclpy.parameter import Parameter

    params = [
        Parameter("cameras", value=[c.name for c in cameras]),
        Parameter("calibration_file", value=str(calibration)),
        Parameter("model_path", value=str(model)),
        Parameter("keypoints_qos", value="reliable"),
    ]
    for c in cameras:
        params += [Parameter(f"{c.name}.keypoints_topic", value=c.keypoints_topics[0]),
                   Parameter(f"{c.name}.format", value=c.format),
                   Parameter(f"{c.name}.camera_info_topic", value=c.camera_info_topic)]
    return params


def _run_live(bag: Path, cameras: list[Any], calibration: Path, model: Path, out: Path, rate: float,
              domain_id: int | None) -> dict[str, Any]:
    """Node + player + recorder in one process; returns what was published and recorded."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from rumpl_ros.bag.live import BagPlayer, BagRecorder, spinning
    from rumpl_ros.bag.replay import MARKERS_TOPIC, SKELETONS_TOPIC
    from rumpl_ros.node import LifterNode

    ctx = Context()
    rclpy.init(context=ctx, **({"domain_id": domain_id} if domain_id is not None else {}))
    nodes: list[Any] = []
    try:
        lifter = LifterNode(context=ctx, parameter_overrides=_node_parameters(cameras, calibration, model))
        io = rclpy.create_node("rumpl_demo_io", context=ctx)
        nodes += [lifter, io]
        recorder = BagRecorder(io, out / "lifted.mcap", [SKELETONS_TOPIC, MARKERS_TOPIC], overwrite=True)
        player = BagPlayer(io, bag, rate=rate)
        node_executor, io_executor = SingleThreadedExecutor(context=ctx), SingleThreadedExecutor(context=ctx)
        node_executor.add_node(lifter)  # its own thread: recording never delays the node's callbacks
        io_executor.add_node(io)
        with spinning(node_executor), spinning(io_executor):
            inputs = [t for c in cameras for t in (*c.keypoints_topics[:1], c.camera_info_topic) if t]
            unmatched = player.wait_for_subscribers(inputs, 10.0)
            deadline = time.monotonic() + 5.0
            outputs = [lifter.pub_skeletons, *([lifter.pub_markers] if lifter.pub_markers else [])]
            while time.monotonic() < deadline and (
                    recorder.missing or any(p.get_subscription_count() == 0 for p in outputs)):
                time.sleep(0.05)
            if unmatched:
                print(f"  [warn] no subscriber yet on {', '.join(unmatched)}; playing anyway")
            print(f"  playing {bag.name} into lifter_node ({player.duration_s:.1f} s at rate {rate:g}) ...")
            t0 = time.monotonic()
            sent = player.play()
            time.sleep(0.5)  # the last sets: deadline + delivery
            wall = time.monotonic() - t0
        recorded = recorder.close()
        st = lifter.session.sync.stats
        return {"published": sent, "play_s": wall, "recorded": recorded, "counts": dict(recorder.counts),
                "node_published": lifter.published, "skipped": dict(player.skipped),
                "node_counters": {**lifter.session.counters, **lifter.session.pipeline.counters,
                                  "sets_full": st.sets_full, "sets_partial": st.sets_partial,
                                  "messages_dropped": st.dropped,
                                  **{k: getattr(st, k) for k in _DROP_REASONS if getattr(st, k)}}}
    finally:
        for n in nodes:
            n.destroy_node()
        if ctx.ok():
            rclpy.shutdown(context=ctx)


def _live_scores(recorded: Path, bag: Path, slop_ns: int) -> tuple[dict[str, Any] | None, list[Any]]:
    from msg_adapters import pointcloud2_to_skeleton_frame
    from rumpl_ros.bag.reader import BagReader
    from rumpl_ros.bag.replay import SKELETONS_TOPIC
    from rumpl_ros.bag.synthetic import GROUND_TRUTH_TOPIC
    from rumpl_ros.evaluation.replay_report import json_safe, match_ground_truth, score

    with BagReader(recorded) as reader:
        frames = [pointcloud2_to_skeleton_frame(reader.deserialize(m)) for m in reader.messages([SKELETONS_TOPIC])]
    with BagReader(bag) as reader:
        truth = [pointcloud2_to_skeleton_frame(reader.deserialize(m)) for m in reader.messages([GROUND_TRUTH_TOPIC])]
    if not truth:
        return None, frames
    rows = match_ground_truth(frames, truth, slop_ns=slop_ns)
    return json_safe(score(rows)), frames


def _agreement(live: list[Any], offline_bag: Path) -> tuple[int, int, float]:
    """(offline frames, live frames with the same stamp, max joint difference in mm)."""
    from msg_adapters import pointcloud2_to_skeleton_frame
    from rumpl_ros.bag.reader import BagReader
    from rumpl_ros.bag.replay import SKELETONS_TOPIC

    with BagReader(offline_bag) as reader:
        offline = {f.stamp_ns: f for f in (pointcloud2_to_skeleton_frame(reader.deserialize(m))
                                           for m in reader.messages([SKELETONS_TOPIC])) if f.skeletons}
    same, worst = 0, 0.0
    for f in live:
        g = offline.get(f.stamp_ns)
        if g is None or not f.skeletons or len(f.skeletons) != len(g.skeletons):
            continue
        same += 1
        for a, b in zip(f.skeletons, g.skeletons, strict=True):
            both = a.valid & b.valid
            if both.any():
                worst = max(worst, float(np.abs(a.joints_world_m[both] - b.joints_world_m[both]).max()) * 1000)
    return len(offline), same, worst


def _fmt(value: Any, unit: str = "") -> str:
    return "-" if value is None else f"{value:.1f}{unit}"


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.bag.errors import BagError
    from rumpl_ros.bag.models import resolve_model
    from rumpl_ros.bag.reader import BagReader
    from rumpl_ros.bag.replay import bag_cameras, discover_cameras
    from rumpl_ros.cli.eval_bag import evaluate_bag
    from rumpl_ros.geometry import save_cameras_yaml
    from rumpl_ros.model.runtime import Lifter

    t_start = time.monotonic()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("rumpl demo")
    try:
        bag = _demo_bag(args, out)
        choice = resolve_model(args.model, fallback_dir=out)
        if choice.trained:
            print(f"  [ok] lifter model: {choice.path}")
        else:
            print(f"  [missing] trained lifter model (resource/models/rumpl_default.ts): {choice.note}")
        with BagReader(bag) as reader:
            cameras = discover_cameras(reader.topics, where=str(bag))
        rig = bag_cameras(bag)
        cameras = [c for c in cameras if c.name in rig]
        if not cameras:
            raise BagError(f"{bag}: no camera with camera_info and /tf_static")
        calibration = out / "calibration.yaml"
        save_cameras_yaml(list(rig.values()), calibration)
        print(f"  [ok] {len(cameras)} cameras from the bag ({', '.join(c.name for c in cameras)}, "
              f"{cameras[0].format} keypoints); rig written to {calibration}")
        live = _run_live(bag, cameras, calibration, choice.path, out, args.rate, args.domain_id)
    except BagError as exc:
        print(f"rumpl demo: error: {exc}", file=sys.stderr)
        return 2
    print(f"  [ok] live: published {live['published']} messages in {live['play_s']:.1f} s; lifter_node published "
          f"{live['node_published']} skeleton frames; recorded {live['counts']} to {live['recorded']}")
    print(f"       node counters: {live['node_counters']}")
    if "/tf_static" in live["skipped"]:
        print("       (/tf_static is not played without tf2_msgs; the node reads extrinsics from the calibration file)")
    slop_ns = 15_000_000
    live_scores, live_frames = _live_scores(live["recorded"], bag, slop_ns)
    print("  offline replay of the same bag (rumpl eval) ...")
    lifter = Lifter(choice.path, threads=1)
    offline = evaluate_bag(bag, lifter, out_dir=out / "offline", model_note=choice.note)
    n_off, same, worst = _agreement(live_frames, Path(offline["outputs"]["lifted_bag"]))
    dropped = live["node_counters"].get("messages_dropped", 0)
    print()
    if live_scores is None or offline["lifter"] is None:
        print("no ground truth in the bag: nothing to score")
    else:
        label = "lifter" if choice.trained else "zero-correction stand-in for the lifter"
        rows = (("MPJPE mm", "mpjpe_mm"), ("MPJPE KP* mm", "mpjpe_kpstar_mm"), ("PA-MPJPE mm", "pa_mpjpe_mm"),
                ("PCK@100 %", "pck100"), ("PCK@100 KP* %", "pck100_kpstar"), ("coverage %", "coverage"),
                ("MPJPE common mm", "mpjpe_common_mm"), ("KP* common mm", "mpjpe_kpstar_common_mm"))
        head = f"{'':16}{'live node':>14}{'offline eval':>14}{'triangulation':>15}"
        print(f"accuracy against the bag's ground truth ({live_scores['rows']} skeletons; {label}):")
        print(head)
        for name, key in rows:
            print(f"{name:16}{_fmt(live_scores['lifter'].get(key)):>14}{_fmt(offline['lifter'][key]):>14}"
                  f"{_fmt(offline['triangulation'][key]):>15}")
        print("(coverage: % of true joints with an estimate; 'common': on the joints the lifter and triangulation "
              "both have;\n the lifter's other rows also count the joints only one camera sees, which triangulation "
              "does not return)")
    print(f"\nlive vs offline: {same} of {n_off} offline frames have a live frame with the same stamp; "
          f"largest joint difference {worst:.3f} mm")
    if dropped or worst > 1.0:
        print(f"  (the live node's synchroniser dropped {dropped} late messages: when its callbacks fall behind, at "
              "start-up while the first lifts of the TorchScript model are slow, or under CPU load, it decides sets "
              "at their deadline before every camera's message is processed; offline replay never waits)")
    print("\nfiles:")
    print(f"  recorded node output: {live['recorded']}")
    print(f"  offline replay:       {offline['outputs']['lifted_bag']}")
    for key in ("report", "per_joint_error", "error_over_time", "summary"):
        if key in offline["outputs"]:
            print(f"  {key + ':':21} {offline['outputs'][key]}")
    print(f"  node calibration:     {calibration}")
    print(f"\ndone in {time.monotonic() - t_start:.0f} s. Next: `rumpl eval {bag}`, `rumpl make-bag -o my.mcap`, "
          "docs/bags.md")
    return 0
