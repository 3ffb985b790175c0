"""Uncertainty head fit (``rumpl train-uncertainty``): fit, export and load; the geometry-only baseline."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from rumpl_ros.training.export import load_checkpoint_model


def test_train_uncertainty_fits_exports_and_lifts(tiny_config: Path, tiny_checkpoint: Path, tmp_path: Path) -> None:
    from rumpl_ros.cli.main import main
    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.training.export import export_checkpoint
    from rumpl_ros.training.train import load_train_config

    out = tmp_path / "unc"
    assert main(["train-uncertainty", str(tiny_checkpoint), "--out", str(out), "--samples", "2048",
                 "--steps", "200", "--width", "32", "--threads", "1"]) == 0
    report = json.loads((out / "uncertainty.json").read_text())
    before, after = report["validation_before"], report["validation_after"]
    # The likelihood of held-out errors improves on every part (seeded).
    for key in ("nll_fused", "nll_learned", "nll_triangulated"):
        assert after[key] < before[key] - 0.05, key
    _, ckpt = load_checkpoint_model(out / "best.pt")
    assert ckpt["model_config"]["uncertainty_width"] == 32
    lifter = Lifter(export_checkpoint(out / "best.pt", tmp_path / "unc.ts"))
    assert lifter.has_uncertainty
    from rumpl_ros.evaluation.synthetic import batch_to_arrays
    from rumpl_ros.training.train import _make_data

    _, val_gen, _, _ = _make_data(load_train_config(tiny_config))
    for views in (1, 2, 4):
        res = lifter.lift_arrays(batch_to_arrays(val_gen.sample(np.random.default_rng(views), 8, num_views=views)))
        _check_covariances(res)
    # A missing checkpoint is a clear error, not a traceback.
    assert main(["train-uncertainty", str(tmp_path / "missing.pt"), "--out", str(out)]) == 2


def _check_covariances(res) -> None:
    cov = res.covariance_world_m2
    assert cov is not None and cov.shape == (*res.valid.shape, 3, 3)
    assert np.isfinite(cov[res.valid]).all() and np.isnan(cov[~res.valid]).all()
    eig = np.linalg.eigvalsh(cov[res.valid])
    # Positive definite, within the head's bounds (300 cm times the largest inflation, 4).
    assert (eig > 0).all() and (np.sqrt(eig) <= 12.0 + 1e-6).all()


def test_geometry_only_fits_the_joint_constants_only(tiny_checkpoint: Path, tmp_path: Path) -> None:
    from rumpl_ros.cli.main import main

    out = tmp_path / "geo"
    assert main(["train-uncertainty", str(tiny_checkpoint), "--out", str(out), "--samples", "1024",
                 "--steps", "50", "--width", "16", "--threads", "1", "--geometry-only"]) == 0
    model, _ = load_checkpoint_model(out / "best.pt")
    head = model.uncertainty
    assert not head.fc2.weight.any() and not head.fc2.bias.any()  # the inputs are not read
    start = torch.log(torch.tensor([2.0, 2.0, 5.0, 1.0]))
    assert (head.joint_bias - start).abs().amax() > 0.01  # the constants were fitted
