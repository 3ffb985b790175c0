"""``rumpl make-bag``, ``rumpl eval``, ``rumpl convert`` and ``rumpl demo`` end to end (in process)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from msg_adapters import make_typestore
from rumpl_ros.bag import BagReader, BagWriter
from rumpl_ros.cli.main import main
from rumpl_ros.datasets import pose2sim_demo_dir
from rumpl_ros.synth.motion import DEFAULT_CMU_ROOT


def _eval_json(capsys: Any, *args: str) -> dict:
    capsys.readouterr()
    assert main(["eval", *args, "--json", "--no-progress"]) == 0
    return json.loads(capsys.readouterr().out)


def test_make_bag_writes_bag_and_calibration(builtin_bag: Path, capsys: Any) -> None:
    assert builtin_bag.with_name("scene.cameras.yaml").is_file()
    with BagReader(builtin_bag) as reader:
        assert {t: v.count for t, v in reader.topics.items() if "cam0" in t} == {"/cam0/camera_info": 30,
                                                                                 "/cam0/keypoints": 30}
    capsys.readouterr()
    assert main(["make-bag", "-o", str(builtin_bag), "--motion", "builtin"]) == 2
    assert "scene.mcap: exists already" in capsys.readouterr().err


@pytest.mark.skipif(not DEFAULT_CMU_ROOT.is_dir(), reason=f"CMU mocap data not found at {DEFAULT_CMU_ROOT}")
def test_make_bag_from_cmu_test_subjects(tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "cmu.mcap"
    assert main(["make-bag", "-o", str(out), "--frames", "20", "--cameras", "2", "--format", "yolo",
                 "--dropout", "cam1:5-9", "--seed", "3"]) == 0
    text = capsys.readouterr().out
    assert "of CMU 02_" in text or "of CMU 49_" in text  # the held-out test subjects
    with BagReader(out) as reader:
        assert reader.topics["/cam1/yolo/detections"].count == 15


def test_eval_json_reports_lifter_and_triangulation(builtin_bag: Path, lifter_model_path: Path, tmp_path: Path,
                                                    capsys: Any) -> None:
    summary = _eval_json(capsys, str(builtin_bag), "--model", str(lifter_model_path), "--out", str(tmp_path))
    assert summary["frames"] == 30 and summary["ground_truth"]
    for method in ("lifter", "triangulation"):
        assert 0 < summary[method]["mpjpe_mm"] < 100
        assert 0 < summary[method]["mpjpe_kpstar_mm"] < 100
        assert set(summary[method]["per_joint"]["left_wrist"]) == {"mpjpe_mm", "pck50", "pck100", "pck150"}
    for name in ("lifted.mcap", "report.json", "report.md", "per_joint_error.png", "error_over_time.png"):
        assert (tmp_path / name).is_file(), name


def test_eval_world_up_in_any_frame(builtin_bag: Path, lifter_model_path: Path, tmp_path: Path,
                                    capsys: Any) -> None:
    """``rumpl reframe`` to y up, then ``rumpl eval``: the same metrics as z up, the up reported in the new frame."""
    yup = tmp_path / "yup.mcap"
    assert main(["reframe", str(builtin_bag), str(yup), "--frame", "yup"]) == 0
    base = _eval_json(capsys, str(builtin_bag), "--model", str(lifter_model_path), "--out", str(tmp_path / "z"),
                      "--no-plots")
    turned = _eval_json(capsys, str(yup), "--model", str(lifter_model_path), "--out", str(tmp_path / "y"), "--no-plots")
    for method in ("lifter", "triangulation"):
        assert turned[method]["mpjpe_mm"] == pytest.approx(base[method]["mpjpe_mm"], abs=1e-3)
    assert turned["world_up"]["up"][1] == pytest.approx(base["world_up"]["up"][2], abs=1e-6)  # old z is new y
    given = _eval_json(capsys, str(yup), "--model", str(lifter_model_path), "--out", str(tmp_path / "g"),
                       "--no-plots", "--world-up", "0,1,0")
    assert given["world_up"]["source"] == "configured" and given["lifter"]["mpjpe_mm"] > 0
    assert main(["eval", str(yup), "--model", str(lifter_model_path), "--out", str(tmp_path / "bad"),
                 "--world-up", "up"]) == 2
    assert "world_up: 'up' is not" in capsys.readouterr().err


def test_eval_camera_subset(builtin_bag: Path, lifter_model_path: Path, tmp_path: Path, capsys: Any) -> None:
    summary = _eval_json(capsys, str(builtin_bag), "--model", str(lifter_model_path), "--out", str(tmp_path),
                         "--cameras", "cam0,cam2", "--no-plots")
    assert [c["name"] for c in summary["cameras"]] == ["cam0", "cam2"]
    assert summary["lifter"]["mpjpe_mm"] > 0


def test_eval_without_ground_truth_still_writes_the_output_bag(builtin_bag: Path, lifter_model_path: Path,
                                                               tmp_path: Path, capsys: Any) -> None:
    bare = tmp_path / "bare.mcap"
    with BagReader(builtin_bag) as reader, BagWriter(bare, make_typestore()) as out:
        keep = [t for t in reader.topics.values() if t.name != "/ground_truth/skeletons"]
        for t in keep:
            out.add_topic(t.name, t.msgtype)
        for m in reader.messages([t.name for t in keep]):
            out.write_raw(m.topic, m.log_time_ns, m.raw)
    summary = _eval_json(capsys, str(bare), "--model", str(lifter_model_path), "--out", str(tmp_path / "ev"))
    assert not summary["ground_truth"] and summary["lifter"] is None and summary["frames"] == 30
    with BagReader(tmp_path / "ev" / "lifted.mcap") as reader:
        assert reader.topics["/lifter_node/skeletons"].count == 30


def test_eval_of_a_truncated_bag_is_a_clear_error(builtin_bag: Path, lifter_model_path: Path, tmp_path: Path,
                                                  capsys: Any) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(builtin_bag.read_bytes()[:5000])
    capsys.readouterr()
    assert main(["eval", str(cut), "--model", str(lifter_model_path), "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err
    assert "rumpl eval: error:" in err and "cut.mcap" in err and "Traceback" not in err


def test_eval_without_a_model_says_what_is_missing(builtin_bag: Path, tmp_path: Path, capsys: Any,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    from rumpl_ros import resources

    def missing() -> Path:
        raise resources.ResourceNotFoundError("not shipped")

    monkeypatch.setattr(resources, "default_model_path", missing)
    capsys.readouterr()
    assert main(["eval", str(builtin_bag), "--out", str(tmp_path)]) == 2
    assert "no trained lifter model is shipped yet" in capsys.readouterr().err
    summary = _eval_json(capsys, str(builtin_bag), "--no-model", "--out", str(tmp_path), "--no-plots")
    assert "zero-correction" in summary["model"] and summary["lifter"]["mpjpe_mm"] > 0


@pytest.mark.skipif(pose2sim_demo_dir() is None, reason="shared data (pose2sim_demo) not found: "
                    "set RUMPL_SHARED_DATA or see rumpl_ros.datasets.shared_data_dir()")
def test_convert_pose2sim_demo_then_eval(lifter_model_path: Path, tmp_path: Path, capsys: Any) -> None:
    session = pose2sim_demo_dir()
    trial = session / "S00_P00_SingleParticipant" / "S00_P00_T01_BalancingTrial"
    dirs = ",".join(str(trial / "pose" / f"cam0{i}_json") for i in range(1, 5))
    out = tmp_path / "pose2sim.mcap"
    assert main(["convert", "--calibration", str(session / "S00_Calibration" / "Calib_qualisys.toml"),
                 "--openpose-dirs", dirs, "--trc", str(trial / "pose-3d" / "S00_P00_T01_BalancingTrial_0-100.trc"),
                 "-o", str(out), "--fps", "60"]) == 0
    with BagReader(out) as reader:
        counts = {name: t.count for name, t in reader.topics.items()}
    assert counts["/cam_01/keypoints"] == 100 and counts["/ground_truth/skeletons"] == 100
    summary = _eval_json(capsys, str(out), "--model", str(lifter_model_path), "--out", str(tmp_path / "ev"),
                         "--no-plots")
    assert [c["name"] for c in summary["cameras"]] == ["cam_01", "cam_02", "cam_03", "cam_04"]
    assert summary["frames"] == 100
    # The TRC is itself triangulated from these detections (13 COCO joints): agreement on the limbs is close.
    assert summary["triangulation"]["mpjpe_kpstar_mm"] < 60


def test_demo_runs_the_node_on_a_bag(builtin_bag: Path, lifter_model_path: Path, tmp_path: Path, capsys: Any) -> None:
    assert main(["demo", "--bag", str(builtin_bag), "--model", str(lifter_model_path), "--out", str(tmp_path),
                 "--rate", "2"]) == 0
    text = capsys.readouterr().out
    assert "live node" in text and "offline eval" in text and "triangulation" in text
    assert (tmp_path / "lifted.mcap").is_file() and (tmp_path / "offline" / "report.json").is_file()
    with BagReader(tmp_path / "lifted.mcap") as reader:
        assert reader.topics["/lifter_node/skeletons"].count >= 20


def test_no_model_means_the_zero_correction_stand_in_even_when_a_model_ships(builtin_bag: Path, tmp_path: Path,
                                                                             capsys: Any) -> None:
    summary = _eval_json(capsys, str(builtin_bag), "--no-model", "--out", str(tmp_path), "--no-plots")
    assert "zero-correction" in summary["model"] and "zero-correction" in summary["model_note"]
    # its output is the starting estimate: the triangulation, wherever triangulation has a joint
    assert summary["lifter"]["mpjpe_common_mm"] == pytest.approx(summary["triangulation"]["mpjpe_common_mm"], abs=0.05)
