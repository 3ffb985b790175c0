#!/usr/bin/env python3
"""Pose-prior probe: what a single-frame pose prior can add to 2-view triangulation, and what
each training-pose augmentation buys.

A residual MLP (the probe) reads a person's recentred robust triangulation (joints the
triangulation does not return are zeroed and flagged) plus the per-joint confidence sums, and
predicts a correction of the triangulated joints. It is trained on synthetic samples of the
CMU *training* subjects (the same scene sampler and calibrated 2D error model as the lifter's
training) and scored on the held-out *test* subjects, on the triangulated KP* joints, against the
triangulation itself. Persons with fewer than 12 triangulated joints are left out.

Why a probe and not the lifter: one lifter training run takes about an hour of these 2 CPU
cores, the probe a few minutes, so every augmentation can be switched off in turn with the same
seeds. The probe measures how much the training poses teach about plausible bodies, which is what
the augmentations are for.

    python scripts/pose_prior_probe.py [--views 2] [--batches 200] [--steps 8000] \
        [--variants all,none,no_mix,no_bone,no_limb,no_size,no_mirror] [--out runs/pose_prior_probe]

Writes ``results.json``, ``results.md`` and ``probe.png`` to ``--out``. Units: millimetres.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from rumpl_ros.model.features import POSITION_SCALE_M
from rumpl_ros.skeleton import KPSTAR_INDICES
from rumpl_ros.synth import augment as aug
from rumpl_ros.synth import motion
from rumpl_ros.synth.dataset import SyntheticBatchGenerator
from rumpl_ros.training.train import batch_to_inputs, load_train_config, pose_pools

#: Variants: name -> AugmentConfig overrides (None: no augmentation at all).
VARIANTS: dict[str, dict[str, float] | None] = {
    "all": {},
    "none": None,
    "no_mix": {"p_mix": 0.0},
    "no_bone": {"p_bone_scale": 0.0},
    "no_limb": {"p_limb_angle": 0.0},
    "no_size": {"p_body_scale": 0.0},
    "no_mirror": {"p_mirror": 0.0},
}
_MIN_TRIANGULATED = 12
_J = 17


def _samples(gen: SyntheticBatchGenerator, seed: int, batches: int, views: int) -> tuple[np.ndarray, np.ndarray]:
    """(features (N, 85), targets (N, 17, 3)) in network units (recentred, / POSITION_SCALE_M)."""
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for _ in range(batches):
        batch = gen.sample(rng, 1024, num_views=views)
        inp = batch_to_inputs(batch)
        keep = inp.init_state[..., 0].sum(axis=1) >= _MIN_TRIANGULATED
        flag = inp.init_state[keep][..., 0]
        tri = inp.init_joints[keep] * flag[..., None]
        conf = inp.confidence[keep].sum(axis=1)
        gt = (batch.joints_world[keep] - inp.centre_world[keep][:, None]) / POSITION_SCALE_M
        xs.append(np.concatenate([tri.reshape(len(tri), -1), conf, flag], axis=1))
        ys.append(gt)
    return np.concatenate(xs).astype(np.float32), np.concatenate(ys).astype(np.float32)


class Probe(torch.nn.Module):
    """Residual MLP: triangulated joints + correction in 5 cm units (as the lifter's head)."""

    def __init__(self, width: int = 1024) -> None:
        super().__init__()
        self.net = torch.nn.Sequential(
            torch.nn.Linear(5 * _J, width), torch.nn.GELU(), torch.nn.Linear(width, width), torch.nn.GELU(),
            torch.nn.Linear(width, 3 * _J),
        )
        torch.nn.init.zeros_(self.net[-1].weight)
        torch.nn.init.zeros_(self.net[-1].bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, : 3 * _J].reshape(-1, _J, 3) + 0.0125 * self.net(x).reshape(-1, _J, 3)


def _kpstar_mm(pred: torch.Tensor, target: torch.Tensor, x: torch.Tensor) -> float:
    err = torch.linalg.vector_norm(pred - target, dim=-1) * POSITION_SCALE_M * 1000.0
    flag = x[:, 4 * _J:][:, KPSTAR_INDICES]
    return float((err[:, KPSTAR_INDICES] * flag).sum() / flag.sum())


def train_probe(x: torch.Tensor, y: torch.Tensor, steps: int, seed: int) -> Probe:
    torch.manual_seed(seed)
    probe = Probe()
    opt = torch.optim.AdamW(probe.parameters(), lr=1e-3, weight_decay=1e-4)
    gen = torch.Generator().manual_seed(seed)
    for step in range(steps):
        for group in opt.param_groups:
            group["lr"] = 1e-3 * 0.5 * (1 + np.cos(np.pi * step / steps))
        idx = torch.randint(0, len(x), (512,), generator=gen)
        flag = x[idx, 4 * _J:]
        loss = (torch.linalg.vector_norm(probe(x[idx]) - y[idx], dim=-1) * flag).sum() / flag.sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return probe.eval()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--views", type=int, default=2, help="cameras per sample")
    ap.add_argument("--batches", type=int, default=200, help="training batches of 1,024 samples per variant")
    ap.add_argument("--test-batches", type=int, default=8, help="test batches of 1,024 samples")
    ap.add_argument("--steps", type=int, default=8000, help="probe optimiser steps (batch 512)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, from {list(VARIANTS)}")
    ap.add_argument("--config", default="config/train_default.yaml", help="training config (pose pools, data root)")
    ap.add_argument("--out", default="runs/pose_prior_probe", help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from tqdm import tqdm

    torch.set_num_threads(1)
    cfg = load_train_config(args.config)
    train_poses, _ = pose_pools(cfg)
    motions = motion.load_cmu_corpus(Path(cfg.data_root) if cfg.data_root else None,
                                     target_fps=cfg.target_fps, cache_dir=cfg.cache_dir)
    test_subjects = set(motion.split_subjects().test)
    test_poses = np.concatenate([m.joints_world_m for m in motions if m.subject in test_subjects])
    test_gen = SyntheticBatchGenerator(test_poses)
    xt, yt = (torch.from_numpy(a) for a in _samples(test_gen, 99, args.test_batches, args.views))
    tri_mm = _kpstar_mm(xt[:, : 3 * _J].reshape(-1, _J, 3), yt, xt)
    results: dict[str, dict[str, float]] = {}
    names = [n.strip() for n in args.variants.split(",") if n.strip()]
    for name in tqdm(names, desc="variants"):
        if name not in VARIANTS:
            raise SystemExit(f"unknown variant {name!r}; known: {list(VARIANTS)}")
        overrides = VARIANTS[name]
        augment = None
        if overrides is not None:
            acfg = dataclasses.replace(aug.AugmentConfig(), **overrides)

            def augment(poses: np.ndarray, rng: np.random.Generator, acfg: aug.AugmentConfig = acfg) -> np.ndarray:
                return aug.augment_poses(poses, rng, acfg)

        t0 = time.perf_counter()
        gen = SyntheticBatchGenerator(train_poses, augment=augment)
        x, y = (torch.from_numpy(a) for a in _samples(gen, args.seed + 1, args.batches, args.views))
        probe = train_probe(x, y, args.steps, args.seed)
        with torch.no_grad():
            test_mm = _kpstar_mm(probe(xt), yt, xt)
            train_mm = _kpstar_mm(probe(x[:20000]), y[:20000], x[:20000])
            train_tri = _kpstar_mm(x[:20000, : 3 * _J].reshape(-1, _J, 3), y[:20000], x[:20000])
        results[name] = {"test_probe_mm": test_mm, "test_tri_mm": tri_mm, "ratio": test_mm / tri_mm,
                         "train_probe_mm": train_mm, "train_tri_mm": train_tri, "samples": len(x),
                         "seconds": time.perf_counter() - t0}
        tqdm.write(f"{name}: test {test_mm:.2f} mm vs triangulation {tri_mm:.2f} ({test_mm / tri_mm:.3f}x)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"views": args.views, "batches": args.batches, "steps": args.steps, "test_persons": len(xt)}
    (out / "results.json").write_text(json.dumps({"meta": meta, "results": results}, indent=1))
    lines = [f"Pose-prior probe, {args.views} views, test subjects ({len(xt)} persons), triangulated KP* joints (mm)",
             "", "| variant | probe | triangulation | ratio | train probe | train triangulation |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {n} | {r['test_probe_mm']:.2f} | {r['test_tri_mm']:.2f} | {r['ratio']:.3f} | "
              f"{r['train_probe_mm']:.2f} | {r['train_tri_mm']:.2f} |" for n, r in results.items()]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(list(results), [r["test_probe_mm"] for r in results.values()], color="tab:blue", label="probe")
    ax.axhline(tri_mm, color="k", ls="--", label="triangulation")
    ax.set_ylim(min(r["test_probe_mm"] for r in results.values()) - 2, tri_mm + 1)
    ax.set_ylabel("test MPJPE KP* (mm)")
    ax.set_title(f"Pose-prior probe by augmentation ({args.views} views)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "probe.png", dpi=100)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
