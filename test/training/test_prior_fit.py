"""Pose-prior refiner fit (``rumpl train-prior``): fit, export and load; the geometry, no-face, graft and
warm-start options; the fitting set of a yaw-frame refiner."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.network import RumplLifter, upgrade_state_dict
from rumpl_ros.skeleton import FACE_INDICES


def _inputs(b: int, v: int, seed: int) -> tuple[torch.Tensor, ...]:
    """Random network inputs: ``b`` persons, ``v`` views, unit ray directions (the tests compare networks on them)."""
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(b, v, 17, LifterConfig().ray_features, generator=g)
    conf = torch.rand(b, v, 17, generator=g)
    mask = torch.rand(b, v, 17, generator=g) > 0.2
    init = torch.randn(b, 17, 3, generator=g) * 0.2
    state = (torch.rand(b, 17, 2, generator=g) > 0.5).float()
    feats[..., 0:3] /= torch.linalg.vector_norm(feats[..., 0:3], dim=-1, keepdim=True)
    return feats, conf, mask, init, state


def test_train_prior_fits_exports_and_loads(tiny_checkpoint: Path, tmp_path: Path) -> None:
    from rumpl_ros.cli.main import main
    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.training.export import export_checkpoint

    out = tmp_path / "prior"
    assert main(["train-prior", str(tiny_checkpoint), "--out", str(out), "--samples", "3000",
                 "--steps", "600", "--width", "256", "--lr", "0.003", "--threads", "1"]) == 0
    report = json.loads((out / "prior.json").read_text())
    assert report["fitting_error_after_mm"] < report["fitting_error_before_mm"] - 0.4  # mm, seeded
    ckpt = torch.load(out / "best.pt", weights_only=False)
    assert ckpt["model_config"]["prior_width"] == 256 and ckpt["history"][-1]["prior"] is True
    assert ckpt["model_config"]["prior_max_correction_m"] == 2.0  # the default bound
    lifter = Lifter(export_checkpoint(out / "best.pt", tmp_path / "prior.ts"))
    assert lifter.meta["model_config"]["prior_width"] == 256
    # A missing checkpoint is a clear error, not a traceback.
    assert main(["train-prior", str(tmp_path / "missing.pt"), "--out", str(out)]) == 2


def test_train_prior_with_geometry_zero_tri_head_and_no_face(tiny_checkpoint: Path, tmp_path: Path) -> None:
    from rumpl_ros.cli.main import main
    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.training.export import export_checkpoint, load_checkpoint_model

    out = tmp_path / "prior"
    assert main(["train-prior", str(tiny_checkpoint), "--out", str(out), "--samples", "2000",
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


def _save_with_refiner(run_ckpt: Path, out: Path, *, zero_tri_head: bool, seed: int) -> Path:
    """``run_ckpt``'s transformer with a random geometry refiner (bounded) and a split head, saved as a checkpoint."""
    from rumpl_ros.training.export import load_checkpoint_model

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


def test_graft_refiner_keeps_the_donors_triangulated_joints(tiny_config: Path, tiny_checkpoint: Path,
                                                            tmp_path: Path) -> None:
    """``train-prior --refiner-from``: the donor's refiner on another transformer, no fit. Triangulated joints
    are exactly the donor's, the other joints the new transformer's; a donor whose transformer moves
    triangulated joints, or one without a refiner, is refused."""
    from rumpl_ros.cli.main import main
    from rumpl_ros.training.export import load_checkpoint_model
    from rumpl_ros.training.prior import graft_prior
    from rumpl_ros.training.train import load_train_config, train

    train(load_train_config(tiny_config, steps=2, seed=1), tmp_path / "b", progress=False)
    donor_path = _save_with_refiner(tiny_checkpoint, tmp_path / "donor.pt", zero_tri_head=True, seed=0)
    out = tmp_path / "grafted"
    assert main(["train-prior", str(tmp_path / "b" / "last.pt"), "--refiner-from", str(donor_path),
                 "--out", str(out), "--threads", "1"]) == 0
    grafted, ckpt = load_checkpoint_model(out / "best.pt")
    donor, _ = load_checkpoint_model(donor_path)
    new, _ = load_checkpoint_model(tmp_path / "b" / "last.pt")
    assert ckpt["model_config"]["prior_geometry"] is True and ckpt["model_config"]["prior_max_correction_m"] == 0.1
    x = _inputs(4, 3, seed=5)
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
    moving = _save_with_refiner(tiny_checkpoint, tmp_path / "moving.pt", zero_tri_head=False, seed=0)
    for bad, why in ((moving, "moves triangulated joints"), (tiny_checkpoint, "no pose-prior refiner")):
        with pytest.raises(ValueError, match=why):
            graft_prior(tmp_path / "b" / "last.pt", bad, tmp_path / "refused")
        assert main(["train-prior", str(tmp_path / "b" / "last.pt"), "--refiner-from", str(bad),
                     "--out", str(tmp_path / "refused")]) == 2


def test_warm_started_fit_begins_from_the_given_refiner(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """``train-prior --init-refiner``: the fit starts from that refiner, not a fresh one (a vanishing learning
    rate keeps it); a refiner of another shape, or one fitted without --zero-tri-head, is refused."""
    from rumpl_ros.cli.main import main
    from rumpl_ros.training.export import load_checkpoint_model

    run = str(tiny_checkpoint)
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


def test_fitting_set_of_a_yaw_refiner_is_in_its_frame(tiny_config: Path, tiny_checkpoint: Path) -> None:
    """``collect_samples`` turns the start and the truth into the refiner's frame, where its corrections are:
    the fitting-set error of a (random) yaw refiner equals the whole lifter's error in world axes."""
    from rumpl_ros.model.features import POSITION_SCALE_M
    from rumpl_ros.model.network import upgrade_state_dict
    from rumpl_ros.training.export import load_checkpoint_model
    from rumpl_ros.training.prior import PriorTrainConfig, collect_samples, fitting_error_mm
    from rumpl_ros.training.train import _make_data, batch_to_inputs, load_train_config, to_tensors

    train_cfg = load_train_config(tiny_config, steps=2)
    plain, _ = load_checkpoint_model(tiny_checkpoint)
    cfg = dataclasses.replace(plain.config, prior_width=32, prior_geometry=True, prior_yaw=True)
    model = RumplLifter(cfg)
    model.load_state_dict(upgrade_state_dict(plain.state_dict(), plain.config, cfg))
    torch.manual_seed(0)
    with torch.no_grad():
        model.prior.out.weight.normal_(0, 3.0)
    model.eval()
    gen = _make_data(train_cfg)[0]
    pcfg = PriorTrainConfig(width=32, samples=256, chunk=256, views=(2,), view_weights=(1.0,), geometry=True, yaw=True)
    data = collect_samples(model, gen, pcfg, np.random.default_rng(0), progress=False)
    rng = np.random.default_rng(0)  # the same draws again
    rng.choice(pcfg.views, p=[1.0])
    batch = gen.sample(rng, pcfg.chunk, num_views=2)
    inp = batch_to_inputs(batch)
    keep = inp.init_state[..., 0].any(axis=1)
    with torch.inference_mode():
        out = model(*to_tensors(inp)).numpy()[keep]
    target = ((batch.joints_world - inp.centre_world[:, None, :]) / POSITION_SCALE_M)[keep]
    tri = inp.init_state[keep][..., 0] > 0
    world_mm = np.linalg.norm(out - target, axis=-1)[tri].mean() * POSITION_SCALE_M * 1000.0
    assert data.features.shape[0] == int(keep.sum())
    fit_mm = fitting_error_mm(model.prior, data, cfg.correction_scale_tri)
    assert fit_mm == pytest.approx(world_mm, abs=1e-3)
    assert fit_mm != pytest.approx(fitting_error_mm(None, data, cfg.correction_scale_tri), abs=1.0)  # it corrects
