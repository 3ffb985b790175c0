"""One-view refiner fit (``rumpl train-one-view``): it moves only the joints one view sees, along their
rays, lowers their held-out error, and the fitted model exports and lifts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from rumpl_ros.model.network import OneViewRefiner
from rumpl_ros.training.export import load_checkpoint_model


def test_the_refiner_moves_one_view_joints_along_their_rays_only() -> None:
    torch.manual_seed(0)
    refiner = OneViewRefiner(17, 16)
    torch.nn.init.normal_(refiner.out.weight, std=0.5)  # (a fitted refiner: non-zero steps)
    ray_features = torch.randn(3, 2, 17, 14)
    token_mask = torch.ones(3, 2, 17, dtype=torch.bool)
    token_mask[:, 1, :5] = False  # joints 0-4: one view; the rest: two views
    init_state = torch.zeros(3, 17, 2)
    init_state[:, 5:, 0] = 1.0  # the two-view joints are triangulated
    one, direction = refiner.inputs(ray_features, token_mask, init_state)
    assert one[:, :5].eq(1).all() and one[:, 5:].eq(0).all()
    unit = ray_features[:, 0, :5, 0:3] / ray_features[:, 0, :5, 0:3].norm(dim=-1, keepdim=True)
    torch.testing.assert_close(direction[:, :5], unit)
    estimate = torch.randn(3, 17, 3)
    moved = refiner(estimate, one, direction)
    step = moved - estimate
    assert step[:, 5:].abs().max() == 0  # other joints untouched
    assert step[:, :5].norm(dim=-1).min() > 0
    across = torch.linalg.cross(step[:, :5], unit, dim=-1).norm(dim=-1)
    assert across.max() < 1e-5  # along the ray


def test_train_one_view_fits_exports_and_lifts(tiny_config: Path, tiny_checkpoint: Path, tmp_path: Path) -> None:
    from rumpl_ros.cli.main import main
    from rumpl_ros.evaluation.synthetic import batch_to_arrays
    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.training.export import export_checkpoint
    from rumpl_ros.training.train import _make_data, load_train_config

    out = tmp_path / "one_view"
    assert main(["train-one-view", str(tiny_checkpoint), "--out", str(out), "--samples", "2048",
                 "--steps", "150", "--width", "32", "--threads", "1", "--truncation-prob", "0.3"]) == 0
    report = json.loads((out / "one_view.json").read_text())
    assert report["config"]["truncation_prob"] == 0.3  # (people cut by an image border in the fitting data)
    before, after = report["validation_before_mm"], report["validation_after_mm"]
    assert after["all"] < before["all"] - 1.0, report  # held-out one-view joints closer (seeded)
    model, ckpt = load_checkpoint_model(out / "best.pt")
    assert ckpt["model_config"]["one_view_width"] == 32 and model.use_one_view
    lifter = Lifter(export_checkpoint(out / "best.pt", tmp_path / "one_view.ts"))
    assert lifter.backend == "onnxruntime"  # the refiner converts to ONNX (checked against TorchScript at load)
    _, val_gen, _, _ = _make_data(load_train_config(tiny_config))
    for views in (1, 2, 3):
        res = lifter.lift_arrays(batch_to_arrays(val_gen.sample(np.random.default_rng(views), 8, num_views=views)))
        assert np.isfinite(res.joints_world_m[res.valid]).all() and res.valid.any()
    assert main(["train-one-view", str(tmp_path / "missing.pt"), "--out", str(out)]) == 2


def test_a_batch_without_one_view_joints_gives_a_zero_loss_that_still_backpropagates() -> None:
    from rumpl_ros.training.one_view import OneViewSamples, _one_view_error_cm

    refiner = OneViewRefiner(17, 8)
    data = OneViewSamples(torch.randn(4, 17, 3), torch.zeros(4, 17), torch.zeros(4, 17, 3), torch.randn(4, 17, 3),
                          torch.full((4,), 2.0))
    loss = _one_view_error_cm(refiner, data, torch.arange(4))
    loss.backward()  # (the refiner skips its layers for such a batch; the fit's step must not fail)
    assert float(loss) == 0.0 and refiner.out.bias.grad is not None and not refiner.out.bias.grad.any()
