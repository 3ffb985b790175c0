"""Training loop for the RUMPL lifter on synthetic 2D-3D pairs (CPU-friendly).

Data are generated on the fly (``synth.dataset``): every sample gets a fresh
random rig, so the model never sees the same camera layout twice. Model
selection uses the validation subjects only; the test subjects are never used
here.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
import yaml

from rumpl_ros.evaluation import mpjpe_mm
from rumpl_ros.model import preprocessing
from rumpl_ros.model.config import LifterConfig, preset
from rumpl_ros.model.features import POSITION_SCALE_M, LifterInputs
from rumpl_ros.model.network import RumplLifter, upgrade_state_dict
from rumpl_ros.skeleton import KPSTAR_INDICES

__all__ = [
    "SampledFit",
    "TrainConfig",
    "batch_to_inputs",
    "export_pose_pools",
    "load_train_config",
    "pose_pools",
    "resolve_device",
    "train",
    "validation_sets",
    "with_noise_options",
]

log = logging.getLogger("rumpl.train")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs (loaded from YAML, see config/train_*.yaml).

    Attributes:
        model: preset name (``default``, ``small``, ``paper``) or a dict of ``LifterConfig`` fields.
        steps: optimiser steps.
        batch_size: samples per step.
        lr: peak learning rate (AdamW), cosine decay after ``warmup_steps``.
        weight_decay: AdamW weight decay.
        warmup_steps: linear warm-up.
        grad_clip: gradient-norm clip.
        views: (min, max) views per sample, drawn per sample.
        view_weights: optional sampling weights for view counts min..max.
        eval_every: steps between validations and checkpoints.
        val_samples: samples per validation view count.
        val_views: view counts validated.
        seed: master seed.
        threads: torch intra-op threads.
        target_fps: motion resampling rate for the pose pool.
        augment: enable pose augmentation.
        augment_options: fields of ``synth.augment.AugmentConfig`` (None: its defaults), e.g.
            ``bone_overrides`` for detector-dependent bone lengths.
        data_root: CMU mocap folder (None: the shared data folder).
        cache_dir: motion cache folder.
        data_workers: background processes that generate batches and their inputs
            while the network trains (0: generate in the training process).
        noise_model: 2D error model of the training batches: ``handmade`` (the
            calibrated ``synth.noise`` model) or ``bank`` (the MHP error bank,
            ``synth.error_bank``); validation always uses the hand-made model, so
            validation numbers stay comparable between runs.
        noise_bank: bank file for ``noise_model: bank`` (None: the shipped
            ``resource/error_bank/mhp_bank.npz``).
        noise_bank_options: fields of ``synth.error_bank.BankSamplerConfig``
            (``remove_bias``, ``confidence``, ``view_shift``, ...); None: its defaults.
        noise_options: fields of ``synth.noise.ErrorModelConfig`` for ``noise_model: handmade``
            (e.g. ``truncation_prob``); None: its calibrated defaults. Training batches only.
        device: torch device of the network: ``cpu``, ``cuda`` or ``auto`` (CUDA when
            available); batches are always generated on the CPU by the data workers.
        poses_file: an ``.npz`` with the pose pools ``train`` and ``val`` (N, 17, 3 world
            metres), written by ``rumpl train --export-poses``; when set, the CMU data is not
            read (for machines without it, e.g. a rented GPU).
        max_minutes: wall-clock budget of this invocation; when it runs out the run
            validates, checkpoints and stops (resume continues the same schedule). None: no limit.
        tri_loss_weight: loss weight of joints with a triangulated start (others: 1). Their
            corrections are ten times smaller (``correction_scale_tri``), so with weight 1
            their gradient is drowned by the single-view joints'.
        init_from: a training checkpoint whose weights start a new run (step 0, fresh
            optimiser), mapped onto this run's model config with
            ``model.network.upgrade_state_dict`` (e.g. adding ``split_head``); ignored on resume.
    """

    model: Any = "default"
    steps: int = 20000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_steps: int = 500
    grad_clip: float = 1.0
    views: tuple[int, int] = (1, 5)
    view_weights: tuple[float, ...] | None = (0.5, 2.0, 1.5, 1.0, 1.0)
    eval_every: int = 500
    val_samples: int = 1024
    val_views: tuple[int, ...] = (2, 3, 5)
    seed: int = 0
    threads: int = 2
    target_fps: float = 30.0
    augment: bool = True
    augment_options: dict[str, Any] | None = None
    data_root: str | None = None
    cache_dir: str | None = ".cache/motion"
    data_workers: int = 1
    noise_model: str = "handmade"
    noise_bank: str | None = None
    noise_bank_options: dict[str, Any] | None = None
    noise_options: dict[str, Any] | None = None
    device: str = "cpu"
    poses_file: str | None = None
    max_minutes: float | None = None
    tri_loss_weight: float = 1.0
    init_from: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def from_dict(values: dict[str, Any]) -> TrainConfig:
        """A config from plain values (YAML, a checkpoint's ``train_config``): lists become tuples."""
        data = dict(values)
        for key in ("views", "view_weights", "val_views"):
            if data.get(key) is not None:
                data[key] = tuple(data[key])
        return TrainConfig(**data)

    def lifter_config(self) -> LifterConfig:
        if isinstance(self.model, str):
            return preset(self.model)
        return LifterConfig.from_dict(dict(self.model))


def load_train_config(path: str | Path, **overrides: Any) -> TrainConfig:
    """Read a training YAML; unknown keys are an error naming the file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read training config: {exc}") from None
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{path}: unknown training config keys {unknown}; known: {sorted(known)}")
    data.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig.from_dict(data)


def batch_to_inputs(batch: Any) -> LifterInputs:
    """Synthetic ``Batch`` -> network inputs, through the runtime's own ray arrays and ``build_inputs``."""
    from rumpl_ros.evaluation.synthetic import batch_to_arrays  # deferred: evaluation imports the runtime

    return preprocessing.select().build_inputs(*batch_to_arrays(batch))


@dataclass(frozen=True)
class SampledFit:
    """Settings every fit of one part of a trained lifter on a fixed set of synthetic persons shares
    (``rumpl train-prior``, ``train-one-view``, ``train-uncertainty``; each subclass sets its defaults).

    Attributes:
        width: hidden width of the fitted part's MLP.
        samples: synthetic persons drawn (once) for the fit.
        views: view counts drawn, one count per chunk of ``chunk`` persons.
        view_weights: sampling weights of ``views``.
        steps: optimiser steps (AdamW, cosine decay).
        batch_size: persons per step.
        lr: peak learning rate.
        weight_decay: AdamW weight decay.
        seed: seed of the samples and of the fit.
        threads: torch threads.
        chunk: persons per generated batch.
    """

    #: Fewest views a drawn person may have.
    MIN_VIEWS: ClassVar[int] = 1

    width: int = 64
    samples: int = 200_000
    views: tuple[int, ...] = (1, 2, 3, 4, 5)
    view_weights: tuple[float, ...] = (0.5, 2.0, 1.5, 1.0, 1.0)
    steps: int = 4000
    batch_size: int = 1024
    lr: float = 2e-3
    weight_decay: float = 1e-4
    seed: int = 0
    threads: int = 2
    chunk: int = 1024

    def __post_init__(self) -> None:
        if len(self.views) != len(self.view_weights) or not self.views or min(self.views) < self.MIN_VIEWS:
            raise ValueError(f"views: one weight per view count, counts >= {self.MIN_VIEWS}"
                             + (" (one view triangulates nothing)" if self.MIN_VIEWS > 1 else ""))
        if min(self.width, self.samples, self.steps, self.batch_size, self.chunk) < 1:
            raise ValueError("width, samples, steps, batch_size and chunk must be positive")

    def fit(self, module: torch.nn.Module, n: int, batch_loss: Any, *, desc: str, progress: bool = True,
            shown: float = 1.0) -> list[float]:
        """``fit_on_samples`` with these settings' optimiser, steps, batch size and seed."""
        return fit_on_samples(module, n, batch_loss, steps=self.steps, batch_size=self.batch_size, lr=self.lr,
                              weight_decay=self.weight_decay, seed=self.seed, desc=desc, progress=progress,
                              shown=shown)


def fit_on_samples(
    module: torch.nn.Module,
    n: int,
    batch_loss: Any,
    *,
    steps: int,
    batch_size: int,
    lr: float,
    weight_decay: float,
    seed: int,
    desc: str,
    progress: bool = True,
    shown: float = 1.0,
) -> list[float]:
    """Fit ``module`` on a fixed set of ``n`` samples: AdamW, cosine decay from ``lr`` over ``steps``
    random batches of ``batch_size`` indices (seeded by ``seed``).

    ``batch_loss(indices)`` returns the batch's scalar loss; the progress bar shows the last 200
    steps' mean times ``shown``. Returns every step's loss.
    """
    from tqdm import tqdm

    opt = torch.optim.AdamW(module.parameters(), lr=lr, weight_decay=weight_decay)
    gen = torch.Generator().manual_seed(seed)
    losses: list[float] = []
    module.train()
    with tqdm(range(steps), desc=desc, unit="step", disable=not progress) as bar:
        for step in bar:
            for group in opt.param_groups:
                group["lr"] = lr * 0.5 * (1.0 + np.cos(np.pi * step / steps))
            loss = batch_loss(torch.randint(0, n, (min(batch_size, n),), generator=gen))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            if step % 100 == 0:
                bar.set_postfix(loss=f"{np.mean(losses[-200:]) * shown:.3f}")
    module.eval()
    return losses


def sample_chunks(
    gen: Any,
    rng: np.random.Generator,
    samples: int,
    chunk: int,
    views: Sequence[int],
    view_weights: Sequence[float],
    *,
    desc: str,
    progress: bool = True,
) -> Iterator[tuple[Any, LifterInputs]]:
    """``ceil(samples / chunk)`` batches of ``chunk`` persons from ``gen`` and their network inputs.

    Each batch has one view count drawn from ``views`` by ``view_weights`` (then the batch from
    the same ``rng``), as the refiner and uncertainty fits draw their fixed fitting sets.
    """
    from tqdm import tqdm

    p = np.asarray(view_weights, dtype=np.float64)
    for _ in tqdm(range(-(-samples // chunk)), desc=desc, unit="chunk", disable=not progress):
        v = int(rng.choice(views, p=p / p.sum()))
        batch = gen.sample(rng, chunk, num_views=v)
        yield batch, batch_to_inputs(batch)


def to_tensors(inp: LifterInputs, device: torch.device | str = "cpu") -> tuple[torch.Tensor, ...]:
    arrays = (inp.ray_features, inp.confidence, inp.token_mask, inp.init_joints, inp.init_state)
    return tuple(torch.from_numpy(a).to(device, non_blocking=True) for a in arrays)


def resolve_device(name: str) -> torch.device:
    """``cpu`` / ``cuda`` / ``auto`` -> a torch device; asking for CUDA without one is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: CUDA is not available here (use 'cpu' or 'auto')")
    if name != "cpu" and not name.startswith("cuda"):
        raise ValueError(f"device: expected 'cpu', 'cuda' or 'auto', got {name!r}")
    return torch.device(name)


def predict_world(model: torch.nn.Module, inp: LifterInputs) -> np.ndarray:
    """Run the network and undo recentring: (B, J, 3) world metres, NaN where unobserved."""
    device = next(model.parameters()).device
    with torch.inference_mode():
        out = model(*to_tensors(inp, device))[..., :3].double().cpu().numpy()  # (joints; a covariance follows)
    world = out * POSITION_SCALE_M + inp.centre_world[:, None, :]
    return np.where(inp.observed[..., None], world, np.nan)


def _loss(
    pred: torch.Tensor, inp: LifterInputs, joints_world: np.ndarray, tri_weight: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """(weighted loss to optimise, plain mean joint error), both in metres."""
    target = (joints_world - inp.centre_world[:, None, :]) / POSITION_SCALE_M
    tgt = torch.from_numpy(target.astype(np.float32)).to(pred.device)
    observed = inp.observed.astype(np.float32)
    w = torch.from_numpy(observed).to(pred.device)
    err = torch.linalg.vector_norm(pred - tgt, dim=-1) * POSITION_SCALE_M
    plain = (err * w).sum() / w.sum().clamp_min(1.0)
    if tri_weight == 1.0:
        return plain, plain
    weights = observed * (1.0 + (tri_weight - 1.0) * inp.init_state[..., 0])
    wt = torch.from_numpy(weights.astype(np.float32)).to(pred.device)
    return (err * wt).sum() / wt.sum().clamp_min(1.0), plain


def _lr_at(step: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


def evaluate_sets(model: torch.nn.Module, sets: dict[int, Any]) -> dict[str, float]:
    """Lifter vs robust triangulation on fixed batches (MPJPE mm, all joints and KP*).

    The lifter is scored on every observed joint; ``*_on_tri`` scores both methods
    on exactly the joints the triangulation returns.
    """
    model.eval()
    out: dict[str, float] = {}
    for v, batch in sets.items():
        inp = batch_to_inputs(batch)
        pred = predict_world(model, inp)
        gt = batch.joints_world
        tri_ok = np.all(np.isfinite(inp.triangulated_world), axis=-1)
        out[f"v{v}_lifter_mpjpe"] = mpjpe_mm(pred, gt)
        out[f"v{v}_lifter_kpstar"] = mpjpe_mm(pred, gt, None, KPSTAR_INDICES)
        out[f"v{v}_lifter_kpstar_on_tri"] = mpjpe_mm(pred, gt, tri_ok, KPSTAR_INDICES)
        out[f"v{v}_tri_kpstar"] = mpjpe_mm(inp.triangulated_world, gt, tri_ok, KPSTAR_INDICES)
        out[f"v{v}_tri_coverage"] = float(tri_ok.mean() * 100)
    model.train()
    return out


def validation_sets(val_gen: Any, cfg: TrainConfig) -> dict[int, Any]:
    """The validation batches of ``cfg`` (``val_samples`` persons per view count of ``val_views``),
    the same seeded ones for every run and model: view count -> batch of ``val_gen``."""
    return {v: val_gen.sample(np.random.default_rng(10_000 + v), cfg.val_samples, num_views=v) for v in cfg.val_views}


def _plot_curve(history: list[dict[str, float]], path: Path) -> None:
    import matplotlib  # deferred: only needed when plotting

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not history:
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    steps = [h["step"] for h in history]
    axes[0].plot(steps, [h["train_loss_mm"] for h in history], label="train loss (MPJPE)")
    axes[0].set_xlabel("step")
    axes[0].set_ylabel("mm")
    axes[0].set_yscale("log")
    axes[0].legend()
    keys = sorted(k for k in history[-1] if k.endswith("_lifter_kpstar_on_tri"))
    for k in keys:
        v = k.split("_")[0]
        line = axes[1].plot(steps, [h.get(f"{v}_lifter_kpstar", np.nan) for h in history],
                            label=f"lifter {v}, every observed joint")[0]
        axes[1].plot(steps, [h.get(k, np.nan) for h in history], "-.", color=line.get_color(),
                     label=f"lifter {v}, triangulated joints")
        axes[1].plot(steps, [h.get(f"{v}_tri_kpstar", np.nan) for h in history], "--", color=line.get_color(),
                     label=f"triangulation {v}")
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("validation MPJPE KP* (mm)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _make_data(cfg: TrainConfig):
    """Pose pools (train / val subjects) and the synthetic batch generator class."""
    from rumpl_ros.synth import augment as aug_mod
    from rumpl_ros.synth import dataset

    train_poses, val_poses = pose_pools(cfg)
    augment = None
    if cfg.augment:
        options = dict(cfg.augment_options or {})
        if "bone_overrides" in options:  # YAML lists -> the tuples AugmentConfig expects
            options["bone_overrides"] = tuple(tuple(x) for x in options["bone_overrides"])
        for key in ("body_scale_range", "yaw_range_deg"):
            if key in options:
                options[key] = tuple(options[key])
        acfg = aug_mod.AugmentConfig(**options)

        def augment(poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
            return aug_mod.augment_poses(poses, rng, acfg)

    noise = None
    if cfg.noise_model == "bank":
        from rumpl_ros.synth.error_bank import BankErrorModel, BankSamplerConfig, default_bank_path

        options = BankSamplerConfig(**(cfg.noise_bank_options or {}))
        noise = BankErrorModel(cfg.noise_bank or default_bank_path(), options)
    elif cfg.noise_model != "handmade":
        raise ValueError(f"noise_model: expected 'handmade' or 'bank', got {cfg.noise_model!r}")
    elif cfg.noise_options:
        from rumpl_ros.synth.noise import ErrorModelConfig

        noise = ErrorModelConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.noise_options.items()})
    train_gen = dataset.SyntheticBatchGenerator(train_poses, noise_cfg=noise, augment=augment)
    val_gen = dataset.SyntheticBatchGenerator(val_poses)
    return train_gen, val_gen, len(train_poses), len(val_poses)


def with_noise_options(cfg: TrainConfig, **options: Any) -> TrainConfig:
    """``cfg`` with ``options`` (fields of ``synth.noise.ErrorModelConfig``) added to its hand-made 2D errors."""
    if cfg.noise_model != "handmade":
        raise ValueError(f"noise options need noise_model: handmade, got {cfg.noise_model!r}")
    return dataclasses.replace(cfg, noise_options={**(cfg.noise_options or {}), **options})


def pose_pools(cfg: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) COCO-17 world poses (N, 17, 3) metres: from ``cfg.poses_file`` or the CMU split."""
    if cfg.poses_file:
        try:
            with np.load(cfg.poses_file) as data:
                train, val = data["train"], data["val"]
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"poses_file {cfg.poses_file}: cannot read the 'train' and 'val' pools: {exc}") from None
        for name, pool in (("train", train), ("val", val)):
            if pool.ndim != 3 or pool.shape[1:] != (17, 3) or not len(pool):
                raise ValueError(f"poses_file {cfg.poses_file}: '{name}' must be (N, 17, 3), got {pool.shape}")
        return train, val
    from rumpl_ros.synth import motion

    root = Path(cfg.data_root) if cfg.data_root else None
    motions = motion.load_cmu_corpus(root, target_fps=cfg.target_fps, cache_dir=cfg.cache_dir)
    split = motion.split_subjects()
    train_subjects, val_subjects = set(split.train), set(split.val)
    train_poses = np.concatenate([m.joints_world_m for m in motions if m.subject in train_subjects])
    val_poses = np.concatenate([m.joints_world_m for m in motions if m.subject in val_subjects])
    return train_poses, val_poses


def export_pose_pools(cfg: TrainConfig, path: str | Path) -> tuple[int, int]:
    """Write the pose pools of ``cfg`` (training and validation subjects only) to ``path`` (.npz, float32).

    Always read from the motion data (``cfg.poses_file`` is ignored: it is what this writes).
    """
    train, val = pose_pools(dataclasses.replace(cfg, poses_file=None))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, train=train.astype(np.float32), val=val.astype(np.float32))
    return len(train), len(val)


def _sample_views(rng: np.random.Generator, cfg: TrainConfig) -> int:
    lo, hi = cfg.views
    counts = np.arange(lo, hi + 1)
    if cfg.view_weights is None or len(cfg.view_weights) != len(counts):
        return int(rng.choice(counts))
    p = np.asarray(cfg.view_weights, dtype=np.float64)
    return int(rng.choice(counts, p=p / p.sum()))


def train(cfg: TrainConfig, out_dir: str | Path, *, resume: bool = True, progress: bool = True) -> Path:
    """Train (or resume) into ``out_dir``; returns the best checkpoint path.

    Files: ``last.pt`` (resume point), ``best.pt`` (best validation KP* MPJPE at
    2 views), ``history.json``, ``learning_curve.png``, ``train_config.yaml``.
    """
    return Trainer(cfg, out_dir, resume=resume).run(progress=progress)


class Trainer:
    """State of one training run: model, optimiser, step, history; checkpoints and resume."""

    def __init__(self, cfg: TrainConfig, out_dir: str | Path, *, resume: bool = True) -> None:
        self.cfg = cfg
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.device = resolve_device(cfg.device)
        self.model_cfg = cfg.lifter_config()
        self.model = RumplLifter(self.model_cfg).to(self.device)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.step, self.history, self.best = 0, [], float("inf")
        self.rng = np.random.default_rng(cfg.seed)
        last = self.out / "last.pt"
        if resume and last.exists():
            ckpt = torch.load(last, map_location="cpu", weights_only=False)
            self.model.load_state_dict(ckpt["model"])
            self.opt.load_state_dict(ckpt["optimizer"])
            self.step, self.history, self.best = ckpt["step"], ckpt["history"], ckpt["best"]
            self.rng.bit_generator.state = ckpt["rng"]
            log.info("resumed from %s at step %d", last, self.step)
        elif cfg.init_from:
            self._init_weights(Path(cfg.init_from))
        (self.out / "train_config.yaml").write_text(yaml.safe_dump(_plain(dataclasses.asdict(cfg)), sort_keys=False))

    def _init_weights(self, path: Path) -> None:
        try:
            ckpt = torch.load(path, map_location="cpu", weights_only=False)
            source = LifterConfig.from_dict(ckpt["model_config"])
            state = upgrade_state_dict(ckpt["model"], source, self.model_cfg)
            self.model.load_state_dict(state)
        except (OSError, RuntimeError, KeyError, ValueError, EOFError) as exc:
            raise ValueError(f"init_from {path}: cannot start from this checkpoint: {exc}") from None
        log.info("weights from %s (step %s)", path, ckpt.get("step"))

    def run(self, *, progress: bool = True) -> Path:
        from tqdm import tqdm

        cfg = self.cfg
        train_gen, val_gen, n_train, n_val = _make_data(cfg)
        log.info("pose pools: %d train, %d validation frames", n_train, n_val)
        val_sets = validation_sets(val_gen, cfg)
        self.model.train()
        batches = _batch_stream(train_gen, cfg, self.rng, self.step)
        running: list[float] = []
        t0 = time.perf_counter()
        with tqdm(total=cfg.steps, initial=self.step, disable=not progress, desc="train", unit="step") as bar:
            try:
                while self.step < cfg.steps:
                    running.append(self._train_step(*next(batches)))
                    bar.update(1)
                    bar.set_postfix(loss_mm=f"{np.mean(running[-50:]):.1f}")
                    out_of_time = cfg.max_minutes is not None and time.perf_counter() - t0 > 60.0 * cfg.max_minutes
                    if self.step % cfg.eval_every == 0 or self.step == cfg.steps or out_of_time:
                        self._validate(val_sets, float(np.mean(running)), time.perf_counter() - t0)
                        running = []
                    if out_of_time:
                        log.info("max_minutes=%g reached at step %d of %d: checkpointed, stopping (resume continues)",
                                 cfg.max_minutes, self.step, cfg.steps)
                        break
            finally:
                batches.close()
        return self.out / "best.pt"

    def _train_step(self, joints_world: np.ndarray, inp: LifterInputs) -> float:
        """One optimiser step; returns the loss in millimetres."""
        for group in self.opt.param_groups:
            group["lr"] = _lr_at(self.step, self.cfg)
        pred = self.model(*to_tensors(inp, self.device))[..., :3]
        loss, plain = _loss(pred, inp, joints_world, self.cfg.tri_loss_weight)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        self.opt.step()
        self.step += 1
        return float(plain.detach()) * 1000.0

    def _validate(self, val_sets: dict[int, Any], train_loss_mm: float, elapsed_s: float) -> None:
        metrics = evaluate_sets(self.model, val_sets)
        self.history.append({"step": self.step, "train_loss_mm": train_loss_mm, "elapsed_s": elapsed_s,
                             "lr": _lr_at(self.step, self.cfg), **metrics})
        score = metrics.get("v2_lifter_kpstar", float("inf"))
        state = {"model": _on_cpu(self.model.state_dict()), "optimizer": _on_cpu(self.opt.state_dict()),
                 "step": self.step,
                 "history": self.history, "best": min(self.best, score), "rng": self.rng.bit_generator.state,
                 "model_config": self.model_cfg.to_dict(), "train_config": _plain(dataclasses.asdict(self.cfg))}
        if score < self.best:
            self.best = score
            torch.save(state, self.out / "best.pt")
        torch.save(state, self.out / "last.pt")
        (self.out / "history.json").write_text(json.dumps(self.history, indent=1))
        _plot_curve(self.history, self.out / "learning_curve.png")
        summary = " ".join(f"{k}={metrics[k]:.1f}" for k in sorted(metrics) if "kpstar" in k)
        log.info("step %d: %s", self.step, summary)


def _produce(queue: Any, train_gen: Any, cfg: TrainConfig, seed: int) -> None:
    """Worker process: endless (joints_world, LifterInputs) pairs."""
    rng = np.random.default_rng(seed)
    while True:
        batch = train_gen.sample(rng, cfg.batch_size, num_views=_sample_views(rng, cfg))
        queue.put((batch.joints_world, batch_to_inputs(batch)))


def _batch_stream(train_gen: Any, cfg: TrainConfig, rng: np.random.Generator, step: int):
    """Training batches, from background worker processes when ``cfg.data_workers`` > 0.

    Workers are seeded from the seed and the start step, so a resumed run draws
    fresh batches (not a replay of the first ones).
    """
    if cfg.data_workers <= 0:
        while True:
            batch = train_gen.sample(rng, cfg.batch_size, num_views=_sample_views(rng, cfg))
            yield batch.joints_world, batch_to_inputs(batch)
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    queue = ctx.Queue(maxsize=4)
    workers = [ctx.Process(target=_produce, args=(queue, train_gen, cfg, cfg.seed * 1_000_003 + step * 10 + i),
                           daemon=True) for i in range(cfg.data_workers)]
    for w in workers:
        w.start()
    try:
        while True:
            yield queue.get()
    finally:
        for w in workers:
            w.terminate()


def _on_cpu(obj: Any) -> Any:
    """A state dict with every tensor on the CPU (checkpoints load anywhere)."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: _on_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_on_cpu(v) for v in obj)
    return obj


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj
