"""Fit the per-joint uncertainty head (``model.network.UncertaintyHead``) of a trained lifter.

The rest of the network is frozen: on a fixed set of synthetic persons (the checkpoint's
training data settings, random rigs of 1-5 views) the head's inputs are computed once,
then only the head is fitted. Its loss, per observed joint (lengths in cm, the head's unit):

* the fused estimate's error ``|x - y|`` (the fusion is what the node publishes);
* the Gaussian negative log-likelihood of the learned estimate's error under ``W_n`` and of
  the triangulated start's error under ``W_t`` (triangulated joints; information matrices,
  ``UncertaintyHead``), so each part is a calibrated uncertainty of its own estimate;
* the Gaussian negative log-likelihood of the fused error under ``g^2 Sigma``, where only the
  inflation ``g`` learns from it (``Sigma`` is held fixed there): the two estimates' errors are
  correlated, so the information sum alone would be overconfident.

``geometry_only`` fits only the per-joint constants (the MLP's output weights stay zero):
the uncertainties then come from the ray geometry and the view confidences alone, the
baseline the learned head is measured against.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from rumpl_ros.model.features import POSITION_SCALE_M
from rumpl_ros.model.network import NETWORK_TO_COVARIANCE_UNITS, RumplLifter, UncertaintyInputs, upgrade_state_dict

from .export import load_checkpoint_model
from .train import SampledFit, TrainConfig, _make_data, sample_chunks, to_tensors

__all__ = ["UncertaintyFit", "UncertaintySamples", "collect_uncertainty_samples", "fit_uncertainty",
           "gaussian_nll", "uncertainty_losses"]

log = logging.getLogger("rumpl.uncertainty")


@dataclass(frozen=True)
class UncertaintyFit(SampledFit):
    """Settings of ``rumpl train-uncertainty`` (the common ones, with their defaults: ``SampledFit``;
    ``width``: the head's MLP).

    Attributes:
        nll_weight: weight of the three likelihood terms against the fused error (cm).
        truncation_prob: per view, share of persons an image border cuts (``ErrorModelConfig``),
            added to the training data's 2D errors: people walking into or out of a view.
        geometry_only: fit only the head's per-joint constants (see the module docstring).
    """

    nll_weight: float = 1.0
    truncation_prob: float = 0.0
    geometry_only: bool = False


class UncertaintySamples(NamedTuple):
    """Fixed fitting set: the head's inputs, the truth (network units) and the observed joints."""

    inputs: UncertaintyInputs
    target: torch.Tensor  # (N, J, 3)
    observed: torch.Tensor  # (N, J) float


def collect_uncertainty_samples(
    model: RumplLifter, gen: Any, cfg: UncertaintyFit, rng: np.random.Generator, *, progress: bool = True
) -> UncertaintySamples:
    """Draw ``cfg.samples`` persons from ``gen`` and record the head's inputs."""
    parts: list[tuple[UncertaintyInputs, torch.Tensor, torch.Tensor]] = []
    chunks = sample_chunks(gen, rng, cfg.samples, cfg.chunk, cfg.views, cfg.view_weights,
                           desc="uncertainty samples", progress=progress)
    with torch.inference_mode():
        for batch, inp in chunks:
            tensors = to_tensors(inp)
            learned, tokens = model.estimate(*tensors)
            head_in = model.uncertainty.inputs(tokens, *tensors[:3], tensors[3], learned, tensors[4])
            target = (batch.joints_world - inp.centre_world[:, None, :]) / POSITION_SCALE_M
            parts.append((head_in, torch.from_numpy(target.astype(np.float32)),
                          torch.from_numpy(inp.observed.astype(np.float32))))
    count = len(UncertaintyInputs._fields)
    fields = UncertaintyInputs(*(torch.cat([part[0][i] for part in parts]) for i in range(count)))
    return UncertaintySamples(fields, torch.cat([p[1] for p in parts]), torch.cat([p[2] for p in parts]))


def gaussian_nll(residual_cm: torch.Tensor, information: torch.Tensor) -> torch.Tensor:
    """(...,) ``0.5 (r^T W r - log det W)`` for residuals (..., 3) and information matrices W (..., 3, 3)."""
    quad = (residual_cm.unsqueeze(-2) @ information @ residual_cm.unsqueeze(-1)).squeeze(-1).squeeze(-1)
    return 0.5 * (quad - torch.logdet(information))


def uncertainty_losses(head: torch.nn.Module, data: UncertaintySamples, idx: torch.Tensor | None = None
                       ) -> dict[str, torch.Tensor]:
    """The fit's terms, means over observed joints: fused error (cm) and three likelihoods."""
    inp = data.inputs if idx is None else UncertaintyInputs(*(t[idx] for t in data.inputs))
    target = data.target if idx is None else data.target[idx]
    obs = data.observed if idx is None else data.observed[idx]
    log_sig = head.log_sigmas(inp.features)
    joints, _, fused_information = head.fuse(inp, log_sig)
    info_t, info_n = head.information(inp, log_sig)
    to_cm = NETWORK_TO_COVARIANCE_UNITS
    err = torch.linalg.vector_norm(joints - target, dim=-1) * to_cm
    g2 = torch.exp(2.0 * log_sig[..., 3]).unsqueeze(-1).unsqueeze(-1)
    nll_f = gaussian_nll((joints - target).detach() * to_cm, fused_information.detach() / g2)
    nll_n = gaussian_nll((inp.learned - target) * to_cm, info_n)
    tri = inp.triangulated * obs
    eye = torch.eye(3, dtype=info_t.dtype)
    nll_t = gaussian_nll((inp.start - target) * to_cm, info_t + (1.0 - tri)[..., None, None] * eye)
    n, nt = obs.sum().clamp_min(1.0), tri.sum().clamp_min(1.0)
    return {"error_cm": (err * obs).sum() / n, "nll_fused": (nll_f * obs).sum() / n,
            "nll_learned": (nll_n * obs).sum() / n, "nll_triangulated": (nll_t * tri).sum() / nt}


def _fit(head: torch.nn.Module, data: UncertaintySamples, cfg: UncertaintyFit, *, progress: bool) -> dict[str, float]:
    from tqdm import tqdm

    params = [head.joint_bias] if cfg.geometry_only else list(head.parameters())
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed)
    n = data.target.shape[0]
    recent: list[dict[str, float]] = []
    head.train()
    with tqdm(range(cfg.steps), desc="uncertainty fit", unit="step", disable=not progress) as bar:
        for step in bar:
            for group in opt.param_groups:
                group["lr"] = cfg.lr * 0.5 * (1.0 + math.cos(math.pi * step / cfg.steps))
            terms = uncertainty_losses(head, data, torch.randint(0, n, (min(cfg.batch_size, n),), generator=gen))
            nll = terms["nll_fused"] + terms["nll_learned"] + terms["nll_triangulated"]
            loss = terms["error_cm"] + cfg.nll_weight * nll
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            recent = [*recent[-199:], {k: float(v.detach()) for k, v in terms.items()}]
            if step % 100 == 0:
                bar.set_postfix(err_cm=f"{np.mean([r['error_cm'] for r in recent]):.3f}")
    head.eval()
    return {k: float(np.mean([r[k] for r in recent])) for k in recent[0]}


def fit_uncertainty(
    checkpoint: str | Path,
    out_dir: str | Path,
    cfg: UncertaintyFit,
    *,
    data_config: TrainConfig | None = None,
    progress: bool = True,
) -> Path:
    """Add (or refit) the uncertainty head of a trained lifter; returns ``out_dir/best.pt``.

    Writes ``out_dir/best.pt`` (a training checkpoint, for ``rumpl export``) and
    ``out_dir/uncertainty.json`` (fit settings, the loss terms on the fitting set and on a
    held-out set of validation subjects, before and after).
    """
    from .prior import _train_config

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    source, ckpt = load_checkpoint_model(checkpoint)
    target_cfg = dataclasses.replace(source.config, uncertainty_width=cfg.width)
    model = RumplLifter(target_cfg)
    state = upgrade_state_dict(source.state_dict(), dataclasses.replace(source.config, uncertainty_width=0),
                               target_cfg)
    model.load_state_dict(state)
    model.eval()
    train_cfg = _train_config(ckpt, data_config, cfg.truncation_prob)
    train_gen, val_gen, _, _ = _make_data(train_cfg)
    t0 = time.perf_counter()
    data = collect_uncertainty_samples(model, train_gen, cfg, np.random.default_rng(cfg.seed), progress=progress)
    val_cfg = dataclasses.replace(cfg, samples=max(cfg.chunk, cfg.samples // 10))
    val = collect_uncertainty_samples(model, val_gen, val_cfg, np.random.default_rng(cfg.seed + 1), progress=False)
    with torch.no_grad():
        before = {k: float(v) for k, v in uncertainty_losses(model.uncertainty, val).items()}
    fitted = _fit(model.uncertainty, data, cfg, progress=progress)
    with torch.no_grad():
        after = {k: float(v) for k, v in uncertainty_losses(model.uncertainty, val).items()}
    log.info("uncertainty: validation fused error %.3f -> %.3f cm, NLL fused %.3f -> %.3f",
             before["error_cm"], after["error_cm"], before["nll_fused"], after["nll_fused"])
    summary = {"config": dataclasses.asdict(cfg), "source": str(checkpoint), "samples": int(data.target.shape[0]),
               "fitting_set_after": fitted, "validation_before": before, "validation_after": after,
               "elapsed_s": time.perf_counter() - t0}
    return _save(Path(out_dir), model, ckpt, summary)


def _save(out: Path, model: RumplLifter, ckpt: dict[str, Any], summary: dict[str, Any]) -> Path:
    """``out/best.pt``: ``ckpt`` with ``model``'s weights and config and one history entry; ``out/uncertainty.json``."""
    out.mkdir(parents=True, exist_ok=True)
    entry = {"step": ckpt.get("step"), "uncertainty": True, **summary["validation_after"]}
    state = {**ckpt, "model": {k: v.detach().cpu() for k, v in model.state_dict().items()}, "optimizer": None,
             "history": [*ckpt.get("history", []), entry], "model_config": model.config.to_dict(),
             "uncertainty_config": summary["config"]}
    torch.save(state, out / "best.pt")
    (out / "uncertainty.json").write_text(json.dumps(summary, indent=1))
    return out / "best.pt"
