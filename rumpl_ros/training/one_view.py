"""Fit the one-view refiner (``model.network.OneViewRefiner``) of a trained lifter.

Everything before it (transformer, pose-prior refiner) is frozen and the uncertainty head,
which comes after it, is dropped: refit it on the result (``rumpl train-uncertainty``). On a
fixed set of synthetic persons (the checkpoint's training data settings; rigs of 1-5 views,
mostly 2 and 3, where joints one view sees are common) the network's estimate, the one-view
joints and their ray directions are computed once; then only the refiner is fitted, to the
mean error of the joints one view sees (cm).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from rumpl_ros.model.features import POSITION_SCALE_M
from rumpl_ros.model.network import OneViewRefiner, RumplLifter, upgrade_state_dict

from .export import load_checkpoint_model
from .train import SampledFit, TrainConfig, _make_data, sample_chunks, to_tensors

__all__ = ["OneViewFit", "OneViewSamples", "collect_one_view_samples", "fit_one_view", "one_view_error_mm"]

log = logging.getLogger("rumpl.one_view")

#: Network units -> cm.
_TO_CM = POSITION_SCALE_M * 100.0


@dataclass(frozen=True)
class OneViewFit(SampledFit):
    """Settings of ``rumpl train-one-view`` (the common ones: ``SampledFit``; ``width``: the refiner's two
    layers).

    Attributes:
        truncation_prob: per view, share of persons an image border cuts (``ErrorModelConfig``),
            added to the training data's 2D errors: people walking into or out of a view.
    """

    width: int = 512
    samples: int = 300_000
    view_weights: tuple[float, ...] = (0.5, 3.0, 1.5, 0.5, 0.5)
    steps: int = 12000
    truncation_prob: float = 0.15


class OneViewSamples(NamedTuple):
    """Fixed fitting set (network units): the estimate before the refiner, the one-view joints,
    their ray directions, the truth, and each person's view count."""

    estimate: torch.Tensor  # (N, J, 3)
    one: torch.Tensor  # (N, J)
    direction: torch.Tensor  # (N, J, 3)
    target: torch.Tensor  # (N, J, 3)
    views: torch.Tensor  # (N,)


def collect_one_view_samples(model: RumplLifter, gen: Any, cfg: OneViewFit, rng: np.random.Generator, *,
                             progress: bool = True) -> OneViewSamples:
    """Draw ``cfg.samples`` persons from ``gen`` and record the refiner's inputs (its output still zero)."""
    parts: list[tuple[torch.Tensor, ...]] = []
    chunks = sample_chunks(gen, rng, cfg.samples, cfg.chunk, cfg.views, cfg.view_weights,
                           desc="one-view samples", progress=progress)
    with torch.inference_mode():
        for batch, inp in chunks:
            t = to_tensors(inp)
            estimate, _ = model.estimate(*t)
            one, direction = model.one_view.inputs(t[0], t[2], t[4])
            target = (batch.joints_world - inp.centre_world[:, None, :]) / POSITION_SCALE_M
            views = torch.from_numpy(np.asarray(batch.view_mask, dtype=np.float32).sum(axis=1))
            parts.append((estimate, one, direction, torch.from_numpy(target.astype(np.float32)), views))
    return OneViewSamples(*(torch.cat([p[i] for p in parts]) for i in range(5)))


def _one_view_error_cm(refiner: OneViewRefiner, data: OneViewSamples, idx: torch.Tensor | None = None) -> torch.Tensor:
    pick = (lambda t: t) if idx is None else (lambda t: t[idx])
    one = pick(data.one)
    if not bool(one.any()):  # the refiner skips such a batch: a zero loss that still reaches its weights
        return refiner.out.bias.sum() * 0.0
    moved = refiner(pick(data.estimate), one, pick(data.direction))
    err = torch.linalg.vector_norm(moved - pick(data.target), dim=-1) * _TO_CM
    return (err * one).sum() / one.sum().clamp_min(1.0)


def one_view_error_mm(refiner: OneViewRefiner, data: OneViewSamples) -> dict[str, float]:
    """Mean error of the one-view joints, mm, in all and by the person's view count."""
    with torch.no_grad():
        moved = refiner(data.estimate, data.one, data.direction)
    err = torch.linalg.vector_norm(moved - data.target, dim=-1) * _TO_CM * 10.0
    out = {"all": float((err * data.one).sum() / data.one.sum().clamp_min(1.0))}
    for v in sorted({int(x) for x in data.views.tolist()}):
        sel = data.one * (data.views == v).float().unsqueeze(-1)
        if sel.sum() > 0:
            out[f"{v}_views"] = float((err * sel).sum() / sel.sum())
    return out


def _fit(refiner: OneViewRefiner, data: OneViewSamples, cfg: OneViewFit, *, progress: bool) -> float:
    """Fit the refiner; returns the last 200 steps' mean one-view error, cm."""
    losses = cfg.fit(refiner, data.target.shape[0], lambda idx: _one_view_error_cm(refiner, data, idx),
                     desc="one-view fit", progress=progress)
    return float(np.mean(losses[-200:]))


def fit_one_view(checkpoint: str | Path, out_dir: str | Path, cfg: OneViewFit, *,
                 data_config: TrainConfig | None = None, progress: bool = True) -> Path:
    """Add (or refit) the one-view refiner of a trained lifter; returns ``out_dir/best.pt``.

    The checkpoint's uncertainty head is dropped (it was fitted to the estimate before the
    refiner). Writes ``out_dir/best.pt`` and ``out_dir/one_view.json`` (settings, the one-view
    error on the fitting set and on validation subjects before and after, by view count).
    """
    from .prior import _train_config

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    source, ckpt = load_checkpoint_model(checkpoint)
    base = dataclasses.replace(source.config, uncertainty_width=0, one_view_width=0)
    target_cfg = dataclasses.replace(base, one_view_width=cfg.width)
    model = RumplLifter(target_cfg)
    state = {k: v for k, v in source.state_dict().items()
             if not k.startswith(("uncertainty.", "one_view."))}
    model.load_state_dict(upgrade_state_dict(state, base, target_cfg))
    model.eval()
    train_gen, val_gen, _, _ = _make_data(_train_config(ckpt, data_config, cfg.truncation_prob))
    t0 = time.perf_counter()
    data = collect_one_view_samples(model, train_gen, cfg, np.random.default_rng(cfg.seed), progress=progress)
    val_cfg = dataclasses.replace(cfg, samples=max(cfg.chunk, cfg.samples // 10))
    val = collect_one_view_samples(model, val_gen, val_cfg, np.random.default_rng(cfg.seed + 1), progress=False)
    before = one_view_error_mm(model.one_view, val)
    fitted_cm = _fit(model.one_view, data, cfg, progress=progress)
    after = one_view_error_mm(model.one_view, val)
    log.info("one-view refiner: validation one-view joints %.1f -> %.1f mm", before["all"], after["all"])
    summary = {"config": dataclasses.asdict(cfg), "source": str(checkpoint), "samples": int(data.target.shape[0]),
               "fitting_set_after_cm": fitted_cm, "validation_before_mm": before, "validation_after_mm": after,
               "elapsed_s": time.perf_counter() - t0}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    entry = {"step": ckpt.get("step"), "one_view": True, **{f"one_view_{k}_mm": v for k, v in after.items()}}
    saved = {**ckpt, "model": {k: v.detach().cpu() for k, v in model.state_dict().items()}, "optimizer": None,
             "history": [*ckpt.get("history", []), entry], "model_config": model.config.to_dict(),
             "one_view_config": summary["config"]}
    torch.save(saved, out / "best.pt")
    (out / "one_view.json").write_text(json.dumps(summary, indent=1))
    return out / "best.pt"
