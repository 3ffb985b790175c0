"""Refiner options: rig-geometry inputs, a transformer that leaves triangulated joints, no face corrections."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from test_network import CFG, _inputs  # test/model is on sys.path (no __init__)

from rumpl_ros.model.network import RumplLifter, triangulation_geometry, upgrade_state_dict
from rumpl_ros.skeleton import FACE_INDICES


def _unit_dirs(feats: torch.Tensor) -> torch.Tensor:
    feats = feats.clone()
    feats[..., 0:3] = feats[..., 0:3] / torch.linalg.vector_norm(feats[..., 0:3], dim=-1, keepdim=True)
    return feats


def test_triangulation_geometry_is_the_inverse_of_the_direction_matrix() -> None:
    feats, conf, mask, _, _ = _inputs(3, 4, seed=5)
    feats = _unit_dirs(feats)
    geo = triangulation_geometry(feats, conf, mask)
    assert geo.shape == (3, 17, 7)
    d = feats[..., 0:3].double()
    w = (conf * mask).double()
    a = (w[..., None, None] * (torch.eye(3, dtype=torch.float64) - d[..., :, None] * d[..., None, :])).sum(1)
    a = a / w.sum(1).clamp_min(1e-6)[..., None, None] + 0.01 * torch.eye(3, dtype=torch.float64)
    inv = torch.linalg.inv(a)[..., [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    expected = torch.sign(inv) * torch.log1p(inv.abs())
    torch.testing.assert_close(geo[..., :6].double(), expected, atol=1e-4, rtol=1e-4)
    # A masked view's ray does not count, whatever it holds.
    garbage = feats.clone()
    garbage[~mask] = 7.0
    torch.testing.assert_close(triangulation_geometry(garbage, conf, mask), geo, atol=0, rtol=0)


def test_two_close_views_are_uncertain_along_their_bisector() -> None:
    feats = torch.zeros(1, 2, 17, 14)
    half = torch.deg2rad(torch.tensor(10.0))  # rays 20 degrees apart, both in the x-y plane, bisector along x
    feats[0, 0, :, 0:3] = torch.tensor([torch.cos(half), torch.sin(half), 0.0])
    feats[0, 1, :, 0:3] = torch.tensor([torch.cos(half), -torch.sin(half), 0.0])
    geo = triangulation_geometry(feats, torch.ones(1, 2, 17), torch.ones(1, 2, 17, dtype=torch.bool))
    cxx, cyy, czz = geo[0, 0, 0], geo[0, 0, 1], geo[0, 0, 2]
    assert cxx > cyy + 2.0 and cxx > czz + 2.0  # log1p units: many times larger along the depth


def test_switching_geometry_on_starts_a_fresh_neutral_refiner() -> None:
    """A trained refiner mapped onto geometry inputs restarts at zero: the whole lifter equals the plain network.

    (What the geometry inputs are and that they reach the output: test_prior.py
    ``test_refiner_reads_the_triangulation_geometry``.)
    """
    torch.manual_seed(0)
    src_cfg = dataclasses.replace(CFG, prior_width=32)
    src = RumplLifter(src_cfg).eval()
    with torch.no_grad():
        src.prior.out.weight.normal_(0, 0.1)
    geo_cfg = dataclasses.replace(src_cfg, prior_geometry=True)
    geo = RumplLifter(geo_cfg).eval()
    geo.load_state_dict(upgrade_state_dict(src.state_dict(), src_cfg, geo_cfg))
    assert geo.prior.fc1.in_features == 13 * 17
    plain = RumplLifter(CFG).eval()
    plain.load_state_dict(upgrade_state_dict(src.state_dict(), src_cfg, CFG))
    x = _inputs(2, 3, seed=1)
    x = (_unit_dirs(x[0]), *x[1:])
    torch.testing.assert_close(geo(*x), plain(*x), atol=0, rtol=0)


def test_train_prior_with_geometry_zero_tri_head_and_no_face(tiny_config: Path, tmp_path: Path) -> None:
    from rumpl_ros.cli.main import main
    from rumpl_ros.model.export import export_checkpoint, load_checkpoint_model
    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.model.train import load_train_config, train

    train(load_train_config(tiny_config, steps=2), tmp_path / "run", progress=False)
    out = tmp_path / "prior"
    assert main(["train-prior", str(tmp_path / "run" / "last.pt"), "--out", str(out), "--samples", "2000",
                 "--steps", "300", "--width", "64", "--lr", "0.003", "--threads", "1",
                 "--geometry", "--zero-tri-head", "--no-face"]) == 0
    model, ckpt = load_checkpoint_model(out / "best.pt")
    cfg = ckpt["model_config"]
    assert cfg["prior_geometry"] is True and cfg["split_head"] is True
    assert not model.head_tri_weight.any() and not model.head_tri_bias.any()
    face_rows = [3 * j + k for j in FACE_INDICES for k in range(3)]
    assert not model.prior.out.weight[face_rows].any() and not model.prior.out.bias[face_rows].any()
    assert model.prior.out.weight.abs().sum() > 0  # the body rows were fitted
    x = _inputs(4, 3, seed=3)
    x = (_unit_dirs(x[0]), *x[1:])
    with torch.no_grad():
        y = model(*x)
    tri = x[4][..., 0] > 0.5
    # Triangulated face joints stay exactly at the start; triangulated body joints move.
    face = torch.zeros(17, dtype=torch.bool)
    face[list(FACE_INDICES)] = True
    moved = (y - x[3]).abs().amax(dim=-1) > 0
    assert not moved[tri & face].any()
    assert moved[tri & ~face].any()
    lifter = Lifter(export_checkpoint(out / "best.pt", tmp_path / "geo.ts"))
    assert lifter.meta["model_config"]["prior_geometry"] is True


def test_real_second_check_trials(tmp_path: Path) -> None:
    from rumpl_ros import datasets
    from rumpl_ros.evaluation.real import EXTRA_TRIALS, evaluate_pose2sim_extra, load_pose2sim_trial

    demo = datasets.pose2sim_demo_dir()
    if demo is None:
        pytest.skip("Pose2Sim demo data not found (set RUMPL_SHARED_DATA to the shared data folder)")
    trial, trc_glob = next(iter(EXTRA_TRIALS.values()))
    cams, px, cf = load_pose2sim_trial(demo, trial, trc_glob)
    assert len(cams) == 4 and px.shape[1:] == (4, 17, 2) and (cf > 0.3).mean() > 0.5
    # The two participants are different people: their picked detections differ.
    names = list(EXTRA_TRIALS)
    _, px2, _ = load_pose2sim_trial(demo, *EXTRA_TRIALS[names[1]])
    assert np.abs(np.nan_to_num(px - px2)).mean() > 50.0  # pixels
    from rumpl_ros.evaluation.real import evaluate_pose2sim, format_real_table
    from rumpl_ros.model.runtime import Lifter

    result = evaluate_pose2sim(Lifter(), demo, trial, trc_glob)
    assert len(result["pairs"]) == 6
    mean = result["mean"]
    assert all(math.isfinite(x) for x in mean.values())
    # The 4-camera reference shares the pair's detections; the other two cameras do not.
    assert mean["triangulation_vs_others_kpstar_mm"] > mean["triangulation_kpstar_mm"] + 10.0
    assert "vs the other cameras" in format_real_table(result)
    with pytest.raises(datasets.DatasetError, match="no TRC file"):
        load_pose2sim_trial(demo, trial, "*_P9_*.trc")
    # A trial that is not there is skipped (with a warning), not an error.
    empty = tmp_path / "demo"
    (empty / "S00_Calibration").mkdir(parents=True)
    calib = Path("S00_Calibration") / "Calib_qualisys.toml"
    (empty / calib).write_bytes((demo / calib).read_bytes())
    assert evaluate_pose2sim_extra(None, empty) == {}  # type: ignore[arg-type]


def _save_with_refiner(run_ckpt: Path, out: Path, *, zero_tri_head: bool, seed: int) -> Path:
    """``run_ckpt``'s transformer with a random geometry refiner (bounded) and a split head, saved as a checkpoint."""
    from rumpl_ros.model.export import load_checkpoint_model

    plain, ckpt = load_checkpoint_model(run_ckpt)
    cfg = dataclasses.replace(plain.config, prior_width=32, prior_geometry=True, prior_max_correction_m=0.1,
                              split_head=True)
    model = RumplLifter(cfg)
    model.load_state_dict(upgrade_state_dict(plain.state_dict(), plain.config, cfg))
    torch.manual_seed(seed)
    with torch.no_grad():
        model.prior.out.weight.normal_(0, 0.05)
        if zero_tri_head:
            model.head_tri_weight.zero_()
            model.head_tri_bias.zero_()
        else:
            model.head_tri_weight.normal_(0, 0.05)
    torch.save({**ckpt, "model": model.state_dict(), "model_config": cfg.to_dict(),
                "prior_config": {"width": 32}, "prior_source": str(run_ckpt)}, out)
    return out


def test_graft_refiner_keeps_the_donors_triangulated_joints(tiny_config: Path, tmp_path: Path) -> None:
    """``train-prior --refiner-from``: the donor's refiner on another transformer, no fit. Triangulated joints
    are exactly the donor's, the other joints the new transformer's; a donor whose transformer moves
    triangulated joints, or one without a refiner, is refused."""
    from rumpl_ros.cli.main import main
    from rumpl_ros.model.export import load_checkpoint_model
    from rumpl_ros.model.prior import graft_prior
    from rumpl_ros.model.train import load_train_config, train

    train(load_train_config(tiny_config, steps=2), tmp_path / "a", progress=False)
    train(load_train_config(tiny_config, steps=2, seed=1), tmp_path / "b", progress=False)
    donor_path = _save_with_refiner(tmp_path / "a" / "last.pt", tmp_path / "donor.pt", zero_tri_head=True, seed=0)
    out = tmp_path / "grafted"
    assert main(["train-prior", str(tmp_path / "b" / "last.pt"), "--refiner-from", str(donor_path),
                 "--out", str(out), "--threads", "1"]) == 0
    grafted, ckpt = load_checkpoint_model(out / "best.pt")
    donor, _ = load_checkpoint_model(donor_path)
    new, _ = load_checkpoint_model(tmp_path / "b" / "last.pt")
    assert ckpt["model_config"]["prior_geometry"] is True and ckpt["model_config"]["prior_max_correction_m"] == 0.1
    x = _inputs(4, 3, seed=5)
    x = (_unit_dirs(x[0]), *x[1:])
    with torch.no_grad():
        y, want_tri, want_other = grafted(*x), donor(*x), new(*x)
    tri = x[4][..., 0] > 0.5
    assert tri.any() and (~tri).any()
    torch.testing.assert_close(y[tri], want_tri[tri], rtol=0, atol=0)
    torch.testing.assert_close(y[~tri], want_other[~tri], rtol=0, atol=0)
    assert not torch.equal(want_tri[~tri], want_other[~tri])  # (the two transformers differ)
    # --max-correction replaces the donor's bound (0.1 m, not reached here) and nothing else: 1 mm is.
    rebound = tmp_path / "rebound"
    assert main(["train-prior", str(tmp_path / "b" / "last.pt"), "--refiner-from", str(donor_path),
                 "--out", str(rebound), "--threads", "1", "--max-correction", "0.001"]) == 0
    tight, tight_ckpt = load_checkpoint_model(rebound / "best.pt")
    assert tight_ckpt["model_config"]["prior_max_correction_m"] == 0.001
    assert tight_ckpt["prior_config"]["max_correction_m"] == 0.001
    tight_cfg = dataclasses.replace(donor.config, prior_max_correction_m=0.001)
    tight_donor = RumplLifter(tight_cfg).eval()
    tight_donor.load_state_dict(donor.state_dict())
    with torch.no_grad():
        y_tight, want_tight = tight(*x), tight_donor(*x)
    torch.testing.assert_close(y_tight[tri], want_tight[tri], rtol=0, atol=0)
    assert (y_tight[tri] - y[tri]).abs().max() > 0  # the 1 mm bound was active
    moving = _save_with_refiner(tmp_path / "a" / "last.pt", tmp_path / "moving.pt", zero_tri_head=False, seed=0)
    for bad, why in ((moving, "moves triangulated joints"), (tmp_path / "a" / "last.pt", "no pose-prior refiner")):
        with pytest.raises(ValueError, match=why):
            graft_prior(tmp_path / "b" / "last.pt", bad, tmp_path / "refused")
        assert main(["train-prior", str(tmp_path / "b" / "last.pt"), "--refiner-from", str(bad),
                     "--out", str(tmp_path / "refused")]) == 2


def test_warm_started_fit_begins_from_the_given_refiner(tiny_config: Path, tmp_path: Path) -> None:
    """``train-prior --init-refiner``: the fit starts from that refiner, not a fresh one (a vanishing learning
    rate keeps it); a refiner of another shape, or one fitted without --zero-tri-head, is refused."""
    from rumpl_ros.cli.main import main
    from rumpl_ros.model.export import load_checkpoint_model
    from rumpl_ros.model.train import load_train_config, train

    train(load_train_config(tiny_config, steps=2), tmp_path / "run", progress=False)
    run = str(tmp_path / "run" / "last.pt")
    common = ["--samples", "1500", "--width", "64", "--threads", "1", "--geometry", "--zero-tri-head", "--yaw"]
    assert main(["train-prior", run, "--out", str(tmp_path / "first"), "--steps", "200", "--lr", "0.003",
                 *common]) == 0
    first = tmp_path / "first" / "best.pt"
    for name, extra in (("warm", ["--init-refiner", str(first)]), ("fresh", [])):
        assert main(["train-prior", run, "--out", str(tmp_path / name), "--steps", "2", "--lr", "1e-9",
                     "--seed", "1", *common, *extra]) == 0
    want = load_checkpoint_model(first)[0].prior.state_dict()
    warm = load_checkpoint_model(tmp_path / "warm" / "best.pt")[0].prior.state_dict()
    fresh = load_checkpoint_model(tmp_path / "fresh" / "best.pt")[0].prior.state_dict()
    for key, value in want.items():
        torch.testing.assert_close(warm[key], value, atol=1e-6, rtol=0)
    assert (fresh["out.weight"] - want["out.weight"]).abs().max() > 1e-3
    ckpt = torch.load(tmp_path / "warm" / "best.pt", weights_only=False)
    assert ckpt["prior_config"]["init_refiner"] == str(first)  # the provenance is kept
    # Another width, no yaw frame, or no --zero-tri-head: refused (exit 2, nothing written).
    for args in ([*common, "--width", "32"], [a for a in common if a != "--yaw"],
                 [a for a in common if a != "--zero-tri-head"]):
        assert main(["train-prior", run, "--out", str(tmp_path / "refused"), "--steps", "2", *args,
                     "--init-refiner", str(first)]) == 2
    assert not (tmp_path / "refused" / "best.pt").exists()
