"""The lifter network on ONNX Runtime computes what the TorchScript export computes.

``Lifter`` converts its fast network to ONNX at load (``model.onnx_network``) and uses it
only where it reproduces the export on probe inputs; these tests check the converted
network on other inputs (any number of persons and views), the whole lift, the choice of
backend and the fallbacks. onnx and onnxruntime are in requirements.txt, so they are
expected here: a missing package fails the tests instead of skipping them.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from lifter_cases import _person, rig  # test/model is on sys.path (no __init__)
from test_fast_network import CONFIGS, _export, assert_geometry_reaches_the_output, assert_numpy_network_matches_export

from rumpl_ros import resources
from rumpl_ros.model import onnx_network, runtime
from rumpl_ros.model.errors import ModelError
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.native import network as native_network


def test_onnx_runtime_is_installed() -> None:
    assert onnx_network.onnx_runtime_missing() is None


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_onnx_network_matches_export(name: str, tmp_path: Path) -> None:
    path = _export(CONFIGS[name], tmp_path / f"{name}.ts", seed=len(name) + 7)
    lifter = Lifter(path, backend="onnxruntime")
    assert lifter.backend == "onnxruntime" and lifter.fast_path
    assert_numpy_network_matches_export(lifter._net, path, seed=1)


def test_geometry_reaches_the_onnx_network_output(tmp_path: Path) -> None:
    def onnx(path: Path) -> onnx_network.OnnxNetwork:
        lifter = Lifter(path, backend="onnxruntime")
        assert lifter.backend == "onnxruntime"
        return lifter._net

    assert_geometry_reaches_the_output(onnx, tmp_path, seed=13)


@pytest.fixture(scope="module")
def shipped() -> Path:
    try:
        return resources.default_model_path()
    except resources.ResourceNotFoundError:
        pytest.skip("no shipped model")


def test_onnx_runtime_lifts_as_torchscript(shipped: Path) -> None:
    auto, ts = Lifter(shipped, backend="onnxruntime"), Lifter(shipped, backend="torchscript")
    assert auto.backend == "onnxruntime"
    assert ts.backend == "torchscript-fast" and ts._net is None
    rng = np.random.default_rng(3)
    for v in (1, 2, 4, 8):
        cams = rig(v, seed=v + 11)
        persons = [_person(cams, rng, kind) for kind in ("clean", "damaged", "nan_conf", "unseen")]
        for batch in (persons[:1], persons):
            a, b = auto.lift(batch), ts.lift(batch)
            np.testing.assert_array_equal(a.valid, b.valid)
            np.testing.assert_allclose(a.joints_world_m, b.joints_world_m, rtol=0, atol=1e-5)  # metres; NaN alike
            np.testing.assert_array_equal(a.confidence, b.confidence)
    assert auto.lift([]).joints_world_m.shape == (0, 17, 3)


def test_export_as_is_ignores_the_backend(shipped: Path) -> None:
    plain = Lifter(shipped, fast=False)
    assert plain.backend == "torchscript" and not plain.fast_path and plain._net is None
    with pytest.raises(ModelError, match="fast network is not available"):
        Lifter(shipped, fast=False, backend="onnxruntime")


def test_unknown_backend_is_refused(shipped: Path) -> None:
    with pytest.raises(ValueError, match="backend must be one of"):
        Lifter(shipped, backend="tensorrt")


def test_missing_onnx_runtime_falls_back_with_a_reason(
    shipped: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Stand-in for a machine without onnxruntime (it is installed here): the probe reports it missing."""
    monkeypatch.setattr(onnx_network, "onnx_runtime_missing", lambda: "onnxruntime is not installed")
    monkeypatch.setattr(native_network, "network_missing", lambda: "the C network kernel is not built")
    with caplog.at_level(logging.INFO, logger="rumpl.lifter"):
        lifter = Lifter(shipped)
    assert lifter.backend == "torchscript-fast"
    assert "onnxruntime is not installed" in caplog.text and "kernel is not built" in caplog.text
    with pytest.raises(ModelError, match=r"ONNX Runtime.*onnxruntime is not installed"):
        Lifter(shipped, backend="onnxruntime")


def test_onnx_network_that_does_not_reproduce_the_export_is_not_used(
    shipped: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Stand-in for a conversion that goes wrong (another exporter or ORT version): the real session, shifted."""

    class Shifted(onnx_network.OnnxNetwork):
        def __call__(self, *args: np.ndarray) -> np.ndarray:
            return super().__call__(*args) + np.float32(2 * runtime.BACKEND_TOLERANCE)

    monkeypatch.setattr(onnx_network, "OnnxNetwork", Shifted)
    with pytest.raises(ModelError, match="differ from the export"):
        Lifter(shipped, backend="onnxruntime")
    monkeypatch.setattr(native_network, "network_missing", lambda: "the C network kernel is not built")
    with caplog.at_level(logging.INFO, logger="rumpl.lifter"):
        lifter = Lifter(shipped)
    assert lifter.backend == "torchscript-fast"
    assert "differ from the export" in caplog.text


def test_conversion_runs_once_per_model_file(shipped: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(runtime, "_ONNX_GRAPHS", {})
    calls = []
    real = onnx_network.onnx_graph

    def counted(fast: torch.nn.Module) -> bytes:
        calls.append(1)
        return real(fast)

    monkeypatch.setattr(onnx_network, "onnx_graph", counted)
    first, second = Lifter(shipped, backend="onnxruntime"), Lifter(shipped, threads=1, backend="onnxruntime")
    assert first.backend == second.backend == "onnxruntime"
    assert len(calls) == 1
    assert first._net is not second._net  # a session of its own (threads may differ)
