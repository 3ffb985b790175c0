"""Train the pose-prior refiner (``model.network.PosePrior``) of a trained lifter.

The transformer is frozen: its outputs on a fixed set of synthetic persons (CMU training
subjects, fresh random rigs, the same scene sampler, augmentation and 2D error model as
the lifter's training) are computed once, and only the refiner is fitted to what the
transformer leaves on the triangulated joints. That takes minutes on a CPU where a
transformer run takes an hour, and it learns the whole-body correction that the
transformer's per-joint head did not learn in its CPU budget (measured: docs/model.md).

Units: the loss is the mean Euclidean error in metres over the triangulated joints.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch

from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.features import POSITION_SCALE_M
from rumpl_ros.model.network import RumplLifter, rotate_z, upgrade_state_dict
from rumpl_ros.skeleton import FACE_INDICES

from .export import load_checkpoint_model
from .train import (
    SampledFit,
    TrainConfig,
    _make_data,
    evaluate_sets,
    sample_chunks,
    to_tensors,
    validation_sets,
    with_noise_options,
)

__all__ = ["PriorSamples", "PriorTrainConfig", "collect_samples", "fitting_error_mm", "graft_prior", "train_prior",
           "without_face_corrections"]

log = logging.getLogger("rumpl.prior")


@dataclass(frozen=True)
class PriorTrainConfig(SampledFit):
    """Settings of ``rumpl train-prior`` (the common ones: ``SampledFit``; ``width``: the refiner MLP's two
    hidden layers; persons without any triangulated joint are dropped from the samples).

    Attributes:
        max_correction_m: ``LifterConfig.prior_max_correction_m`` of the result (the bound
            applies when the model runs; the fit itself is unbounded). 0: no bound.
        geometry: the refiner also reads each triangulated joint's uncertainty shape and
            ray offset (``LifterConfig.prior_geometry``).
        zero_tri_head: the transformer's head leaves triangulated joints where the
            triangulation put them (a split head whose triangulated-joint part is zero), so
            only the refiner moves them. Its corrections there were measured to be
            sub-millimetre noise on synthetic data (docs/model.md).
        yaw: the refiner works in the person's horizontal frame (``LifterConfig.prior_yaw``).
        face_corrections: the refiner also corrects the face keypoints. Off, their rows of
            its last layer are set to zero after the fit (the fit itself is unchanged): the
            synthetic face keypoints are fixed offsets in the head frame, so a prior learns
            that rigid face, not a real detector's (measured on the real recordings:
            docs/model.md). The face keypoints stay refiner inputs.
        init_refiner: warm start: the fit begins from the refiner of this checkpoint (fitted
            with ``zero_tri_head``, of the same width, geometry and yaw settings) instead of
            a fresh one. With a new ``seed`` the fit sees fresh persons, so a warm start
            extends an earlier fit's steps and data (measured on the shipped refiner: 48,000
            more steps moved validation by 0.1 mm; docs/model.md). None: a fresh refiner.
    """

    MIN_VIEWS: ClassVar[int] = 2

    width: int = 1024
    samples: int = 400_000
    views: tuple[int, ...] = (2, 3, 4, 5)
    view_weights: tuple[float, ...] = (2.0, 1.5, 1.0, 1.0)
    steps: int = 12_000
    batch_size: int = 512
    lr: float = 1e-3
    max_correction_m: float = 2.0
    geometry: bool = False
    zero_tri_head: bool = False
    yaw: bool = False
    face_corrections: bool = True
    init_refiner: str | None = None


class PriorSamples(NamedTuple):
    """Fixed fitting set (torch, float32).

    Attributes:
        features: (N, 6 J), or (N, 13 J) with geometry, refiner inputs (``PosePrior.features``).
        triangulated: (N, J) 1 where the joint has a triangulated start.
        base: (N, J, 3) the lifter's output without the refiner, network units.
        target: (N, J, 3) true joints, network units (recentred, / ``POSITION_SCALE_M``).

    ``base`` and ``target`` are in the refiner's frame (``PosePrior.frame``: turned about
    world z for a ``yaw`` refiner), where its corrections are; the error is the same.
    """

    features: torch.Tensor
    triangulated: torch.Tensor
    base: torch.Tensor
    target: torch.Tensor


def _without_prior(model: RumplLifter) -> RumplLifter:
    """A copy of ``model`` with no refiner (the frozen transformer)."""
    cfg = dataclasses.replace(model.config, prior_width=0)
    base = RumplLifter(cfg)
    base.load_state_dict(upgrade_state_dict(model.state_dict(), model.config, cfg))
    return base.eval()


def collect_samples(
    model: RumplLifter, gen: Any, cfg: PriorTrainConfig, rng: np.random.Generator, *, progress: bool = True
) -> PriorSamples:
    """Draw ``cfg.samples`` persons from ``gen`` and record the refiner's fitting set."""
    base_model = _without_prior(model)
    helper = model.prior if model.use_prior else None
    if helper is None:
        raise ValueError("model has no refiner (prior_width = 0)")
    parts: list[tuple[torch.Tensor, ...]] = []
    chunks = sample_chunks(gen, rng, cfg.samples, cfg.chunk, cfg.views, cfg.view_weights, desc="prior samples",
                           progress=progress)
    with torch.inference_mode():
        for batch, inp in chunks:
            keep = inp.init_state[..., 0].any(axis=1)
            if not keep.any():
                continue
            tensors = to_tensors(inp)
            base = base_model(*tensors)
            feats = helper.features(*tensors)
            target = torch.from_numpy(((batch.joints_world - inp.centre_world[:, None, :]) / POSITION_SCALE_M)
                                      .astype(np.float32))
            if helper.yaw:
                frame = helper.frame(tensors[3], tensors[4])
                base, target = rotate_z(base, frame), rotate_z(target, frame)
            k = torch.from_numpy(keep)
            parts.append((feats[k], tensors[4][..., 0][k], base[k], target[k]))
    if not parts:
        raise ValueError("no sample with a triangulated joint was drawn")
    return PriorSamples(*(torch.cat([part[i] for part in parts]) for i in range(4)))


def fitting_error_mm(prior: torch.nn.Module | None, data: PriorSamples, scale: float) -> float:
    """Mean error (mm) over the triangulated joints of the fitting set, with or without the refiner."""
    with torch.inference_mode():
        pred = data.base
        if prior is not None:
            pred = pred + prior.correct(data.features, data.triangulated) * scale
        err = torch.linalg.vector_norm(pred - data.target, dim=-1) * POSITION_SCALE_M * 1000.0
        tri = data.triangulated
        return float((err * tri).sum() / tri.sum().clamp_min(1.0))


def _fit(prior: torch.nn.Module, data: PriorSamples, cfg: PriorTrainConfig, scale: float, *, progress: bool) -> float:
    """Fit the refiner; returns the last 200 steps' mean loss in millimetres."""

    def batch_loss(idx: torch.Tensor) -> torch.Tensor:
        tri = data.triangulated[idx]
        pred = data.base[idx] + prior.correct(data.features[idx], tri) * scale
        err = torch.linalg.vector_norm(pred - data.target[idx], dim=-1) * POSITION_SCALE_M
        return (err * tri).sum() / tri.sum().clamp_min(1.0)

    losses = cfg.fit(prior, data.features.shape[0], batch_loss, desc="prior fit", progress=progress, shown=1000.0)
    return float(np.mean(losses[-200:])) * 1000.0


def without_face_corrections(prior: torch.nn.Module) -> None:
    """Zero the rows of ``prior``'s last layer that correct the face keypoints (in place).

    Each joint's correction is its own rows of the last layer, so the other joints'
    corrections are unchanged.
    """
    with torch.no_grad():
        for j in FACE_INDICES:
            prior.out.weight[3 * j:3 * j + 3] = 0.0
            prior.out.bias[3 * j:3 * j + 3] = 0.0


def _check_transformer_free_refiner(donor: RumplLifter, donor_path: str | Path, config: LifterConfig,
                                    checkpoint: str | Path) -> None:
    """Raise ValueError unless ``donor``'s refiner never depended on its transformer (fitted with
    ``zero_tri_head``) and uses the correction units of ``config`` (the model of ``checkpoint``)."""
    dc = donor.config
    if not donor.use_prior:
        raise ValueError(f"{donor_path}: no pose-prior refiner to start from")
    if not dc.split_head or bool(donor.head_tri_weight.any()) or bool(donor.head_tri_bias.any()):
        raise ValueError(f"{donor_path}: its transformer moves triangulated joints, so its refiner was fitted to "
                         "that transformer; fit one for this checkpoint (rumpl train-prior --zero-tri-head)")
    if dc.correction_scale_tri != config.correction_scale_tri:
        raise ValueError(f"correction units differ: {dc.correction_scale_tri} m ({donor_path}) against "
                         f"{config.correction_scale_tri} m ({checkpoint})")


def _warm_start(model: RumplLifter, cfg: PriorTrainConfig, checkpoint: str | Path) -> None:
    """Load the refiner of ``cfg.init_refiner`` into ``model`` (in place), after checking it fits."""
    assert cfg.init_refiner is not None
    if not cfg.zero_tri_head:  # (checked before the donor file is read)
        raise ValueError("--init-refiner needs --zero-tri-head: the warm-started refiner was fitted to the "
                         "triangulated joints, not to this transformer's corrections of them")
    donor, _ = load_checkpoint_model(cfg.init_refiner)
    _check_transformer_free_refiner(donor, cfg.init_refiner, model.config, checkpoint)
    dc, mc = donor.config, model.config
    got = (dc.prior_width, dc.prior_geometry, dc.prior_yaw)
    want = (mc.prior_width, mc.prior_geometry, mc.prior_yaw)
    if got != want:
        raise ValueError(f"{cfg.init_refiner}: its refiner (width, geometry, yaw) = {got} differs from the fit's "
                         f"{want}; pass the same --width / --geometry / --yaw")
    model.prior.load_state_dict(donor.prior.state_dict())


def _train_config(ckpt: dict[str, Any], data_config: TrainConfig | None, truncation_prob: float = 0.0) -> TrainConfig:
    """The data settings a fit draws from: ``data_config``, else the checkpoint's own training config;
    with ``truncation_prob`` > 0 image borders cut that share of the views (``with_noise_options``)."""
    if data_config is None:
        known = {f.name for f in dataclasses.fields(TrainConfig)}  # keys another version wrote are left out
        data_config = TrainConfig.from_dict({k: v for k, v in (ckpt.get("train_config") or {}).items() if k in known})
    return with_noise_options(data_config, truncation_prob=truncation_prob) if truncation_prob > 0 else data_config


def train_prior(
    checkpoint: str | Path,
    out_dir: str | Path,
    cfg: PriorTrainConfig,
    *,
    data_config: TrainConfig | None = None,
    progress: bool = True,
) -> Path:
    """Add (or refit) the refiner of a trained lifter; returns ``out_dir/best.pt``.

    Args:
        checkpoint: a ``best.pt`` / ``last.pt`` of ``rumpl train``.
        out_dir: output folder: ``best.pt`` (same format as training checkpoints, so
            ``rumpl export`` takes it) and ``prior.json`` (validation before and after).
        cfg: refiner settings.
        data_config: the pose pools, augmentation and 2D error model to draw from
            (default: the checkpoint's own training config).
    """
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    source, ckpt = load_checkpoint_model(checkpoint)
    target_cfg = dataclasses.replace(source.config, prior_width=cfg.width, prior_max_correction_m=0.0,
                                     prior_geometry=cfg.geometry, prior_yaw=cfg.yaw,
                                     split_head=source.config.split_head or cfg.zero_tri_head)
    model = RumplLifter(target_cfg)
    model.load_state_dict(upgrade_state_dict(source.state_dict(), source.config, target_cfg))
    if source.config.prior_width == cfg.width and source.use_prior:  # refit from scratch
        model.prior = type(model.prior)(target_cfg.num_joints, cfg.width, cfg.geometry, cfg.yaw)
    if cfg.zero_tri_head:
        with torch.no_grad():
            model.head_tri_weight.zero_()
            model.head_tri_bias.zero_()
    if cfg.init_refiner:
        _warm_start(model, cfg, checkpoint)
    model.eval()
    train_cfg = _train_config(ckpt, data_config)
    train_gen, val_gen, _, _ = _make_data(train_cfg)
    val_sets = validation_sets(val_gen, train_cfg)
    before = evaluate_sets(model, val_sets)
    t0 = time.perf_counter()
    data = collect_samples(model, train_gen, cfg, np.random.default_rng(cfg.seed), progress=progress)
    log.info("prior: %d persons with triangulated joints (%.0f s)", data.features.shape[0], time.perf_counter() - t0)
    base_mm = fitting_error_mm(None, data, target_cfg.correction_scale_tri)
    loss_mm = _fit(model.prior, data, cfg, target_cfg.correction_scale_tri, progress=progress)
    if not cfg.face_corrections:
        without_face_corrections(model.prior)
    fitted_mm = fitting_error_mm(model.prior, data, target_cfg.correction_scale_tri)
    log.info("prior: fitting set error on triangulated joints %.2f -> %.2f mm", base_mm, fitted_mm)
    target_cfg = dataclasses.replace(target_cfg, prior_max_correction_m=cfg.max_correction_m)
    bounded = RumplLifter(target_cfg)  # the same weights with the bound on
    bounded.load_state_dict(model.state_dict())
    model = bounded.eval()
    after = evaluate_sets(model, val_sets)
    for v in train_cfg.val_views:
        log.info("prior, %d views, validation KP* on triangulated joints: %.1f -> %.1f mm (triangulation %.1f)", v,
                 before[f"v{v}_lifter_kpstar_on_tri"], after[f"v{v}_lifter_kpstar_on_tri"], after[f"v{v}_tri_kpstar"])
    entry = {"train_loss_mm": loss_mm, "elapsed_s": time.perf_counter() - t0}
    summary = {"config": dataclasses.asdict(cfg), "source": str(checkpoint), "samples": int(data.features.shape[0]),
               "train_loss_mm": loss_mm, "fitting_error_before_mm": base_mm, "fitting_error_after_mm": fitted_mm,
               "validation_before": before, "validation_after": after}
    return _save_refined(out_dir, model, ckpt, entry, after, dataclasses.asdict(cfg), str(checkpoint), summary)


def _save_refined(
    out_dir: str | Path,
    model: RumplLifter,
    ckpt: dict[str, Any],
    entry: dict[str, Any],
    after: dict[str, float],
    prior_config: Any,
    prior_source: str,
    summary: dict[str, Any],
) -> Path:
    """Write ``out_dir/best.pt`` (a training checkpoint of ``model``, ``ckpt``'s history plus one
    entry: ``entry`` and the validation ``after``) and ``out_dir/prior.json`` (``summary``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state = {
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer": None,
        "step": ckpt.get("step"),
        "history": [*ckpt.get("history", []), {"step": ckpt.get("step"), "prior": True, **entry, **after}],
        "best": after.get("v2_lifter_kpstar", float("nan")),
        "model_config": model.config.to_dict(),
        "train_config": ckpt.get("train_config", {}),
        "prior_config": prior_config,
        "prior_source": prior_source,
    }
    torch.save(state, out / "best.pt")
    (out / "prior.json").write_text(json.dumps(summary, indent=1))
    return out / "best.pt"


def graft_prior(
    checkpoint: str | Path,
    refiner_from: str | Path,
    out_dir: str | Path,
    *,
    data_config: TrainConfig | None = None,
    threads: int = 1,
    max_correction_m: float | None = None,
) -> Path:
    """Put the fitted refiner of ``refiner_from`` on the transformer of ``checkpoint`` (no fit).

    Exact where the refiner never depended on its transformer: its inputs are the
    triangulated start and the rays (``PosePrior.features``), and its targets are what the
    transformer leaves on the triangulated joints, which is the triangulation itself when
    that transformer's split head has a zero triangulated-joint part (``train-prior
    --zero-tri-head``). The result gets the same zero part, the refiner's config (width,
    geometry inputs, bound) and its weights, so its triangulated joints are those of
    ``refiner_from`` on every input; only the other joints come from ``checkpoint``.
    ``max_correction_m`` replaces the donor's bound of one joint's correction (metres, 0:
    none); the fit never depended on it (it is applied only when the model runs), so the
    result is the donor's refiner with another bound. None keeps the donor's.
    Writes ``out_dir/best.pt`` and ``out_dir/prior.json`` as ``train_prior`` does
    (validation of ``checkpoint`` as it is, then with the refiner).

    Raises:
        ModelFileError: a checkpoint cannot be read.
        ValueError: ``refiner_from`` has no refiner, or its transformer moves triangulated
            joints, or the two use different correction units.
    """
    torch.set_num_threads(threads)
    source, ckpt = load_checkpoint_model(checkpoint)
    donor, donor_ckpt = load_checkpoint_model(refiner_from)
    dc = donor.config
    _check_transformer_free_refiner(donor, refiner_from, source.config, checkpoint)
    bound = dc.prior_max_correction_m if max_correction_m is None else float(max_correction_m)
    target_cfg = dataclasses.replace(source.config, prior_width=dc.prior_width, prior_geometry=dc.prior_geometry,
                                     prior_yaw=dc.prior_yaw, prior_max_correction_m=bound, split_head=True)
    model = RumplLifter(target_cfg)
    model.load_state_dict(upgrade_state_dict(source.state_dict(), source.config, target_cfg))
    with torch.no_grad():
        model.head_tri_weight.zero_()
        model.head_tri_bias.zero_()
    model.prior.load_state_dict(donor.prior.state_dict())
    model.eval()
    train_cfg = _train_config(ckpt, data_config)
    _, val_gen, _, _ = _make_data(train_cfg)
    val_sets = validation_sets(val_gen, train_cfg)
    before, after = evaluate_sets(source, val_sets), evaluate_sets(model, val_sets)
    for v in train_cfg.val_views:
        log.info("grafted refiner, %d views, validation KP* %.1f -> %.1f mm, all joints %.1f -> %.1f mm", v,
                 before[f"v{v}_lifter_kpstar"], after[f"v{v}_lifter_kpstar"],
                 before[f"v{v}_lifter_mpjpe"], after[f"v{v}_lifter_mpjpe"])
    prior_config = donor_ckpt.get("prior_config")
    if max_correction_m is not None and isinstance(prior_config, dict):
        prior_config = {**prior_config, "max_correction_m": bound}
    summary = {"grafted_from": str(refiner_from), "source": str(checkpoint), "config": prior_config,
               "validation_before": before, "validation_after": after}
    return _save_refined(out_dir, model, ckpt, {"grafted_from": str(refiner_from)}, after, prior_config,
                         f"{refiner_from} (grafted; fitted on {donor_ckpt.get('prior_source')})", summary)
