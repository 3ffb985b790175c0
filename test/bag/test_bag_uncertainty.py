"""Per-joint uncertainty through real MCAP files: ``rumpl eval`` of a bag with a model that predicts
covariances writes them into lifted.mcap (read back) and reports their calibration per camera count."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from uncertainty_helpers import export_uncertainty_model

from msg_adapters import pointcloud2_to_skeleton_frame
from rumpl_ros.bag import BagReader
from rumpl_ros.bag.replay import SKELETONS_TOPIC
from rumpl_ros.cli.main import main
from rumpl_ros.evaluation.calibration import CHI3_EXPECTED


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("models")
    return {"head": export_uncertainty_model(root / "head.ts"),
            "plain": export_uncertainty_model(root / "plain.ts", uncertainty_width=0)}


def _lifted_frames(path: Path) -> list:
    with BagReader(path) as reader:
        return [pointcloud2_to_skeleton_frame(reader.deserialize(m)) for m in reader.messages([SKELETONS_TOPIC])]


def test_eval_reports_calibration_and_the_bag_keeps_the_covariance(small_bag: Path, models: dict[str, Path],
                                                                   tmp_path: Path, capsys) -> None:
    out = tmp_path / "ev"
    assert main(["eval", str(small_bag), "--model", str(models["head"]), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "calibration of the predicted uncertainty" in printed
    summary = json.loads((out / "report.json").read_text(encoding="utf-8"))
    cal = summary["lifter"]["calibration"]
    total = cal["all"]
    assert total["count"] > 0.9 * summary["matched_rows"] * 17 and total["bad_covariance"] == 0
    assert total["expected_1sigma"] == pytest.approx(CHI3_EXPECTED["within_1sigma"])
    for key in ("within_1sigma", "within_2sigma", "axis_within_1sigma", "axis_within_2sigma", "mean_d2_over_3"):
        assert total[key] is not None and np.isfinite(total[key]), key
    assert set(cal["by_views"]) <= {"1", "2", "3"} and "3" in cal["by_views"]  # the small bag has 3 cameras
    assert sum(s["count"] for s in cal["by_views"].values()) == total["count"]
    assert (out / "calibration.png").read_bytes()[:4] == b"\x89PNG"
    assert "## Calibration of the predicted uncertainty" in (out / "report.md").read_text(encoding="utf-8")
    frames = [f for f in _lifted_frames(out / "lifted.mcap") if f.skeletons]
    assert frames
    for f in frames:
        for sk in f.skeletons:
            cov = sk.covariance_world_m2
            assert cov is not None and np.isfinite(cov[sk.valid]).all()
            assert (np.linalg.eigvalsh(cov[sk.valid]) > 0).all()


def test_eval_without_an_uncertainty_head_has_no_calibration(small_bag: Path, models: dict[str, Path],
                                                            tmp_path: Path) -> None:
    out = tmp_path / "ev"
    assert main(["eval", str(small_bag), "--model", str(models["plain"]), "--out", str(out), "--no-plots",
                 "--no-progress"]) == 0
    summary = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert "calibration" not in summary["lifter"] and summary["lifter"]["mpjpe_mm"] > 0
    assert "Calibration" not in (out / "report.md").read_text(encoding="utf-8")
    frames = [f for f in _lifted_frames(out / "lifted.mcap") if f.skeletons]
    assert frames and all(sk.covariance_world_m2 is None for f in frames for sk in f.skeletons)
    with BagReader(out / "lifted.mcap") as reader:
        msg = reader.deserialize(next(iter(reader.messages([SKELETONS_TOPIC]))))
    assert msg.point_step == 28 and [f.name for f in msg.fields][6:] == ["views"]  # no uncertainty fields


def test_reframe_turns_the_covariance_of_a_cloud() -> None:
    """``rumpl reframe`` moves a cloud's points by [R | t] and turns its covariance fields: R C R^T."""
    from msg_adapters import RosbagsTypes, make_typestore, skeleton_frame_to_pointcloud2
    from rumpl_ros.bag.reframe import _reframe_cloud, named_transform
    from rumpl_ros.types import Skeleton3D, SkeletonFrame

    rng = np.random.default_rng(4)
    q, _ = np.linalg.qr(rng.normal(size=(17, 3, 3)))
    cov = np.einsum("nij,nj,nkj->nik", q, rng.uniform(0.01, 0.08, (17, 3)) ** 2, q)
    joints = rng.normal(size=(17, 3))
    frame = SkeletonFrame(1, "world", (Skeleton3D(joints, np.ones(17), np.ones(17, bool), 0,
                                                  covariance_world_m2=cov),))
    msg = skeleton_frame_to_pointcloud2(frame, RosbagsTypes(make_typestore()))
    T = named_transform("tilted")
    moved, count = _reframe_cloud(msg, T, "/ground_truth/skeletons")
    assert count == 17
    (sk,) = pointcloud2_to_skeleton_frame(moved).skeletons
    R = T[:3, :3]
    np.testing.assert_allclose(sk.joints_world_m, joints @ R.T + T[:3, 3], atol=1e-5)
    np.testing.assert_allclose(sk.covariance_world_m2, R @ cov @ R.T, rtol=1e-4, atol=1e-9)
