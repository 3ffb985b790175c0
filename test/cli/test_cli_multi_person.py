"""Issue 8 targets end to end: ``rumpl make-bag --people 4`` -> ``rumpl eval`` with the shipped model.

The bag is made by the real ``make-bag`` code (seeded, built-in motion so no mocap data is needed:
four people on crossing paths, torso occlusion, the calibrated detector error model, shuffled
per-camera track ids), replayed through the real TorchScript model in ``LiftingSession`` with
multi-person association and tracking, and scored by ``rumpl eval``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from rumpl_ros.cli.main import main


@pytest.fixture(scope="module")
def crowd_eval(tmp_path_factory: pytest.TempPathFactory, lifter_model_path: Path) -> tuple[dict, Path]:
    """(summary, output folder) of ``rumpl eval`` on a seeded 4-person, 4-camera, 150-frame bag."""
    import contextlib
    import io

    tmp = tmp_path_factory.mktemp("crowd")
    bag = tmp / "crowd.mcap"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["make-bag", "-o", str(bag), "--motion", "builtin", "--frames", "150", "--cameras", "4",
                     "--people", "4", "--seed", "0", "--no-calibration"]) == 0
    out = tmp / "eval"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main(["eval", str(bag), "--model", str(lifter_model_path), "--out", str(out), "--json",
                     "--no-progress"]) == 0
    return json.loads(text.getvalue()), out


def test_crowd_bag_meets_the_issue_targets(crowd_eval: tuple[dict, Path]) -> None:
    summary, _ = crowd_eval
    assert summary["multi_person_mode"]  # switched on by the 4-person ground truth
    mp = summary["multi_person"]
    assert mp["frames"] == 150 and mp["people"] == 600
    assert mp["association"]["f1"] >= 0.95
    lifter, tri = mp["lifter"], mp["triangulation"]
    assert lifter["tracked_person_frames"] > 0.9 * mp["people"]  # ids were given, so the next line means something
    assert lifter["id_switches_per_1000"] < 1.0
    assert lifter["ap100"] > tri["ap100"]
    # the lifter's advantage is the joints triangulation cannot return: on returned joints they are close
    assert lifter["joint_coverage"] > tri["joint_coverage"]
    assert abs(lifter["ap100_returned"] - tri["ap100_returned"]) < 5.0
    assert abs(lifter["mpjpe_common_mm"] - tri["mpjpe_common_mm"]) < 5.0  # like for like: the same joints
    assert lifter["per_person_mpjpe_mm"] < 60 and lifter["pcp"] > 90


def test_crowd_report_is_symmetric_and_written(crowd_eval: tuple[dict, Path]) -> None:
    summary, out = crowd_eval
    mp = summary["multi_person"]
    assert set(mp["lifter"]) == set(mp["triangulation"])
    assert {"ap25", "ap50", "ap100", "ap150", "pcp", "per_person_mpjpe_mm", "id_switches",
            "id_switches_per_1000"} <= set(mp["lifter"])
    for name in ("report.json", "report.md", "multi_person.png", "lifted.mcap"):
        assert (out / name).is_file(), name
    assert json.loads((out / "report.json").read_text())["multi_person"]["association"] == mp["association"]
    assert "AP@100 %" in (out / "report.md").read_text()


def test_single_person_bag_stays_single_person(builtin_bag: Path, lifter_model_path: Path, tmp_path: Path,
                                               capsys: Any) -> None:
    capsys.readouterr()
    assert main(["eval", str(builtin_bag), "--model", str(lifter_model_path), "--out", str(tmp_path), "--json",
                 "--no-progress", "--no-plots"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["multi_person_mode"] is False and summary["multi_person"] is None


def test_projected_labels_recover_the_scene_identities() -> None:
    """``ground_truth_groups`` (projection of the ground truth) finds the writer's true person of each detection."""
    from rumpl_ros.bag.synthetic import SyntheticBagConfig, builtin_motion, synthesize_scene
    from rumpl_ros.evaluation.multi_person import ground_truth_groups
    from rumpl_ros.types import Detections2D

    scene = synthesize_scene(SyntheticBagConfig(frames=40, cameras=4, people=4, seed=3),
                             motions=[builtin_motion(60)])
    cams = {c.name: c for c in scene.cameras}
    right = total = 0
    for f in range(40):
        views, truth = {}, {}
        for v, cam in enumerate(scene.cameras):
            order = [int(p) for p in scene.person_order[f, v]]
            conf = scene.people_confidence[f, v, order]
            views[cam.name] = Detections2D(0, "", scene.people_pixels[f, v, order], conf)
            truth[cam.name] = {p: i for i, p in enumerate(order) if (scene.people_confidence[f, v, p] > 0).sum() >= 3}
        labels = ground_truth_groups(views, cams, scene.people_joints_world_m[f])
        for cam, known in truth.items():
            for p, i in known.items():
                total += 1
                right += labels[p].get(cam) == i
    assert total > 500 and right / total > 0.99
