"""How close can a single-frame lifter get to zero error on the synthetic test data?

An oracle knows the person's exact 3D shape and orientation (the ground truth) and
only has to place it: it finds the one translation that best explains the observed
rays (confidence-weighted least squares on the metric distance of each joint to its
rays, Huber-reweighted so that gross outliers count little). Whatever error it keeps
is the part of the error that no knowledge of poses can remove: the per-view shift of
a whole 2D skeleton moves every joint of a view together, and with few views the
frame's rays cannot tell it from a move of the person.

Scored beside the robust triangulation and the lifter on exactly the
``rumpl eval-model`` test batches (test subjects, same seeds), KP* on the joints the
triangulation returns, millimetres. ``--no-view-shift`` repeats it with the shift
switched off (detector errors only). ``--bone-oracle N`` adds, on the first N persons of
each batch, a weaker oracle that knows only the true bone lengths: it moves the body joints
(not the face) of the triangulation and of the lifter the least, in each joint's
triangulation information metric, that makes their bones the true lengths (slow: about
0.1 s per person).

    python scripts/known_shape_floor.py --model resource/models/rumpl_default.ts --out runs/floor
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from rumpl_ros.evaluation.metrics import mpjpe_mm, translation_shape_mm
from rumpl_ros.evaluation.synthetic import batch_to_arrays
from rumpl_ros.model.features import build_inputs
from rumpl_ros.skeleton import COCO17_BONES, KPSTAR_INDICES


def oracle_translation(batch, huber_m: float = 0.05, iterations: int = 10) -> np.ndarray:
    """Per sample, the translation (world metres) that best fits the true shape to the rays.

    Minimises ``sum w rho(|(I - d d^T)(X_j + t - c)|)`` over ``t`` with ``w`` the
    keypoint confidence and ``rho`` Huber at ``huber_m`` (iteratively reweighted).
    """
    d = np.asarray(batch.ray_dirs, dtype=np.float64)  # (B, V, J, 3)
    c = np.asarray(batch.cam_centres, dtype=np.float64)[:, :, None, :]  # (B, V, 1, 3)
    ok = np.asarray(batch.joint_mask, dtype=bool) & np.asarray(batch.view_mask, dtype=bool)[..., None]
    conf = np.where(ok, np.asarray(batch.confidence, dtype=np.float64), 0.0)
    x = np.asarray(batch.joints_world, dtype=np.float64)[:, None, :, :]  # (B, 1, J, 3)
    proj = np.eye(3) - d[..., :, None] * d[..., None, :]  # (B, V, J, 3, 3)
    t = np.zeros((d.shape[0], 3))
    robust = np.ones_like(conf)
    for _ in range(iterations):
        w = conf * robust
        a = np.einsum("bvj,bvjkl->bkl", w, proj) + 1e-9 * np.eye(3)
        b = np.einsum("bvj,bvjkl,bvjl->bk", w, proj, c - x)
        t = np.linalg.solve(a, b[..., None])[..., 0]
        resid = np.linalg.norm(np.einsum("bvjkl,bvjl->bvjk", proj, x + t[:, None, None, :] - c), axis=-1)
        robust = np.where(resid > huber_m, huber_m / np.maximum(resid, 1e-12), 1.0)
    return t


BODY_BONES = [b for b in COCO17_BONES if min(b) >= 5]


def fit_bone_lengths(points: np.ndarray, info: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """One person's body joints moved to the given bone lengths, as little as possible.

    ``points`` (17, 3) world metres (NaN where missing), ``info`` (17, 3, 3) each joint's
    triangulation information matrix, ``lengths`` metres per bone of ``BODY_BONES``.
    Soft constraints (1 cm of length weighs like 3 cm of movement along the best-seen axis).
    """
    from scipy.optimize import least_squares

    ok = np.all(np.isfinite(points), axis=-1)
    idx = [j for j in range(5, points.shape[0]) if ok[j]]
    bones = [(k, a, b) for k, (a, b) in enumerate(BODY_BONES) if ok[a] and ok[b]]
    if len(idx) < 2 or not bones:
        return points
    where = {j: n for n, j in enumerate(idx)}
    roots = [np.linalg.cholesky(info[j] + 1e-3 * np.eye(3)).T for j in idx]

    def residuals(z: np.ndarray) -> np.ndarray:
        x = z.reshape(-1, 3)
        move = [r @ (x[n] - points[j]) / 0.03 for n, (j, r) in enumerate(zip(idx, roots, strict=True))]
        bone = [(np.linalg.norm(x[where[a]] - x[where[b]]) - lengths[k]) / 0.01 for k, a, b in bones]
        return np.concatenate([*move, np.asarray(bone)])

    out = points.copy()
    out[idx] = least_squares(residuals, points[idx].ravel()).x.reshape(-1, 3)
    return out


def bone_oracle(batch, preds: dict[str, np.ndarray], count: int) -> dict[str, np.ndarray]:
    """``preds`` (name -> (B, 17, 3)) of the first ``count`` persons fitted to their true bone lengths."""
    d = np.asarray(batch.ray_dirs, dtype=np.float64)[:count]
    ok = (np.asarray(batch.joint_mask, dtype=bool) & np.asarray(batch.view_mask, dtype=bool)[..., None])[:count]
    conf = np.where(ok, np.asarray(batch.confidence, dtype=np.float64)[:count], 0.0)
    info = np.einsum("bvj,bvjkl->bjkl", conf, np.eye(3) - d[..., :, None] * d[..., None, :])
    gt = np.asarray(batch.joints_world, dtype=np.float64)[:count]
    lengths = np.stack([np.linalg.norm(gt[:, a] - gt[:, b], axis=-1) for a, b in BODY_BONES], axis=-1)
    return {name: np.stack([fit_bone_lengths(p[i], info[i], lengths[i]) for i in range(count)])
            for name, p in preds.items()}


def score(batch, lifter, bone_count: int = 0) -> dict[str, dict[str, float]]:
    """KP* MPJPE and its translation / shape split (mm) for triangulation, lifter and oracle."""
    inp = build_inputs(*batch_to_arrays(batch))
    tri = inp.triangulated_world
    gt = np.asarray(batch.joints_world, dtype=np.float64)
    tri_ok = np.all(np.isfinite(tri), axis=-1)
    preds = {"triangulation": tri, "oracle (known shape)": gt + oracle_translation(batch)[:, None, :]}
    if lifter is not None:
        preds["lifter"] = np.where(tri_ok[..., None], lifter.lift_inputs(inp), np.nan)
    if bone_count > 0:
        n = min(bone_count, gt.shape[0])
        base = {k: v for k, v in preds.items() if k in ("triangulation", "lifter")}
        fitted = bone_oracle(batch, base, n)
        # the comparison on the same persons: the first n, before and after the fit
        preds.update({f"{k}, first {n}": v[:n] for k, v in base.items()})
        preds.update({f"{k} + true bone lengths": v for k, v in fitted.items()})
    kp = list(KPSTAR_INDICES)
    out: dict[str, dict[str, float]] = {}
    for name, pred in preds.items():
        m, g = tri_ok[: pred.shape[0]], gt[: pred.shape[0]]
        trans, shape = translation_shape_mm(pred, g, m, kp)
        out[name] = {"kpstar_mm": mpjpe_mm(pred, g, m, kp), "translation_mm": trans, "shape_mm": shape}
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="resource/models/rumpl_default.ts", help="TorchScript lifter ('' to skip)")
    parser.add_argument("--views", default="2,3,5", help="comma-separated view counts")
    parser.add_argument("--samples", type=int, default=2000, help="persons per view count (eval-model: 2000)")
    parser.add_argument("--seed", type=int, default=0, help="seed (eval-model: 0)")
    parser.add_argument("--no-view-shift", action="store_true", help="switch the per-view shift off")
    parser.add_argument("--subjects", choices=("test", "val", "train"), default="test",
                        help="whose motion (the split of synth.motion.split_subjects; default test)")
    parser.add_argument("--bone-oracle", type=int, default=0, metavar="N",
                        help="also fit the first N persons of each batch to their true bone lengths (slow)")
    parser.add_argument("--out", default="runs/floor", help="output folder (floor.json)")
    args = parser.parse_args()

    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.synth import motion
    from rumpl_ros.synth.dataset import SyntheticBatchGenerator
    from rumpl_ros.synth.noise import ErrorModelConfig

    lifter = Lifter(args.model, threads=2) if args.model else None
    motions = motion.load_cmu_corpus(None, target_fps=30, cache_dir=".cache/motion")
    chosen = set(getattr(motion.split_subjects(), args.subjects))
    poses = np.concatenate([m.joints_world_m for m in motions if m.subject in chosen])
    cfg = ErrorModelConfig()
    if args.no_view_shift:
        cfg = dataclasses.replace(cfg, view_shift=0.0)
    gen = SyntheticBatchGenerator(poses, noise_cfg=cfg)
    results = {}
    print("| views | method | KP* | translation | shape | ratio to triangulation |\n|---|---|---|---|---|---|")
    for v in (int(s) for s in args.views.split(",")):
        batch = gen.sample(np.random.default_rng(args.seed * 1000 + v), args.samples, num_views=v)
        results[v] = score(batch, lifter, args.bone_oracle)
        for name, m in results[v].items():
            subset = ", first" in name or "+ true bone" in name  # the persons of the bone fit
            ref = results[v][f"triangulation, first {min(args.bone_oracle, args.samples)}" if subset
                             else "triangulation"]["kpstar_mm"]
            print(f"| {v} | {name} | {m['kpstar_mm']:.1f} | {m['translation_mm']:.1f} | {m['shape_mm']:.1f}"
                  f" | {m['kpstar_mm'] / ref:.3f} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "floor.json").write_text(json.dumps({"args": vars(args), "results": results}, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
