"""``rumpl export``: a training checkpoint, or an existing model file, to a model file.

The model file itself (``<name>.ts`` with its metadata, ``<name>.onnx`` and the model card) is
written by ``model.model_file.export_model``; ``export_checkpoint`` starts from a training
checkpoint, ``reexport_model_file`` from an existing model file (same weights and metadata,
the current network code).
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from rumpl_ros.model import onnx_network
from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.errors import ModelError, ModelFileError
from rumpl_ros.model.model_file import EXPORT_TOLERANCE, export_model, load_model_file, script_model
from rumpl_ros.model.network import RumplLifter

__all__ = [
    "EXPORT_TOLERANCE",
    "export_checkpoint",
    "export_model",
    "load_checkpoint_model",
    "reexport_model_file",
    "script_model",
]


log = logging.getLogger("rumpl.export")


def load_checkpoint_model(path: str | Path) -> tuple[RumplLifter, dict[str, Any]]:
    """Eager model and checkpoint dict from a ``.pt`` written by ``train``."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        model = RumplLifter(LifterConfig.from_dict(ckpt["model_config"]))
        model.load_state_dict(ckpt["model"])
    except (RuntimeError, KeyError, ValueError, EOFError, OSError) as exc:
        raise ModelFileError(f"{path}: not a RUMPL training checkpoint ({exc})") from None
    return model.eval(), ckpt


def export_checkpoint(checkpoint: str | Path, output: str | Path, *, card: dict[str, Any] | None = None) -> Path:
    """Write ``output`` (TorchScript, metadata inside) and ``output`` + ``.md`` (model card).

    Args:
        checkpoint: a ``best.pt`` / ``last.pt`` from training.
        output: TorchScript path, e.g. ``resource/models/rumpl_default.ts``.
        card: extra model-card fields (data provenance, metrics); merged into the metadata.
    """
    model, ckpt = load_checkpoint_model(checkpoint)
    meta: dict[str, Any] = {
        "model_config": ckpt["model_config"],
        "train_config": ckpt.get("train_config", {}),
        "step": ckpt.get("step"),
        "validation": ckpt.get("history", [])[-1] if ckpt.get("history") else {},
    }
    meta.update(card or {})
    return export_model(model, output, meta)


def reexport_model_file(source: str | Path, output: str | Path, meta_updates: dict[str, Any] | None = None) -> Path:
    """Export an existing model file again with the current network code (same weights and metadata).

    ``meta_updates`` replace metadata fields (e.g. rewritten notes); the runtime's own fields are
    recomputed. The outputs stay those of ``source`` (checked to ``EXPORT_TOLERANCE``).

    Raises:
        ModelFileError: ``source`` is not a RUMPL model file.
        ModelError: the new files do not reproduce ``source``.
    """
    module, meta = load_model_file(Path(source))
    model = onnx_network.network_from_torchscript(module, meta)
    probe = onnx_network.example_inputs(3, 4, seed=9)
    with torch.inference_mode():
        want, got = module(*probe), model(*probe)
    if not onnx_network.output_difference(got, want) <= EXPORT_TOLERANCE:
        raise ModelError(f"{source}: the current network code does not reproduce this model file")
    keep = {k: v for k, v in meta.items() if k not in ("format", "feature_version", "position_scale_m", "parameters")}
    keep.update(meta_updates or {})
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:  # the source may be the output
        staged = export_model(model, Path(tmp) / out.name, keep)
        for suffix in (".onnx", out.suffix + ".md", out.suffix):
            part = staged.with_suffix(suffix)
            if part.is_file():
                os.replace(part, out.with_suffix(suffix))
    return out
