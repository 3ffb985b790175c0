"""The lifter network as an ONNX graph, and an ONNX Runtime session that runs it.

``rumpl export`` writes the graph beside the TorchScript model file (``<name>.onnx`` next to
``<name>.ts``), traced from the same ``network.RumplLifter`` module. The graph records the
SHA-256 of the TorchScript file it belongs to (``SOURCE_KEY`` in the ONNX metadata), so the
runtime can tell a graph that belongs to its model file from a stale one. Where no
matching graph is found, ``graph_from_torchscript`` converts the TorchScript file's weights
at load (about a second; it needs the ``onnx`` package, which the runtime does not need
otherwise).

Inputs and output are numpy arrays with the shapes and meaning of
``network.RumplLifter.forward`` (network units: recentred, divided by
``features.POSITION_SCALE_M``); persons and views are dynamic axes.
"""

from __future__ import annotations

import hashlib
import io
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from .config import LifterConfig
from .network import RumplLifter

__all__ = [
    "INPUT_NAMES",
    "SOURCE_KEY",
    "OnnxNetwork",
    "example_inputs",
    "file_sha256",
    "graph_from_torchscript",
    "network_from_torchscript",
    "onnx_export_missing",
    "onnx_graph",
    "onnx_runtime_missing",
    "output_difference",
]

log = logging.getLogger("rumpl.lifter")

#: Graph input names, in ``RumplLifter.forward`` order.
INPUT_NAMES = ("ray_features", "confidence", "token_mask", "init_joints", "init_state")
#: ONNX metadata key holding the SHA-256 (hex) of the TorchScript file the graph was made with.
SOURCE_KEY = "rumpl_source_sha256"
_OPSET = 17


def onnx_runtime_missing() -> str | None:
    """Why an ONNX Runtime session cannot be made here (a missing package), or None if it can."""
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return "onnxruntime is not installed"
    return None


def onnx_export_missing() -> str | None:
    """Why a graph cannot be converted here (``torch.onnx`` needs the ``onnx`` package), or None if it can."""
    try:
        import onnx  # noqa: F401
    except ImportError:
        return "onnx is not installed (needed to convert the model file at load)"
    return None


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


#: Weight of the covariance channels' relative difference in ``output_difference``: a 1e-5
#: tolerance then allows 0.1 % on a covariance (its inverse products amplify float32 rounding).
COVARIANCE_RELATIVE_WEIGHT = 0.01


def output_difference(got: Any, want: Any) -> float:
    """Largest difference of two network outputs (B, J, 3) or (B, J, 9), as numpy arrays or tensors.

    Joint channels count in network units; covariance channels (cm^2) by their difference
    relative to ``max(1, |want|)`` times ``COVARIANCE_RELATIVE_WEIGHT``. Different shapes: infinity.
    """
    a, b = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    if a.shape != b.shape:
        return float("inf")
    diff = np.abs(a - b)
    diff[..., 3:] *= COVARIANCE_RELATIVE_WEIGHT / np.maximum(1.0, np.abs(b[..., 3:]))
    return float(diff.max()) if diff.size else 0.0


def example_inputs(persons: int = 1, views: int = 4, seed: int = 0) -> tuple[Tensor, ...]:
    """Random network inputs (some tokens masked; the second person, if any, with half the views)."""
    g = torch.Generator().manual_seed(seed)
    j = 17
    feats = torch.randn(persons, views, j, 14, generator=g)
    feats[..., :3] = feats[..., :3] / torch.linalg.vector_norm(feats[..., :3], dim=-1, keepdim=True)
    conf = torch.rand(persons, views, j, generator=g)
    mask = torch.rand(persons, views, j, generator=g) > 0.2
    if persons > 1:
        mask[1, views // 2 :] = False
    init = torch.randn(persons, j, 3, generator=g) * 0.1
    state = (torch.rand(persons, j, 2, generator=g) > 0.5).float()
    return feats, conf, mask, init, state


def onnx_graph(model: RumplLifter, source_sha256: str = "") -> bytes:
    """Serialised ONNX graph of ``model``, traced on one person seen by four views.

    Persons and views are dynamic axes; ``source_sha256`` is stored under ``SOURCE_KEY``.

    Raises:
        ImportError: onnx missing (see ``onnx_export_missing``).
        RuntimeError: the export failed.
    """
    import onnx

    per_view = {0: "persons", 1: "views"}
    axes: dict[str, dict[int, str]] = {
        "ray_features": per_view,
        "confidence": per_view,
        "token_mask": per_view,
        "init_joints": {0: "persons"},
        "init_state": {0: "persons"},
        "joints": {0: "persons"},
    }
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.inference_mode(False), torch.no_grad():
        warnings.simplefilter("ignore")  # tracer and exporter deprecation warnings: nothing for a user to act on
        torch.onnx.export(
            model.eval(), example_inputs(), buf, dynamo=False, opset_version=_OPSET,
            input_names=list(INPUT_NAMES), output_names=["joints"], dynamic_axes=axes,
        )  # fmt: skip
    graph = onnx.load_from_string(buf.getvalue())
    entry = graph.metadata_props.add()
    entry.key, entry.value = SOURCE_KEY, source_sha256
    return graph.SerializeToString()


def network_from_torchscript(module: torch.jit.ScriptModule, meta: dict[str, Any]) -> RumplLifter:
    """The eager ``RumplLifter`` with a TorchScript model file's weights and configuration.

    Raises:
        KeyError, RuntimeError, ValueError, TypeError: the file's weights or configuration do not fit.
    """
    model = RumplLifter(LifterConfig.from_dict(meta["model_config"]))
    model.load_state_dict(dict(module.state_dict()))
    return model.eval()


def graph_from_torchscript(module: torch.jit.ScriptModule, meta: dict[str, Any], source_sha256: str) -> bytes:
    """ONNX graph of a loaded TorchScript model file (``network_from_torchscript`` + ``onnx_graph``)."""
    return onnx_graph(network_from_torchscript(module, meta), source_sha256)


class OnnxNetwork:
    """An ONNX Runtime session of the lifter network (CPU, sequential execution).

    Args:
        graph: serialised ONNX model.
        threads: intra-op threads (0: ONNX Runtime's default); spinning is off, so idle
            worker threads do not hold a core that another process needs.
    """

    def __init__(self, graph: bytes, threads: int = 1) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(0, int(threads))
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3  # errors only: ORT's own warnings go to stderr, not to the logger
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self._session = ort.InferenceSession(graph, opts, providers=["CPUExecutionProvider"])
        self.source_sha256 = str(self._session.get_modelmeta().custom_metadata_map.get(SOURCE_KEY, ""))
        self.graph_bytes = len(graph)

    def __call__(
        self,
        ray_features: np.ndarray,
        confidence: np.ndarray,
        token_mask: np.ndarray,
        init_joints: np.ndarray,
        init_state: np.ndarray,
    ) -> np.ndarray:
        """(B, J, 3) float32 joints in network units (inputs as ``RumplLifter.forward``, numpy)."""
        feed = dict(zip(INPUT_NAMES, (ray_features, confidence, token_mask, init_joints, init_state), strict=True))
        return self._session.run(None, feed)[0]
