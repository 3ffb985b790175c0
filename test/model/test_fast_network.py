"""The runtime's fast network (``_FastLifter``) computes what the exported TorchScript module computes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from rumpl_ros.model import runtime
from rumpl_ros.model.config import LifterConfig, preset
from rumpl_ros.model.export import export_model
from rumpl_ros.model.network import RumplLifter
from rumpl_ros.model.runtime import Lifter

CONFIGS = {
    "default": preset("default"),
    "small": preset("small"),
    "two_vft_blocks": LifterConfig(dim=32, heads=4, vft_depth=2, pft_depth=2),
}


def _export(cfg: LifterConfig, path: Path, seed: int) -> Path:
    """An export with random weights everywhere (non-zero head, embeddings, fusion token, refiner)."""
    torch.manual_seed(seed)
    model = RumplLifter(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
        model.head_weight.normal_(0, 0.05)
        if cfg.prior_width:  # the refiner's last layer starts at zero; long enough corrections to be bounded
            model.prior.out.weight.normal_(0, 1.0)
    return export_model(model, path)


def _inputs(b: int, v: int, seed: int) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(b, v, 17, 14, generator=g)
    conf = torch.rand(b, v, 17, generator=g)
    mask = torch.rand(b, v, 17, generator=g) > 0.25
    mask[0, :, 2] = False  # a joint no view sees
    if b > 1:
        mask[1, v // 2 :] = False  # padded views
    init = torch.randn(b, 17, 3, generator=g) * 0.2
    state = (torch.rand(b, 17, 2, generator=g) > 0.5).float()
    return feats, conf, mask, init, state


def assert_numpy_network_matches_export(network: object, path: Path, seed: int) -> None:
    """A numpy network (``Lifter._net``: C kernel or ONNX Runtime) gives the export's outputs to the backend tolerance.

    On 1-8 persons and 1-8 views (padded views, unseen joints), float32 and finite.
    """
    export = torch.jit.load(str(path)).eval()
    for b, v in ((1, 1), (1, 4), (3, 2), (8, 8), (2, 7)):
        args = _inputs(b, v, seed=10 * b + v + seed)
        got = network(*(a.numpy() for a in args))
        with torch.inference_mode():
            want = export(*args).numpy()
        assert got.shape == want.shape == (b, 17, 3) and got.dtype == np.float32
        np.testing.assert_allclose(got, want, rtol=0, atol=runtime.BACKEND_TOLERANCE)
        assert np.isfinite(got).all()


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_fast_network_matches_export(name: str, tmp_path: Path) -> None:
    path = _export(CONFIGS[name], tmp_path / f"{name}.ts", seed=len(name))
    lifter = Lifter(path, backend="torchscript")
    assert lifter.fast_path and lifter.backend == "torchscript-fast"
    export = torch.jit.load(str(path)).eval()
    with torch.inference_mode():
        for b, v in ((1, 1), (1, 4), (3, 2), (8, 8)):
            args = _inputs(b, v, seed=10 * b + v)
            got, want = lifter._module(*args), export(*args)
            assert got.shape == want.shape == (b, 17, 3)
            torch.testing.assert_close(got, want, rtol=0, atol=2e-6)
            assert torch.isfinite(got).all()


def test_fast_path_can_be_disabled_and_gives_the_same_lifts(tmp_path: Path) -> None:
    path = _export(CONFIGS["small"], tmp_path / "small.ts", seed=3)
    fast, plain = Lifter(path, backend="torchscript"), Lifter(path, fast=False)
    assert fast.fast_path and not plain.fast_path and plain.backend == "torchscript"
    args = _inputs(2, 3, seed=5)
    with torch.inference_mode():
        torch.testing.assert_close(fast._module(*args), plain._module(*args), rtol=0, atol=2e-6)


def test_fast_module_refuses_a_config_that_does_not_match_the_weights(tmp_path: Path) -> None:
    """A rebuilt module that does not reproduce the export is not used (the export is)."""
    path = _export(CONFIGS["small"], tmp_path / "small.ts", seed=4)
    module = torch.jit.load(str(path)).eval()
    good = {"model_config": CONFIGS["small"].to_dict()}
    assert runtime._fast_module(module, good) is not None
    wrong_heads = {"model_config": {**CONFIGS["small"].to_dict(), "heads": 2}}
    assert runtime._fast_module(module, wrong_heads) is None
    wrong_depth = {"model_config": {**CONFIGS["small"].to_dict(), "pft_depth": 5}}
    assert runtime._fast_module(module, wrong_depth) is None
    assert runtime._fast_module(module, {}) is None
