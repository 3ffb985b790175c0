"""Evaluation on held-out synthetic data: lifter vs robust triangulation, same inputs.

Uses the *test* subjects of the motion split only, seeded rigs and 2D errors,
and scores both methods on exactly the same synthetic detections.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rumpl_ros.model import preprocessing
from rumpl_ros.model.runtime import Lifter, RayArrays

from .calibration import calibration_summary, format_calibration, plot_reliability
from .metrics import summarize

__all__ = [
    "batch_to_arrays",
    "evaluate_batch",
    "evaluate_synthetic",
    "format_calibration_table",
    "format_table",
    "plot_calibration",
    "plot_results",
]


def batch_to_arrays(batch: Any) -> RayArrays:
    """A synthetic ``Batch`` as the runtime's padded ray arrays."""
    return RayArrays(
        np.asarray(batch.ray_dirs, dtype=np.float64),
        np.asarray(batch.cam_centres, dtype=np.float64),
        np.asarray(batch.confidence, dtype=np.float64),
        np.asarray(batch.joint_mask, dtype=bool) & np.asarray(batch.view_mask, dtype=bool)[..., None],
        np.asarray(batch.points_norm, dtype=np.float64),
        np.asarray(batch.projections, dtype=np.float64),
        np.asarray(batch.focal_px, dtype=np.float64),
    )


def evaluate_batch(lifter: Lifter, batch: Any, chunk: int = 512) -> dict[str, dict[str, Any]]:
    """Metrics of the lifter and of the robust triangulation on one batch.

    ``lifter``: every joint the lifter reports valid; ``lifter_on_tri``: the lifter on
    exactly the joints the triangulation returns; ``triangulation``: those joints;
    ``lifter_one_view``: the lifter on the joints exactly one view sees (NaN where none).
    With a model that predicts each joint's covariance (``Lifter.has_uncertainty``),
    ``calibration`` (``evaluation.calibration.calibration_summary``) says how often the
    lifter's error falls inside its predicted 1- and 2-sigma regions, on every joint it returns.
    """
    arrays = batch_to_arrays(batch)
    build_inputs = preprocessing.select().build_inputs
    preds, tris, covs = [], [], []
    for s in range(0, arrays.ray_dirs.shape[0], chunk):
        part = RayArrays(*(a[s : s + chunk] for a in arrays))
        inp = build_inputs(*part)
        joints, cov = lifter.network_outputs(inp)  # (the batch's own axes, as the ground truth)
        preds.append(joints)
        covs.append(cov)
        tris.append(inp.triangulated_world)
    pred, tri = np.concatenate(preds), np.concatenate(tris)
    gt = np.asarray(batch.joints_world, dtype=np.float64)
    tri_ok = np.all(np.isfinite(tri), axis=-1)
    out: dict[str, dict[str, Any]] = {
        "lifter": summarize(pred, gt),
        "lifter_on_tri": summarize(pred, gt, tri_ok),
        "triangulation": summarize(tri, gt, tri_ok),
        "lifter_one_view": summarize(pred, gt, arrays.joint_mask.sum(axis=1) == 1),
    }
    if covs and all(c is not None for c in covs):
        out["calibration"] = calibration_summary(pred, gt, np.concatenate(covs))
    return out


def evaluate_synthetic(
    lifter: Lifter,
    poses_world: np.ndarray,
    *,
    views: Sequence[int] = (1, 2, 3, 4, 5),
    samples: int = 2000,
    seed: int = 0,
    noise_cfg: Any = None,
) -> dict[int, dict[str, dict[str, float]]]:
    """Seeded evaluation for each view count on the given (test-subject) poses.

    ``noise_cfg``: the 2D error model (``None``: the hand-made default; or a
    ``synth.error_bank.BankErrorModel``), as ``SyntheticBatchGenerator`` takes it.
    """
    from rumpl_ros.synth.dataset import SyntheticBatchGenerator

    gen = SyntheticBatchGenerator(np.asarray(poses_world), noise_cfg=noise_cfg)
    results = {}
    for v in views:
        batch = gen.sample(np.random.default_rng(seed * 1000 + v), samples, num_views=v)
        results[int(v)] = evaluate_batch(lifter, batch)
    return results


def format_table(results: dict[int, dict[str, dict[str, float]]]) -> str:
    """Markdown table: MPJPE / PA-MPJPE / PCK100, all joints and KP*, lifter vs triangulation."""
    head = ("| views | method | MPJPE | MPJPE KP* | PA-MPJPE | PCK@50 | PCK@100 | PCK@150 | PCK@150 of all joints"
            " | coverage % |\n|---|---|---|---|---|---|---|---|---|---|")
    rows = [head]
    for v, res in sorted(results.items()):
        for name in ("lifter", "lifter_on_tri", "triangulation", "lifter_one_view"):
            if name not in res:
                continue
            m = res[name]
            rows.append(f"| {v} | {name} | {m['mpjpe_mm']:.1f} | {m['mpjpe_kpstar_mm']:.1f} | {m['pa_mpjpe_mm']:.1f}"
                        f" | {m['pck50']:.1f} | {m['pck100']:.1f} | {m['pck150']:.1f} | {m['pck150_all']:.1f}"
                        f" | {m['coverage']:.1f} |")
    return "\n".join(rows)


def format_calibration_table(results: dict[int, dict[str, dict[str, Any]]]) -> str:
    """Markdown table of the lifter's calibration per view count; '' when the model predicts no covariance."""
    by_views = {v: res["calibration"] for v, res in sorted(results.items()) if res.get("calibration")}
    return format_calibration(by_views) if by_views else ""


def plot_calibration(results: dict[int, dict[str, dict[str, Any]]], path: str) -> bool:
    """Reliability plot of the lifter's covariance per view count (PNG); False (nothing written) without one."""
    by_views = {f"{v} views": res["calibration"] for v, res in sorted(results.items())
                if res.get("calibration") and res["calibration"]["count"]}
    if not by_views:
        return False
    plot_reliability(by_views, path, title="held-out synthetic test subjects: predicted covariance")
    return True


def plot_results(results: dict[int, dict[str, dict[str, float]]], path: str) -> None:
    """Bar-free line plot of MPJPE KP* against the number of views, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vs = sorted(results)
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, style in (("lifter", "o-"), ("lifter_on_tri", "s--"), ("triangulation", "^:")):
        ax.plot(vs, [results[v][name]["mpjpe_kpstar_mm"] for v in vs], style, label=name)
    ax.set_xlabel("views")
    ax.set_ylabel("MPJPE KP* (mm)")
    ax.set_title("held-out synthetic test subjects")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
