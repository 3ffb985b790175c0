"""Pose-prior refiner: neutral when added, only moves triangulated joints, trains, exports, loads."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
import torch
from test_fast_network import _geometry_inputs  # test/model is on sys.path (no __init__)
from test_network import CFG, _inputs

from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.network import GEOMETRY_FEATURE_SCALE, RumplLifter, triangulation_geometry, upgrade_state_dict


def test_added_refiner_is_neutral_then_moves_only_triangulated_joints() -> None:
    torch.manual_seed(0)
    base = RumplLifter(CFG).eval()
    with_prior_cfg = dataclasses.replace(CFG, prior_width=48)
    model = RumplLifter(with_prior_cfg).eval()
    model.load_state_dict(upgrade_state_dict(base.state_dict(), CFG, with_prior_cfg))
    x = _inputs(4, 3, seed=2)
    torch.testing.assert_close(model(*x), base(*x), atol=0, rtol=0)
    with torch.no_grad():
        model.prior.out.weight.normal_(0, 0.1)
    moved = (model(*x) - base(*x)).abs().amax(dim=-1) > 0
    assert torch.equal(moved, x[4][..., 0] > 0.5)
    scripted = torch.jit.script(model)
    torch.testing.assert_close(scripted(*x), model(*x), atol=1e-6, rtol=0)
    # Removing the refiner maps back to the plain network.
    plain = RumplLifter(CFG).eval()
    plain.load_state_dict(upgrade_state_dict(model.state_dict(), with_prior_cfg, CFG))
    torch.testing.assert_close(plain(*x), base(*x), atol=0, rtol=0)
    with pytest.raises(ValueError, match="prior_width"):
        LifterConfig(prior_width=-1)


def test_train_prior_fits_exports_and_loads(tiny_config: Path, tmp_path: Path) -> None:
    from rumpl_ros.cli.main import main
    from rumpl_ros.model.export import export_checkpoint
    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.model.train import load_train_config, train

    train(load_train_config(tiny_config, steps=2), tmp_path / "run", progress=False)
    out = tmp_path / "prior"
    assert main(["train-prior", str(tmp_path / "run" / "last.pt"), "--out", str(out), "--samples", "3000",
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


@pytest.mark.parametrize("options", [{"prior_width": 64}, {"prior_width": 64, "prior_max_correction_m": 0.02},
                                     {"split_head": True, "init_input_scale": 10.0, "prior_width": 32},
                                     {"prior_width": 64, "prior_geometry": True},
                                     {"split_head": True, "prior_width": 32, "prior_max_correction_m": 0.02,
                                      "prior_geometry": True}])
def test_fast_runtime_reproduces_models_with_refiner_and_split_head(tmp_path: Path, options: dict) -> None:
    import numpy as np

    from rumpl_ros.model.config import preset
    from rumpl_ros.model.export import export_model
    from rumpl_ros.model.runtime import Lifter

    cfg = dataclasses.replace(preset("small"), **options)
    torch.manual_seed(3)
    model = RumplLifter(cfg).eval()
    with torch.no_grad():
        model.head_weight.normal_(0, 0.1)
        model.prior.out.weight.normal_(0, 0.1)
        if cfg.split_head:
            model.head_tri_weight.normal_(0, 0.1)
    path = export_model(model, tmp_path / "m.ts")
    fast, plain = Lifter(path, fast=True, backend="torchscript"), Lifter(path, fast=False)
    assert fast.fast_path and not plain.fast_path
    for x in (_inputs(5, 4, seed=9), _geometry_inputs(5, 4, seed=9)):
        with torch.inference_mode():
            a = fast._module(*x)
            b = torch.jit.load(str(path))(*x)
        np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-6, rtol=0)


def test_refiner_correction_is_bounded() -> None:
    cfg = dataclasses.replace(CFG, prior_width=32, prior_max_correction_m=0.03)
    torch.manual_seed(1)
    capped = RumplLifter(cfg).eval()
    free = RumplLifter(dataclasses.replace(cfg, prior_max_correction_m=0.0)).eval()
    with torch.no_grad():
        capped.prior.out.weight.normal_(0, 1.0)  # corrections of metres
    free.load_state_dict(capped.state_dict())
    plain = RumplLifter(CFG).eval()
    plain.load_state_dict(upgrade_state_dict(capped.state_dict(), cfg, CFG))
    x = _inputs(4, 3, seed=4)
    with torch.no_grad():
        base = plain(*x)
        moved_capped = torch.linalg.vector_norm(capped(*x) - base, dim=-1) * 4.0
        moved_free = torch.linalg.vector_norm(free(*x) - base, dim=-1) * 4.0
    assert moved_free.max() > 0.1 and moved_capped.max() <= 0.03 + 1e-6
    small = moved_free < 0.03
    torch.testing.assert_close(moved_capped[small], moved_free[small])
    with pytest.raises(ValueError, match="prior_max_correction_m"):
        LifterConfig(prior_max_correction_m=-1.0)


def test_refiner_reads_the_triangulation_geometry() -> None:
    """With ``prior_geometry`` the refiner's inputs are the plain ones, then 7 geometry values per joint.

    Joint-major (joint j at 6 J + 7 j), zero at joints without a triangulated start; turning the
    rays of one triangulated joint (same start, flags, confidences) changes the refiner's output,
    which the refiner without geometry never sees.
    """
    j = CFG.num_joints
    cfg = dataclasses.replace(CFG, prior_width=32, prior_geometry=True)
    torch.manual_seed(2)
    geo = RumplLifter(cfg).eval()
    with torch.no_grad():
        geo.prior.out.weight.normal_(0, 0.1)
    plain = RumplLifter(dataclasses.replace(cfg, prior_geometry=False)).eval()
    state = geo.state_dict()
    plain.load_state_dict({**state, "prior.fc1.weight": state["prior.fc1.weight"][:, : 6 * j]})
    x = _geometry_inputs(3, 4, seed=3)
    feats, conf, mask, init, flags = x
    tri = flags[..., 0]
    with torch.no_grad():
        f_geo, f_plain = geo.prior.features(*x), plain.prior.features(*x)
        assert f_geo.shape == (3, 13 * j) and f_plain.shape == (3, 6 * j)
        torch.testing.assert_close(f_geo[:, : 6 * j], f_plain, rtol=0, atol=0)
        want = triangulation_geometry(feats, conf, mask) * GEOMETRY_FEATURE_SCALE * tri[..., None]
        torch.testing.assert_close(f_geo[:, 6 * j :].reshape(3, j, 7), want, rtol=0, atol=0)
        assert (want[tri == 0] == 0).all() and (want[tri > 0] != 0).any(-1).all()
        # (the geometry's own weights zeroed: the plain refiner)
        silent = RumplLifter(cfg).eval()
        silent.load_state_dict(state)
        silent.prior.fc1.weight[:, 6 * j :] = 0.0
        torch.testing.assert_close(silent.prior(*x), plain.prior(*x), rtol=0, atol=1e-7)
        # Turn the rays of a triangulated joint of person 0 about the vertical axis.
        k = int(torch.nonzero(tri[0])[0, 0])
        turned = feats.clone()
        c, s = math.cos(0.4), math.sin(0.4)
        rot = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        turned[0, :, k, 0:3] = turned[0, :, k, 0:3] @ rot.T
        y = (turned, conf, mask, init, flags)
        moved = (geo.prior(*y) - geo.prior(*x)).abs().amax(-1)
        assert (moved[0][tri[0] > 0] > 1e-4).all() and (moved[0][tri[0] == 0] == 0).all()
        torch.testing.assert_close(moved[1:], torch.zeros_like(moved[1:]), rtol=0, atol=0)  # other persons
        torch.testing.assert_close(plain.prior(*y), plain.prior(*x), rtol=0, atol=0)
        scripted = torch.jit.script(geo)
        torch.testing.assert_close(scripted(*y), geo(*y), atol=1e-6, rtol=0)
    # The geometry option on or off is a fresh refiner (its inputs differ).
    upgraded = upgrade_state_dict(plain.state_dict(), dataclasses.replace(cfg, prior_geometry=False), cfg)
    assert upgraded["prior.fc1.weight"].shape == (32, 13 * j) and not upgraded["prior.out.weight"].any()
