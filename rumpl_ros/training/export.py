"""Export a trained checkpoint to TorchScript with its metadata and a model card."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import torch

from rumpl_ros.model.config import FEATURE_VERSION, META_FILE, LifterConfig
from rumpl_ros.model.errors import ModelFileError
from rumpl_ros.model.features import POSITION_SCALE_M
from rumpl_ros.model.network import RumplLifter

__all__ = ["export_checkpoint", "export_model", "load_checkpoint_model", "script_model"]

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


def script_model(model: RumplLifter) -> torch.jit.ScriptModule:
    """TorchScript of the network: any number of persons and views per call."""
    return torch.jit.script(model.eval())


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


def export_model(model: RumplLifter, output: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Script ``model`` and save it with the runtime's metadata (and a model card beside it)."""
    full: dict[str, Any] = {
        "format": "rumpl_ros.lifter",
        "feature_version": FEATURE_VERSION,
        "position_scale_m": POSITION_SCALE_M,
        "model_config": model.config.to_dict(),
        "parameters": sum(p.numel() for p in model.parameters()),
    }
    full.update(meta or {})
    scripted = script_model(model)
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.jit.save(scripted, str(out), _extra_files={META_FILE: json.dumps(full, indent=1)})
    _write_card(out.with_suffix(out.suffix + ".md"), full)
    log.info("exported %s (%d parameters)", out, full["parameters"])
    return out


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
