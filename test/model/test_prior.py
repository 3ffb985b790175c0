"""Pose-prior refiner: neutral when added, only moves triangulated joints, trains, exports, loads."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from test_network import CFG, _inputs  # test/model is on sys.path (no __init__)

from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.network import RumplLifter, upgrade_state_dict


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
    assert ckpt["model_config"]["prior_max_correction_m"] == 0.2  # the default bound
    lifter = Lifter(export_checkpoint(out / "best.pt", tmp_path / "prior.ts"))
    assert lifter.meta["model_config"]["prior_width"] == 256
    # A missing checkpoint is a clear error, not a traceback.
    assert main(["train-prior", str(tmp_path / "missing.pt"), "--out", str(out)]) == 2


@pytest.mark.parametrize("options", [{"prior_width": 64}, {"prior_width": 64, "prior_max_correction_m": 0.02},
                                     {"split_head": True, "init_input_scale": 10.0, "prior_width": 32}])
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
    x = _inputs(5, 4, seed=9)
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
