"""ONNX Runtime and TorchScript run the one network and give the same lifts.

``rumpl export`` writes the TorchScript file and, from the same module, the ONNX graph beside
it; the runtime runs the graph on ONNX Runtime, converts the TorchScript file at load where no
graph of that very file is beside it, and falls back to TorchScript where ONNX Runtime is
missing. onnx and onnxruntime are in requirements.txt, so they are expected here: a missing
package fails the tests instead of skipping them.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from lifter_cases import _person, rig  # test/model is on sys.path (no __init__)
from network_cases import CONFIGS, _export, assert_geometry_reaches_the_output, assert_network_matches_torchscript

from rumpl_ros import resources
from rumpl_ros.model import onnx_network, runtime
from rumpl_ros.model.errors import ModelError
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.training import export


def test_onnx_runtime_and_onnx_are_installed() -> None:
    assert onnx_network.onnx_runtime_missing() is None
    assert onnx_network.onnx_export_missing() is None


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_exported_graph_matches_the_torchscript_file(name: str, tmp_path: Path) -> None:
    path = _export(CONFIGS[name], tmp_path / f"{name}.ts", seed=len(name) + 7)
    lifter = Lifter(path, backend="onnxruntime")
    assert lifter.backend == "onnxruntime" and lifter.graph_source == str(path.with_suffix(".onnx"))
    assert_network_matches_torchscript(lifter._net, path, seed=1)


def test_geometry_reaches_the_output_on_both_backends(tmp_path: Path) -> None:
    def onnx(path: Path) -> onnx_network.OnnxNetwork:
        return Lifter(path, backend="onnxruntime")._net

    def torchscript(path: Path):
        module = Lifter(path, backend="torchscript")._module
        return lambda *args: module(*(torch.from_numpy(a) for a in args)).numpy()

    assert_geometry_reaches_the_output(onnx, tmp_path / "onnx", seed=13)
    with torch.inference_mode():
        assert_geometry_reaches_the_output(torchscript, tmp_path / "ts", seed=13)


@pytest.fixture(scope="module")
def shipped() -> Path:
    try:
        return resources.default_model_path()
    except resources.ResourceNotFoundError:
        pytest.skip("no shipped model")


def test_shipped_model_has_its_graph_beside_it(shipped: Path) -> None:
    lifter = Lifter(shipped)
    assert lifter.backend == "onnxruntime"
    assert lifter.graph_source == str(shipped.with_suffix(".onnx"))
    assert lifter._net.source_sha256 == onnx_network.file_sha256(shipped)


def test_onnx_runtime_lifts_as_torchscript(shipped: Path) -> None:
    onnx, ts = Lifter(shipped, backend="onnxruntime"), Lifter(shipped, backend="torchscript")
    assert onnx.backend == "onnxruntime" and ts.backend == "torchscript" and ts._net is None
    rng = np.random.default_rng(3)
    for v in (1, 2, 4, 8):
        cams = rig(v, seed=v + 11)
        persons = [_person(cams, rng, kind) for kind in ("clean", "damaged", "nan_conf", "unseen")]
        for batch in (persons[:1], persons):
            a, b = onnx.lift(batch), ts.lift(batch)
            np.testing.assert_array_equal(a.valid, b.valid)
            np.testing.assert_allclose(a.joints_world_m, b.joints_world_m, rtol=0, atol=1e-5)  # metres; NaN alike
            np.testing.assert_array_equal(a.confidence, b.confidence)
    assert onnx.lift([]).joints_world_m.shape == (0, 17, 3)


def test_unknown_backend_is_refused(shipped: Path) -> None:
    with pytest.raises(ValueError, match="backend must be one of"):
        Lifter(shipped, backend="tensorrt")
    with pytest.raises(ValueError, match="backend must be one of"):
        Lifter(shipped, backend="native")


def test_missing_onnx_runtime_falls_back_with_a_reason(
    shipped: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Stand-in for a machine without onnxruntime (it is installed here): the probe reports it missing."""
    monkeypatch.setattr(onnx_network, "onnx_runtime_missing", lambda: "onnxruntime is not installed")
    with caplog.at_level(logging.INFO, logger="rumpl.lifter"):
        lifter = Lifter(shipped)
    assert lifter.backend == "torchscript" and lifter.graph_source == ""
    assert "onnxruntime is not installed" in caplog.text
    with pytest.raises(ModelError, match=r"ONNX Runtime.*onnxruntime is not installed"):
        Lifter(shipped, backend="onnxruntime")


def test_a_model_file_without_its_graph_is_converted_once_at_load(
    shipped: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    alone = tmp_path / "alone.ts"
    shutil.copy(shipped, alone)
    monkeypatch.setattr(runtime, "_CONVERTED", {})
    calls = []
    real = onnx_network.graph_from_torchscript

    def counted(*args: object) -> bytes:
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(onnx_network, "graph_from_torchscript", counted)
    first, second = Lifter(alone), Lifter(alone, backend="onnxruntime")
    assert first.backend == second.backend == "onnxruntime"
    assert first.graph_source == second.graph_source == "converted at load"
    assert len(calls) == 1 and first._net is not second._net  # a session of its own (threads may differ)
    assert_network_matches_torchscript(first._net, alone, seed=4)


def test_a_stale_graph_is_not_used(shipped: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """A graph beside the file that was exported from another file: a warning, and the file is converted."""
    other = _export(CONFIGS["small"], tmp_path / "other.ts", seed=2)
    mine = tmp_path / "mine.ts"
    shutil.copy(shipped, mine)
    shutil.copy(other.with_suffix(".onnx"), mine.with_suffix(".onnx"))
    with caplog.at_level(logging.WARNING, logger="rumpl.lifter"):
        lifter = Lifter(mine)
    assert lifter.backend == "onnxruntime" and lifter.graph_source == "converted at load"
    assert "was not exported from mine.ts" in caplog.text
    mine.with_suffix(".onnx").write_bytes(b"not a graph")
    with caplog.at_level(logging.WARNING, logger="rumpl.lifter"):
        assert Lifter(mine).graph_source == "converted at load"
    assert "not a readable ONNX graph" in caplog.text


def test_without_onnx_a_file_without_its_graph_runs_on_torchscript(
    shipped: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Stand-in for a machine without the onnx package (installed here): conversion is impossible, so TorchScript."""
    alone = tmp_path / "alone.ts"
    shutil.copy(shipped, alone)
    monkeypatch.setattr(runtime, "_CONVERTED", {})
    monkeypatch.setattr(onnx_network, "onnx_export_missing", lambda: "onnx is not installed")
    with caplog.at_level(logging.INFO, logger="rumpl.lifter"):
        assert Lifter(alone).backend == "torchscript"
    assert "no alone.onnx made from this model file, and onnx is not installed" in caplog.text
    assert Lifter(shipped).backend == "onnxruntime"  # its graph is beside it: no conversion needed


def test_a_conversion_that_does_not_reproduce_the_file_is_not_used(
    shipped: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Stand-in for a conversion that goes wrong (another exporter or ORT version): the real session, shifted."""

    class Shifted(onnx_network.OnnxNetwork):
        def __call__(self, *args: np.ndarray) -> np.ndarray:
            return super().__call__(*args) + np.float32(2 * runtime.BACKEND_TOLERANCE)

    alone = tmp_path / "alone.ts"
    shutil.copy(shipped, alone)
    monkeypatch.setattr(runtime, "_CONVERTED", {})
    monkeypatch.setattr(onnx_network, "OnnxNetwork", Shifted)
    with pytest.raises(ModelError, match=r"does not reproduce alone\.ts"):
        Lifter(alone, backend="onnxruntime")
    assert Lifter(alone).backend == "torchscript"


def test_reexport_keeps_the_outputs_and_the_metadata(shipped: Path, tmp_path: Path) -> None:
    out = export.reexport_model_file(shipped, tmp_path / "again.ts", {"notes": "rewritten"})
    new, old = Lifter(out), Lifter(shipped)
    assert new.graph_source == str(out.with_suffix(".onnx"))
    assert new.meta["notes"] == "rewritten" and new.meta["model_config"] == old.meta["model_config"]
    assert out.with_suffix(".ts.md").is_file()
    assert_network_matches_torchscript(new._net, shipped, seed=6)
