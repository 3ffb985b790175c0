"""A real MCAP bag (``rumpl make-bag --out-of-view``) where a person leaves one of two cameras' views for
two seconds, replayed by ``rumpl eval --single-view on`` with the shipped model: one track id throughout,
a skeleton every frame, the single-camera frames flagged (``views`` in the lifted bag's cloud), never NaN
and never behind the camera; the report's breakdown by cameras."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from msg_adapters import pointcloud2_to_skeleton_frame, read_skeleton_points
from rumpl_ros.bag import BagReader
from rumpl_ros.bag.replay import SKELETONS_TOPIC
from rumpl_ros.bag.synthetic import OUT_OF_VIEW_RAMP_FRAMES, SyntheticBagConfig, parse_out_of_view, synthesize_scene
from rumpl_ros.cli.main import main
from rumpl_ros.geometry import load_cameras

FRAMES, FIRST, LAST = 150, 45, 104  # cam1 loses the person for 60 frames: 2 s at 30 fps


@pytest.fixture(scope="module")
def leave_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("single_view") / "leave.mcap"
    assert main(["make-bag", "-o", str(bag), "--motion", "builtin", "--cameras", "2", "--frames", str(FRAMES),
                 "--out-of-view", f"cam1:{FIRST}-{LAST}"]) == 0
    return bag


def test_out_of_view_removes_the_person_from_one_camera_only() -> None:
    cfg = SyntheticBagConfig(frames=80, cameras=2, motion="builtin", out_of_view=(parse_out_of_view("cam1:30-49"),))
    scene = synthesize_scene(cfg)
    seen = scene.confidence > 0  # (F, V, 17)
    assert not seen[30:50, 1].any() and seen[30:50, 0].sum(axis=-1).min() >= 12
    ramp = seen[30 - OUT_OF_VIEW_RAMP_FRAMES:30, 1].sum(axis=-1)  # leaving joint by joint
    assert ramp[0] > ramp[-1] and seen[:10, 1].sum(axis=-1).min() >= 12
    assert scene.published.all()  # the camera keeps publishing
    with pytest.raises(ValueError, match="FIRST-LAST"):
        parse_out_of_view("cam1:50")
    with pytest.raises(ValueError, match="not one of"):
        SyntheticBagConfig(cameras=2, out_of_view=(parse_out_of_view("cam5:1-2"),))


def test_leaving_one_view_for_two_seconds(leave_bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "ev"
    assert main(["eval", str(leave_bag), "--single-view", "on", "--out", str(out), "--no-plots",
                 "--no-progress"]) == 0
    summary = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert summary["single_view"] is True and summary["sets"] == FRAMES
    cams = load_cameras(leave_bag.with_name("leave.cameras.yaml"))
    with BagReader(out / "lifted.mcap") as reader:
        msgs = [reader.deserialize(m) for m in reader.messages([SKELETONS_TOPIC])]
    assert len(msgs) == FRAMES
    frames = [pointcloud2_to_skeleton_frame(m) for m in msgs]
    t0 = frames[0].stamp_ns
    index = [round((f.stamp_ns - t0) * 30e-9) for f in frames]
    assert all(len(f.skeletons) == 1 for f in frames), "a skeleton every frame"
    ids = {f.skeletons[0].person_id for f in frames[3:]}
    assert len(ids) == 1 and min(ids) >= 0, f"one track id throughout, got {ids}"
    for k, (f, msg) in zip(index, zip(frames, msgs, strict=True), strict=True):
        (sk,) = f.skeletons
        views = read_skeleton_points(msg).views
        assert views is not None and len(set(views.tolist())) == 1
        if FIRST <= k <= LAST:
            assert sk.views == 1, f"frame {k} not flagged single-view"
        elif k < FIRST - OUT_OF_VIEW_RAMP_FRAMES - 1 or k > LAST + OUT_OF_VIEW_RAMP_FRAMES + 1:
            assert sk.views == 2, f"frame {k}: views {sk.views}"
        pts = sk.joints_world_m[sk.valid]
        assert np.isfinite(pts).all() and sk.valid.sum() >= 10
        depth = (pts @ cams["cam0"].R.T + cams["cam0"].t)[:, 2]
        assert (depth > 0.3).all(), f"frame {k}: a joint behind cam0"
    by = summary["by_views"]
    assert by["by_person_views"]["1"]["person_frames"] >= LAST - FIRST + 1
    assert by["single_view"]["with_track"]["person_frames"] >= LAST - FIRST + 1
    assert by["single_view"]["with_track"]["mpjpe_mm"] < 450
    assert by["coverage"]["true_joints_detected"] > 97
    assert "By number of cameras" in (out / "report.md").read_text(encoding="utf-8")


def test_without_single_view_the_person_is_lost(leave_bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "ev"
    assert main(["eval", str(leave_bag), "--single-view", "off", "--out", str(out), "--no-plots", "--json",
                 "--no-progress"]) == 0
    summary = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert "1" not in summary["by_views"]["by_person_views"]
    assert summary["by_views"]["coverage"]["all_true_joints"] < 70
    assert summary["by_views"]["by_true_joint_views"]["1"]["coverage"] < 40  # (those of two-view people)
