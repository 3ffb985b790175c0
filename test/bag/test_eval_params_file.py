"""``rumpl eval --params-file``: the offline replay runs with the live node's parameter file and gives the
skeletons the node gives with it.

The file names the cameras its own way (``front``, ``left``, ``right`` on the bag's ``/camN/...`` topics,
which discovery by topic names would call ``camN``), points to its calibration relative to its own folder,
and sets non-default sync and threshold values. The live node (real rclpy, Fast DDS on loopback) is started
with the same file (``--params-file`` as its ROS arguments) and fed by the bag player; the sets both decided
with the same cameras agree to float32 precision.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from msg_adapters import pointcloud2_to_skeleton_frame
from rumpl_ros.bag import BagReader
from rumpl_ros.bag.errors import BagError
from rumpl_ros.bag.live import BagPlayer, spinning
from rumpl_ros.bag.node_params import replay_setup
from rumpl_ros.bag.replay import SKELETONS_TOPIC, bag_cameras
from rumpl_ros.cli.main import main
from rumpl_ros.geometry import save_cameras_yaml
from rumpl_ros.node import LifterNode

NAMES = {"front": "cam0", "left": "cam1", "right": "cam2"}


def _params_file(folder: Path, bag: Path, model: Path, **extra: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    cams = bag_cameras(bag)
    save_cameras_yaml([cams[c] for c in NAMES.values()], folder / "rig.yaml")
    lines = ["lifter_node:", "  ros__parameters:", f"    cameras: [{', '.join(NAMES)}]",
             "    calibration_file: rig.yaml", f"    model_path: {model}", "    world_up: '0,0,1'",
             "    keypoints_qos: reliable", "    diagnostics_period_s: 0.0", "    min_joint_confidence: 0.1",
             "    sync:", "      slop_s: 0.02", "      deadline_s: 0.5", "      min_views: 2"]
    lines += [f"    {k}: {v}" for k, v in extra.items()]
    for name, cam in NAMES.items():
        lines += [f"    {name}:", f"      keypoints_topic: /{cam}/keypoints", "      format: keypoints_cloud",
                  f"      camera_info_topic: /{cam}/camera_info", f"      calibration_name: {cam}"]
    path = folder / "node.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


class CapturingNode(LifterNode):
    """The real node; also keeps every published ``SkeletonFrame``."""

    def __init__(self, **kwargs: Any) -> None:
        self.captured: list[Any] = []
        super().__init__(**kwargs)

    def _publish(self, frames: list) -> None:
        self.captured.extend(frames)
        super()._publish(frames)


def test_replay_setup_reads_the_node_file(small_bag: Path, tmp_path: Path, lifter_model_path: Path) -> None:
    setup = replay_setup(_params_file(tmp_path / "cfg", small_bag, lifter_model_path))
    assert [c.name for c in setup.cameras] == list(NAMES)
    assert setup.cameras[0].keypoints_topics == ("/cam0/keypoints",) and setup.cameras[0].format == "keypoints_cloud"
    assert setup.config.slop_ns == 20_000_000 and setup.config.deadline_ns == 500_000_000
    assert setup.config.pipeline.min_joint_confidence == 0.1 and setup.config.pipeline.world_up == (0.0, 0.0, 1.0)
    assert sorted(setup.calibration) == sorted(NAMES)  # the calibration, found next to the file
    with pytest.raises(BagError, match=r"unknown parameters: \['sync.slop'\]"):
        replay_setup(_params_file(tmp_path / "bad", small_bag, lifter_model_path, **{"sync.slop": "0.1"}))


def test_eval_with_the_params_file_gives_the_live_nodes_skeletons(rclpy_context: Any, small_bag: Path,
                                                                   tmp_path: Path, lifter_model_path: Path,
                                                                   capsys: Any, monkeypatch: Any) -> None:
    params = _params_file(tmp_path / "cfg", small_bag, lifter_model_path)
    monkeypatch.chdir(tmp_path)  # (relative paths resolve against the file's folder, not the current one)
    capsys.readouterr()
    assert main(["eval", str(small_bag), "--params-file", str(params), "--out", str(tmp_path / "eval"), "--json",
                 "--no-plots", "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert [c["name"] for c in summary["cameras"]] == list(NAMES) and summary["params_file"] == str(params)
    assert all(c["calibrated"] for c in summary["cameras"]) and summary["frames"] > 0
    with BagReader(tmp_path / "eval" / "lifted.mcap") as reader:
        offline = {f.stamp_ns: f for f in (pointcloud2_to_skeleton_frame(reader.deserialize(m))
                                           for m in reader.messages([SKELETONS_TOPIC]))}

    node = CapturingNode(context=rclpy_context, cli_args=["--ros-args", "--params-file", str(params)])
    io = rclpy.create_node("rumpl_test_params_player", context=rclpy_context)
    player = BagPlayer(io, small_bag, rate=1.0)
    node_ex, io_ex = SingleThreadedExecutor(context=rclpy_context), SingleThreadedExecutor(context=rclpy_context)
    node_ex.add_node(node)
    io_ex.add_node(io)
    try:
        assert [c.name for c in node.settings.cameras] == list(NAMES)
        with spinning(node_ex), spinning(io_ex):
            assert player.wait_for_subscribers([t.name for t in player.topics if "/cam" in t.name], 10.0) == []
            player.play()
            time.sleep(0.6)
    finally:
        node.destroy_node()
        io.destroy_node()
    same = 0
    for frame in node.captured:
        ref = offline.get(frame.stamp_ns)
        if ref is None or not frame.skeletons or len(ref.skeletons) != len(frame.skeletons):
            continue
        a, b = frame.skeletons[0], ref.skeletons[0]
        if not np.array_equal(a.valid, b.valid):
            continue  # a set the live node decided at its deadline (CPU load) with other cameras
        np.testing.assert_allclose(a.joints_world_m[a.valid], b.joints_world_m[b.valid], atol=1e-5)
        same += 1
    assert same >= 0.9 * len(offline), f"only {same} of {len(offline)} sets agree ({len(node.captured)} live)"


def test_flags_the_params_file_replaces_are_refused(small_bag: Path, tmp_path: Path, lifter_model_path: Path,
                                                    capsys: Any) -> None:
    params = _params_file(tmp_path / "cfg", small_bag, lifter_model_path)
    capsys.readouterr()
    assert main(["eval", str(small_bag), "--params-file", str(params), "--slop-ms", "30", "--min-views", "3",
                 "--out", str(tmp_path / "e"), "--no-plots", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--slop-ms, --min-views: not with --params-file" in err, err
    assert main(["eval", str(small_bag), "--params-file", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "e"),
                 "--no-plots", "--no-progress"]) == 2
    assert "no such parameter file" in capsys.readouterr().err
    wrong = _params_file(tmp_path / "wrong", small_bag, lifter_model_path)
    wrong.write_text(wrong.read_text().replace("/cam2/keypoints", "/cam9/keypoints"))
    assert main(["eval", str(small_bag), "--params-file", str(wrong), "--out", str(tmp_path / "e"),
                 "--no-plots", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "camera 'right': keypoints topic /cam9/keypoints is not in the bag" in err and err.count("\n") == 1


def test_shipped_demo_parameters_replay_the_demo_bag_as_the_default_eval(tmp_path: Path, capsys: Any) -> None:
    """config/demo.yaml (extrinsics_source tf: poses from the bag's /tf_static, intrinsics from camera_info)
    on the shipped demo bag: the same result as the eval with its defaults and the same world up."""
    from rumpl_ros.resources import share_directory

    share = share_directory()
    bag, params = share / "resource" / "bags" / "demo.mcap", share / "config" / "demo.yaml"
    runs = {}
    for name, extra in (("params", ["--params-file", str(params)]), ("flags", ["--world-up", "0,0,1"])):
        capsys.readouterr()
        assert main(["eval", str(bag), *extra, "--out", str(tmp_path / name), "--json", "--no-plots",
                     "--no-progress"]) == 0
        runs[name] = json.loads(capsys.readouterr().out)
    got, want = runs["params"], runs["flags"]
    assert [c["name"] for c in got["cameras"]] == ["cam0", "cam1", "cam2", "cam3"]
    assert all(c["calibrated"] for c in got["cameras"])
    assert got["frames"] == want["frames"] > 0
    assert got["lifter"]["mpjpe_mm"] == pytest.approx(want["lifter"]["mpjpe_mm"], abs=1e-6)
