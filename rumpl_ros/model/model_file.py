"""The RUMPL model file: write (``export_model``) and read (``load_model_file``).

A model is ``<name>.ts``: the ``network.RumplLifter`` scripted to TorchScript, with its
metadata (``config.META_FILE``: format, feature version, network configuration,
provenance) inside; ``<name>.onnx`` beside it: the same module traced to ONNX for ONNX
Runtime, recording the ``.ts`` file's SHA-256; and ``<name>.ts.md``, the model card made
from the metadata. Training (``rumpl_ros.training.export``) and the bag tools write models
with ``export_model``; the runtime reads them with ``load_model_file``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import torch

from . import onnx_network
from .config import FEATURE_VERSION, META_FILE
from .errors import ModelError, ModelFileError
from .features import POSITION_SCALE_M
from .network import RumplLifter

__all__ = ["EXPORT_TOLERANCE", "export_model", "load_model_file", "script_model"]

#: The ONNX graph must give the TorchScript file's outputs to this at export, network units (40 micrometres).
EXPORT_TOLERANCE = 1e-5

log = logging.getLogger("rumpl.export")


def load_model_file(path: Path) -> tuple[torch.jit.ScriptModule, dict[str, Any]]:
    """The TorchScript module (eval mode) and metadata of a RUMPL model file.

    Raises:
        ModelFileError: missing or unreadable file, not a RUMPL export, or made for other features.
    """
    if not path.is_file():
        raise ModelFileError(f"lifter model not found: {path}")
    extra = {META_FILE: ""}
    try:
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except (RuntimeError, ValueError, OSError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ModelFileError(f"{path}: not a TorchScript file ({why})") from None
    try:
        meta = json.loads(extra[META_FILE] or "{}")
    except json.JSONDecodeError:
        meta = {}
    if meta.get("format") != "rumpl_ros.lifter":
        raise ModelFileError(f"{path}: TorchScript file without rumpl_ros metadata ({META_FILE})")
    if meta.get("feature_version") != FEATURE_VERSION or meta.get("position_scale_m") != POSITION_SCALE_M:
        raise ModelFileError(
            f"{path}: feature version {meta.get('feature_version')} / scale {meta.get('position_scale_m')} "
            f"does not match this rumpl_ros (version {FEATURE_VERSION}, scale {POSITION_SCALE_M}); re-export it"
        )
    return module.eval(), meta


def script_model(model: RumplLifter) -> torch.jit.ScriptModule:
    """TorchScript of the network: any number of persons and views per call."""
    return torch.jit.script(model.eval())


def export_model(
    model: RumplLifter, output: str | Path, meta: dict[str, Any] | None = None, *, onnx: bool = True
) -> Path:
    """Script ``model`` and save it with the runtime's metadata, its ONNX graph and a model card beside it.

    Args:
        model: the network.
        output: TorchScript path, e.g. ``resource/models/rumpl_default.ts``; the graph goes to
            the same path with ``.onnx``, the card to ``.ts.md``.
        meta: extra metadata (provenance, evaluation, notes); merged into the runtime's.
        onnx: also write the ONNX graph (needs the ``onnx`` package; where it is missing the
            graph is skipped with a warning and the runtime converts the file at load).

    Raises:
        ModelError: the graph does not reproduce the TorchScript file (``EXPORT_TOLERANCE``).
    """
    full: dict[str, Any] = {
        "format": "rumpl_ros.lifter",
        "feature_version": FEATURE_VERSION,
        "position_scale_m": POSITION_SCALE_M,
        "model_config": model.config.to_dict(),
        "parameters": sum(p.numel() for p in model.parameters()),
    }
    full.update(meta or {})
    model = model.eval()
    scripted = script_model(model)
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.jit.save(scripted, str(out), _extra_files={META_FILE: json.dumps(full, indent=1)})
    graph_path = out.with_suffix(".onnx")
    if onnx:
        missing = onnx_network.onnx_export_missing()
        if missing is None:
            _write_graph(model, scripted, out, graph_path)
        else:
            log.warning("%s: ONNX graph not written (%s)", graph_path, missing)
    _write_card(out.with_suffix(out.suffix + ".md"), full)
    log.info("exported %s (%d parameters)", out, full["parameters"])
    return out


def _write_graph(model: RumplLifter, scripted: torch.jit.ScriptModule, ts_path: Path, graph_path: Path) -> None:
    """Write ``model``'s ONNX graph for the TorchScript file ``ts_path``, checked against ``scripted``."""
    graph = onnx_network.onnx_graph(model, onnx_network.file_sha256(ts_path))
    net = onnx_network.OnnxNetwork(graph) if onnx_network.onnx_runtime_missing() is None else None
    if net is not None:
        worst = 0.0
        for persons, views in ((1, 1), (3, 4), (8, 8)):
            probe = onnx_network.example_inputs(persons, views, seed=persons + views)
            with torch.inference_mode():
                want = scripted(*probe).numpy()
            worst = max(worst, onnx_network.output_difference(net(*(t.numpy() for t in probe)), want))
        if not worst <= EXPORT_TOLERANCE:
            raise ModelError(f"{graph_path}: the ONNX graph differs from the TorchScript file by {worst:.3g} "
                             f"network units (more than {EXPORT_TOLERANCE})")
    graph_path.write_bytes(graph)


def _write_card(path: Path, meta: dict[str, Any]) -> None:
    lines = [
        f"# Model card: {path.name[:-3]}",
        "",
        "RUMPL multi-view 2D-to-3D pose lifter (rumpl_ros), TorchScript export.",
        "",
        "## Configuration",
        "```json",
        json.dumps(meta.get("model_config", {}), indent=1),
        "```",
        f"Parameters: {meta.get('parameters')}; training steps: {meta.get('step')}; "
        f"feature version {meta.get('feature_version')}.",
        "",
    ]
    for key in ("data", "licences", "evaluation", "notes"):
        if key in meta:
            lines += [f"## {key.capitalize()}", "", str(meta[key]) if not isinstance(meta[key], (dict, list))
                      else "```json\n" + json.dumps(meta[key], indent=1) + "\n```", ""]
    lines += ["## Last validation (validation subjects, synthetic rigs)", "```json",
              json.dumps(meta.get("validation", {}), indent=1), "```", ""]
    lines += ["## Training configuration", "```json", json.dumps(meta.get("train_config", {}), indent=1), "```", ""]
    path.write_text("\n".join(lines), encoding="utf-8")
