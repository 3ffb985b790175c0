"""The runtime's fast network (``_FastLifter``) computes what the exported TorchScript module computes."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from rumpl_ros.model import runtime
from rumpl_ros.model.config import LifterConfig, preset
from rumpl_ros.model.export import META_FILE, export_model
from rumpl_ros.model.network import RumplLifter
from rumpl_ros.model.runtime import Lifter

CONFIGS = {
    "default": preset("default"),
    "small": preset("small"),
    "two_vft_blocks": LifterConfig(dim=32, heads=4, vft_depth=2, pft_depth=2),
    # a refiner that also reads the triangulation geometry (network.PosePrior with geometry), unbounded
    "prior_geometry": LifterConfig(dim=48, heads=3, vft_depth=1, pft_depth=2, mlp_ratio=1.5, prior_width=40,
                                   prior_geometry=True),
    # the same refiner in the person's horizontal frame (network.yaw_frame)
    "prior_yaw": LifterConfig(dim=48, heads=3, vft_depth=1, pft_depth=2, mlp_ratio=1.5, prior_width=40,
                              prior_geometry=True, prior_yaw=True),
}  # fmt: skip


def _export(cfg: LifterConfig, path: Path, seed: int, prior_out_std: float = 1.0) -> Path:
    """An export with random weights everywhere (non-zero head, embeddings, fusion token, refiner).

    The refiner's last layer starts at zero; ``prior_out_std`` 1 gives corrections long enough to
    be bounded (metres), 0.01 a few centimetres like a trained refiner's.
    """
    torch.manual_seed(seed)
    model = RumplLifter(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
        model.head_weight.normal_(0, 0.05)
        if cfg.prior_width:
            model.prior.out.weight.normal_(0, prior_out_std)
    return export_model(model, path)


def _export_without_geometry(path: Path, out: Path) -> Path:
    """The export ``path`` of a ``prior_geometry`` model without its geometry inputs (its other weights).

    The same network where every geometry input of the refiner is zero, so (with
    ``_geometry_inputs``) the two differ only in the triangulated joints.
    """
    module = torch.jit.load(str(path)).eval()
    cfg = LifterConfig.from_dict(_model_config(path))
    plain = RumplLifter(dataclasses.replace(cfg, prior_geometry=False)).eval()
    state = dict(module.state_dict())
    state["prior.fc1.weight"] = state["prior.fc1.weight"][:, : 6 * cfg.num_joints]
    plain.load_state_dict(state)
    return export_model(plain, out)


def _model_config(path: Path) -> dict:
    """The ``model_config`` an export carries in its metadata."""
    extra = {META_FILE: ""}
    torch.jit.load(str(path), _extra_files=extra)
    return json.loads(extra[META_FILE])["model_config"]


def assert_geometry_reaches_the_output(make_network: Callable[[Path], object], tmp_path: Path, seed: int) -> None:
    """A geometry model's outputs (on a backend: ``make_network(path)``) differ from its twin without geometry.

    By more than ten times the backend tolerance at triangulated joints, where the refiner reads the
    geometry, and not at the others (the refiner does not move them; the rest is the same network).
    """
    geo = _export(CONFIGS["prior_geometry"], tmp_path / "geometry.ts", seed=seed)
    plain = _export_without_geometry(geo, tmp_path / "plain.ts")
    a, b = make_network(geo), make_network(plain)
    for bv in ((1, 4), (3, 3), (2, 2)):
        args = [t.numpy() for t in _geometry_inputs(*bv, seed=seed + bv[1])]
        diff = np.abs(np.asarray(a(*args)) - np.asarray(b(*args))).max(-1)
        tri = args[4][..., 0] > 0
        assert tri.any() and diff[tri].min() > 10 * runtime.BACKEND_TOLERANCE
        assert diff[~tri].max() <= runtime.BACKEND_TOLERANCE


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


def _geometry_inputs(b: int, v: int, seed: int) -> tuple[torch.Tensor, ...]:
    """Inputs shaped like ``build_inputs``'s, for the refiner's geometry (``network.triangulation_geometry``).

    Unit ray directions; joints seen by 2, 3, 1, 0 and all views (and one by two nearly
    parallel rays: a long uncertainty along them), low confidences, padded views; masked
    tokens keep random features and confidences (they must not count). Joints seen by two or
    more views are triangulated, except a few (rejected by the robust triangulation).
    """
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(b, v, 17, 14, generator=g)
    dirs = torch.randn(b, v, 17, 3, generator=g)
    feats[..., 0:3] = dirs / torch.linalg.vector_norm(dirs, dim=-1, keepdim=True)
    feats[..., 9:12] *= 0.5  # compressed ray offsets
    conf = 0.3 + 0.7 * torch.rand(b, v, 17, generator=g)
    low = torch.rand(b, v, 17, generator=g) < 0.2
    conf[low] = 0.001 + 0.05 * torch.rand(int(low.sum()), generator=g)
    counts = torch.tensor([2, 3, 1, 0, v] * 4)[:17].clamp(max=v)  # views that see each joint
    order = torch.argsort(torch.rand(b, v, 17, generator=g), dim=1)  # which views they are
    mask = order < counts
    if b > 1:
        mask[1, v // 2 :] = False  # padded views
    if v >= 2:  # joint 0 (seen by 2 views): the second view's ray almost parallel to the first's
        first, second = torch.nonzero(mask[0, :, 0])[:2, 0]
        near = feats[0, first, 0, 0:3] + 0.02 * torch.randn(3, generator=g)
        feats[0, second, 0, 0:3] = near / torch.linalg.vector_norm(near)
    seen = mask.sum(1)
    tri = (seen >= 2) & (torch.rand(b, 17, generator=g) > 0.1)
    state = torch.stack([tri, (seen >= 1) & ~tri], -1).float()
    init = torch.randn(b, 17, 3, generator=g) * 0.2
    return feats, conf, mask, init, state


def assert_numpy_network_matches_export(network: object, path: Path, seed: int) -> float:
    """A numpy network (``Lifter._net``: C kernel or ONNX Runtime) gives the export's outputs to the backend tolerance
    (``HALF_REFINER_TOLERANCE`` for the kernel with binary16 refiner weights).

    On 1-8 persons and 1-8 views (padded views, unseen joints), float32 and finite; random
    inputs and ``_geometry_inputs``. Returns the largest difference.
    """
    export = torch.jit.load(str(path)).eval()
    half = bool(getattr(network, "half_refiner", False))  # the C kernel with binary16 refiner weights
    atol = runtime.HALF_REFINER_TOLERANCE if half else runtime.BACKEND_TOLERANCE
    worst = 0.0
    for b, v in ((1, 1), (1, 4), (3, 2), (8, 8), (2, 7)):
        for make in (_inputs, _geometry_inputs):
            args = make(b, v, seed=10 * b + v + seed)
            got = network(*(a.numpy() for a in args))
            with torch.inference_mode():
                want = export(*args).numpy()
            assert got.shape == want.shape == (b, 17, 3) and got.dtype == np.float32
            np.testing.assert_allclose(got, want, rtol=0, atol=atol)
            assert np.isfinite(got).all()
            worst = max(worst, float(np.abs(got - want).max()))
    return worst


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_fast_network_matches_export(name: str, tmp_path: Path) -> None:
    path = _export(CONFIGS[name], tmp_path / f"{name}.ts", seed=len(name))
    lifter = Lifter(path, backend="torchscript")
    assert lifter.fast_path and lifter.backend == "torchscript-fast"
    export = torch.jit.load(str(path)).eval()
    with torch.inference_mode():
        for b, v in ((1, 1), (1, 4), (3, 2), (8, 8)):
            for make in (_inputs, _geometry_inputs):
                args = make(b, v, seed=10 * b + v)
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


def test_geometry_reaches_the_fast_network_output(tmp_path: Path) -> None:
    def fast(path: Path) -> Callable[..., np.ndarray]:
        lifter = Lifter(path, backend="torchscript")
        assert lifter.backend == "torchscript-fast"
        return lambda *args: lifter._module(*(torch.from_numpy(a) for a in args)).numpy()

    with torch.inference_mode():
        assert_geometry_reaches_the_output(fast, tmp_path, seed=11)


def test_models_without_the_geometry_key_are_rebuilt_as_before(tmp_path: Path) -> None:
    """Exports from before ``prior_geometry`` (no such key) have a refiner without geometry inputs.

    A geometry export whose metadata lacks the key is refused by the fast path (the export runs).
    """
    cfg = dataclasses.replace(CONFIGS["prior_geometry"], prior_geometry=False, prior_max_correction_m=0.01)
    path = _export(cfg, tmp_path / "old.ts", seed=5)
    module = torch.jit.load(str(path)).eval()
    old = {k: v for k, v in cfg.to_dict().items() if k != "prior_geometry"}
    fast = runtime._fast_module(module, {"model_config": old})
    assert fast is not None and not fast.prior_geometry
    args = _geometry_inputs(3, 4, seed=2)
    with torch.inference_mode():
        torch.testing.assert_close(fast(*args), module(*args), rtol=0, atol=1e-6)
    geo = torch.jit.load(str(_export(CONFIGS["prior_geometry"], tmp_path / "geo.ts", seed=5))).eval()
    assert runtime._fast_module(geo, {"model_config": CONFIGS["prior_geometry"].to_dict()}) is not None
    no_key = {k: v for k, v in CONFIGS["prior_geometry"].to_dict().items() if k != "prior_geometry"}
    assert runtime._fast_module(geo, {"model_config": no_key}) is None
