"""The lifter network as a C kernel (``rumpl_ros/native/lift_net.c``) computes what the export computes.

``setup.py`` builds the kernel (optional there: an install without a C compiler goes
on); here, where the project is installed with one, it is expected: a missing kernel
fails these tests unless ``RUMPL_ALLOW_NO_NATIVE=1`` is set.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from lifter_cases import _person, rig  # test/model is on sys.path (no __init__)
from test_fast_network import (
    CONFIGS,
    _export,
    _geometry_inputs,
    _inputs,
    assert_geometry_reaches_the_output,
    assert_numpy_network_matches_export,
)

from rumpl_ros import resources
from rumpl_ros.model import runtime
from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.errors import ModelError
from rumpl_ros.model.features import POSITION_SCALE_M
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.native import network as native_network

if native_network.network_missing() is not None and os.environ.get("RUMPL_ALLOW_NO_NATIVE") == "1":
    pytest.skip(f"C network kernel: {native_network.network_missing()}", allow_module_level=True)

#: Configs of the kernel: the presets with one VFT block, a split head and a refiner with its bound,
#: the same with the refiner's geometry inputs (and its yaw frame), and unbounded refiners with
#: geometry inputs (and the yaw frame).
NATIVE_CONFIGS = {
    "default": CONFIGS["default"],
    "small": CONFIGS["small"],
    "split_prior": LifterConfig(dim=48, heads=3, vft_depth=1, pft_depth=2, mlp_ratio=1.5, split_head=True,
                                prior_width=40, prior_max_correction_m=0.01, init_input_scale=10.0),
    "split_prior_geometry": LifterConfig(dim=48, heads=3, vft_depth=1, pft_depth=2, mlp_ratio=1.5, split_head=True,
                                         prior_width=40, prior_max_correction_m=0.01, init_input_scale=10.0,
                                         prior_geometry=True),
    "prior_geometry": CONFIGS["prior_geometry"],
    "split_prior_yaw": LifterConfig(dim=48, heads=3, vft_depth=1, pft_depth=2, mlp_ratio=1.5, split_head=True,
                                    prior_width=40, prior_max_correction_m=0.01, init_input_scale=10.0,
                                    prior_geometry=True, prior_yaw=True),
    "prior_yaw": CONFIGS["prior_yaw"],
}  # fmt: skip


def test_kernel_is_built() -> None:
    assert native_network.network_missing() is None


def test_kernel_of_another_abi_is_refused() -> None:
    """The wrapper and the C file agree on the ABI, and a kernel built for another one is not loaded."""
    from rumpl_ros.native._loader import open_kernel

    source = (Path(native_network.__file__).parent / "lift_net.c").read_text()
    assert f"#define RUMPL_LIFT_NET_ABI {native_network.ABI}\n" in source
    lib, why = open_kernel(native_network.EXTENSION, "rumpl_lift_net_abi", native_network.ABI - 1)
    assert lib is None and f"has kernel ABI {native_network.ABI}, expected {native_network.ABI - 1}" in why


@pytest.mark.parametrize("name", sorted(NATIVE_CONFIGS))
def test_native_network_matches_export(name: str, tmp_path: Path) -> None:
    cfg = NATIVE_CONFIGS[name]
    path = _export(cfg, tmp_path / f"{name}.ts", seed=len(name) + 3)
    lifter = Lifter(path, backend="native")
    assert lifter.backend == "native" and lifter.fast_path
    assert_numpy_network_matches_export(lifter._net, path, seed=2)
    if lifter._net.half_refiner:  # the float32 kernel too, to its own (tighter) tolerance
        assert_numpy_network_matches_export(Lifter(path, backend="native", native_half=False)._net, path, seed=2)
    export = torch.jit.load(str(path)).eval()
    empty = lifter._net(*(a[:0].numpy() for a in _inputs(1, 3, seed=0)))
    assert empty.shape == (0, 17, 3)
    if cfg.prior_max_correction_m:  # the bound of the refiner's correction is active on these weights
        args = _inputs(4, 3, seed=1)
        fast = runtime._fast_module(export, {"model_config": cfg.to_dict()})
        unbounded = runtime._FastLifter(dict(export.state_dict()), {**cfg.to_dict(), "prior_max_correction_m": 0.0})
        with torch.inference_mode():
            assert not torch.allclose(fast(*args), unbounded(*args), atol=1e-4)


def test_geometry_model_runs_natively_and_its_geometry_reaches_the_output(tmp_path: Path) -> None:
    def native(path: Path) -> native_network.NativeNetwork:
        lifter = Lifter(path)  # auto: the kernel
        assert lifter.backend == "native"
        return lifter._net

    assert_geometry_reaches_the_output(native, tmp_path, seed=12)


def test_kernel_refuses_inputs_that_do_not_fit(tmp_path: Path) -> None:
    lifter = Lifter(_export(CONFIGS["small"], tmp_path / "small.ts", seed=1), backend="native")
    feats, conf, mask, init, state = (a.numpy() for a in _inputs(2, 3, seed=0))
    with pytest.raises(ValueError, match="ray_features"):
        lifter._net(feats[..., :13], conf, mask, init, state)
    with pytest.raises(ValueError, match="do not fit"):
        lifter._net(feats, conf[:, :2], mask, init, state)


def test_two_vft_blocks_are_not_run_by_the_kernel(tmp_path: Path) -> None:
    path = _export(CONFIGS["two_vft_blocks"], tmp_path / "two.ts", seed=2)
    with pytest.raises(ModelError, match="one VFT block"):
        Lifter(path, backend="native")
    assert Lifter(path).backend in ("onnxruntime", "torchscript-fast")  # auto: the next backend


def test_shipped_model_runs_natively_and_lifts_as_torchscript() -> None:
    try:
        shipped = resources.default_model_path()
    except resources.ResourceNotFoundError:
        pytest.skip("no shipped model")
    auto, ts = Lifter(shipped), Lifter(shipped, backend="torchscript")
    exact = Lifter(shipped, native_half=False)
    assert auto.backend == "native" and auto._net.half_refiner  # its refiner's P x P layer runs from binary16
    assert not exact._net.half_refiner
    # The backends' bounds, in metres: 100 micrometres with binary16 refiner weights, 40 with float32.
    atol_half = runtime.HALF_REFINER_TOLERANCE * POSITION_SCALE_M
    atol = runtime.BACKEND_TOLERANCE * POSITION_SCALE_M
    rng = np.random.default_rng(5)
    for v in (1, 2, 4, 8):
        cams = rig(v, seed=v + 21)
        persons = [_person(cams, rng, kind) for kind in ("clean", "damaged", "nan_conf", "unseen", "all_nan")]
        for batch in (persons[:1], persons):
            a, b, c = auto.lift(batch), ts.lift(batch), exact.lift(batch)
            np.testing.assert_array_equal(a.valid, b.valid)
            np.testing.assert_array_equal(c.valid, b.valid)
            np.testing.assert_allclose(a.joints_world_m, b.joints_world_m, rtol=0, atol=atol_half)  # NaN alike
            np.testing.assert_allclose(c.joints_world_m, b.joints_world_m, rtol=0, atol=atol)


def test_kernel_that_does_not_reproduce_the_export_is_not_used(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Stand-in for a miscompiled kernel (another compiler or CPU): the real kernel's outputs, shifted."""

    class Shifted(native_network.NativeNetwork):
        def __call__(self, *args: np.ndarray) -> np.ndarray:
            return super().__call__(*args) + np.float32(2 * runtime.BACKEND_TOLERANCE)

    path = _export(CONFIGS["small"], tmp_path / "small.ts", seed=6)
    monkeypatch.setattr(native_network, "NativeNetwork", Shifted)
    with pytest.raises(ModelError, match="C kernel: its outputs differ from the export"):
        Lifter(path, backend="native")
    with caplog.at_level(logging.INFO, logger="rumpl.lifter"):
        lifter = Lifter(path)
    assert lifter.backend == "onnxruntime"  # auto: the next backend
    assert "C kernel: its outputs differ from the export" in caplog.text


def _small_refiner_export(path: Path, seed: int) -> Path:
    """A refiner model whose corrections are a few centimetres, like most of a trained one's (the
    shipped model's median is about 15 mm on the real recording), and whose P x P layer is wide
    enough to matter."""
    return _export(dataclasses.replace(NATIVE_CONFIGS["prior_geometry"], prior_width=256), path, seed,
                   prior_out_std=0.01)


def test_refiner_runs_from_binary16_weights_where_that_reproduces_the_export(tmp_path: Path) -> None:
    """Binary16 weights of the refiner's P x P layer: used where the outputs stay within the backend
    tolerance of the export; the float32 kernel (``half_refiner=False``) gives other outputs."""
    path = _small_refiner_export(tmp_path / "small_corrections.ts", seed=4)
    lifter = Lifter(path, backend="native")
    assert lifter._net.half_refiner
    assert_numpy_network_matches_export(lifter._net, path, seed=3)
    exact = Lifter(path, backend="native", native_half=False)._net
    assert not exact.half_refiner
    args = [a.numpy() for a in _inputs(3, 4, seed=8)]
    export = torch.jit.load(str(path)).eval()
    with torch.inference_mode():
        want = export(*(torch.from_numpy(a) for a in args)).numpy()
    half, full = lifter._net(*args), exact(*args)
    assert np.abs(full - want).max() < 2e-6 and np.abs(half - want).max() < runtime.BACKEND_TOLERANCE
    assert np.abs(half - full).max() > 0  # the binary16 weights are what ran


def test_refiner_with_large_corrections_keeps_float32_weights(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Corrections of tens of metres (random weights): their binary16 rounding exceeds the tolerance, so the
    kernel keeps every weight in float32, says so, and still reproduces the export."""
    path = _export(NATIVE_CONFIGS["prior_geometry"], tmp_path / "large.ts", seed=9, prior_out_std=10.0)
    with caplog.at_level(logging.INFO, logger="rumpl.lifter"):
        lifter = Lifter(path, backend="native")
    assert lifter.backend == "native" and not lifter._net.half_refiner
    assert "binary16 weights do not reproduce the export" in caplog.text
    assert assert_numpy_network_matches_export(lifter._net, path, seed=4) < 2e-6


def test_every_instruction_set_level_computes_the_same_network(tmp_path: Path) -> None:
    """The forward compiled for AVX-512, AVX2 + FMA + F16C and baseline x86-64 (each with its own
    binary16 conversion: the instruction, or bit arithmetic) gives the same outputs."""
    path = _small_refiner_export(tmp_path / "levels.ts", seed=5)
    lifter = Lifter(path, backend="native")
    assert lifter._net.half_refiner
    args = [a.numpy() for a in _geometry_inputs(4, 5, seed=2)]
    best = native_network.use_isa(None)
    try:
        outs = {}
        for level in sorted(native_network.ISA_NAMES):
            used = native_network.use_isa(level)
            assert used == min(level, best)
            outs[used] = lifter._net(*args)
    finally:
        assert native_network.use_isa(None) == best
    assert 0 in outs
    for level, out in outs.items():
        np.testing.assert_allclose(out, outs[best], rtol=0, atol=1e-6, err_msg=native_network.ISA_NAMES[level])
