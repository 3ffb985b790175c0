"""The lifter network on ONNX Runtime: the runtime's fast network, converted at load.

``Lifter`` builds ``runtime._FastLifter`` from the TorchScript export's weights, traces it
to an in-memory ONNX graph (``torch.onnx``, which needs the ``onnx`` package) and runs it
with ONNX Runtime's CPU provider. The TorchScript file stays the one model file; the ONNX
graph is derived from it each time it is loaded, so the two cannot drift apart, and the
``Lifter`` checks the session against the export on probe inputs before using it.

Why: the network is about 100 small tensor operations on 17-68 rows, and per operation
ONNX Runtime's fixed cost is a fraction of TorchScript's (measured in
``bench/lifter_speed.py``; see docs/model.md "Where the time goes").

Inputs and output are numpy arrays with the shapes and meaning of
``network.RumplLifter.forward`` (network units: recentred, divided by
``features.POSITION_SCALE_M``).
"""

from __future__ import annotations

import io
import logging
import warnings

import numpy as np
import torch
from torch import Tensor

__all__ = ["INPUT_NAMES", "OnnxNetwork", "onnx_graph", "onnx_runtime_missing"]

log = logging.getLogger("rumpl.lifter")

#: Graph input names, in ``RumplLifter.forward`` order.
INPUT_NAMES = ("ray_features", "confidence", "token_mask", "init_joints", "init_state")
_OPSET = 17


def onnx_runtime_missing() -> str | None:
    """Why the ONNX Runtime network cannot be built here (a missing package), or None if it can."""
    try:
        import onnx  # noqa: F401  (torch.onnx's exporter needs it)
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        return f"{exc.name or 'onnxruntime'} is not installed"
    return None


def _graph_bytes(module: torch.nn.Module, example: tuple[Tensor, ...]) -> bytes:
    """ONNX graph of ``module`` traced on ``example``, persons and views as dynamic axes."""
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
    with warnings.catch_warnings():  # tracer and exporter deprecation warnings: nothing for a user to act on
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module, example, buf, dynamo=False, opset_version=_OPSET, input_names=list(INPUT_NAMES),
            output_names=["joints"], dynamic_axes=axes,
        )  # fmt: skip
    return buf.getvalue()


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


def onnx_graph(fast: torch.nn.Module) -> bytes:
    """Serialised ONNX graph of a ``runtime._FastLifter`` (eager, not scripted).

    Traced on one person seen by four views, with persons and views as dynamic axes.

    Raises:
        ImportError: onnx missing (see ``onnx_runtime_missing``).
        RuntimeError: the export failed.
    """
    from .runtime import _probe_inputs  # deferred: runtime imports this module

    example = tuple(t[:1] for t in _probe_inputs(4, seed=4))
    with torch.inference_mode(False), torch.no_grad():
        return _graph_bytes(fast.eval(), example)
