"""Accuracy of replayed (or recorded) skeletons against ground truth from a bag: tables, JSON and plots.

Ground truth is matched to the lifted frames by stamp (nearest within a slop).
Every ground-truth skeleton whose stamp lies within the span of the input
keypoints is one evaluated row; a row with no lifted skeleton (no set, too few
views) counts as missing, which lowers ``coverage``. Several people are paired
greedily by mean joint distance. The lifter and the robust triangulation of the
same synchronised sets are scored on the same rows with
:func:`rumpl_ros.evaluation.metrics.summarize` (MPJPE, PA-MPJPE, PCK@50/100/150
mm, all joints and KP*), plus per joint, plus on the joints both have
(``mpjpe_common_mm``), since the lifter also outputs joints seen by one view.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rumpl_ros.skeleton import COCO17_NAMES, KPSTAR_INDICES, NUM_JOINTS
from rumpl_ros.types import SkeletonFrame

from .metrics import mpjpe_mm, pck, summarize

__all__ = [
    "MatchedRows",
    "dump_json",
    "format_report",
    "json_safe",
    "match_ground_truth",
    "plot_report",
    "score",
]


class MatchedRows(NamedTuple):
    """Evaluated rows, one per ground-truth skeleton (N rows).

    Attributes:
        stamps_ns: (N,) ground-truth stamps.
        truth: (N, 17, 3) ground truth, world metres (NaN where the truth lacks a joint).
        lifted: (N, 17, 3) lifted joints (NaN where none / not matched).
        triangulated: (N, 17, 3) robust triangulation of the same set (NaN where none), or None.
        matched: (N,) a lifted skeleton was paired with the row.
    """

    stamps_ns: np.ndarray
    truth: np.ndarray
    lifted: np.ndarray
    triangulated: np.ndarray | None
    matched: np.ndarray


def _pair(truth: Sequence[np.ndarray], preds: Sequence[np.ndarray]) -> list[int | None]:
    """Greedy pairing of true and predicted skeletons by mean distance over common joints."""
    cost = np.full((len(truth), len(preds)), np.inf)
    for i, t in enumerate(truth):
        for j, p in enumerate(preds):
            ok = np.all(np.isfinite(t), axis=-1) & np.all(np.isfinite(p), axis=-1)
            if ok.any():
                cost[i, j] = float(np.linalg.norm(t[ok] - p[ok], axis=-1).mean())
    out: list[int | None] = [None] * len(truth)
    while np.isfinite(cost).any():
        i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
        out[i] = int(j)
        cost[i, :] = np.inf
        cost[:, j] = np.inf
    return out


def match_ground_truth(
    frames: Sequence[SkeletonFrame],
    truth: Sequence[SkeletonFrame],
    *,
    slop_ns: int,
    triangulated: Sequence[Sequence[np.ndarray]] | None = None,
    span_ns: tuple[int, int] | None = None,
) -> MatchedRows:
    """Pair ground-truth skeletons with lifted ones by nearest stamp within ``slop_ns``.

    Args:
        frames: lifted frames (any order).
        truth: ground-truth frames.
        slop_ns: largest stamp difference of a match.
        triangulated: per frame, per skeleton its (17, 3) triangulation (as ``frames``).
        span_ns: only ground truth within ``[first - slop, last + slop]`` counts (e.g. the keypoints' span).
    """
    with_people = [k for k, f in enumerate(frames) if f.skeletons]
    stamps = np.array([frames[k].stamp_ns for k in with_people], dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    stamps = stamps[order]
    index = [with_people[k] for k in order]
    rows_t, rows_p, rows_tri, rows_s, rows_m = [], [], [], [], []
    for gt in truth:
        if span_ns is not None and not span_ns[0] - slop_ns <= gt.stamp_ns <= span_ns[1] + slop_ns:
            continue
        if not gt.skeletons:
            continue
        k = None
        if stamps.size:
            pos = int(np.searchsorted(stamps, gt.stamp_ns))
            near = [q for q in (pos - 1, pos) if 0 <= q < stamps.size]
            best = min(near, key=lambda q: abs(int(stamps[q]) - gt.stamp_ns))
            if abs(int(stamps[best]) - gt.stamp_ns) <= slop_ns:
                k = index[best]
        true_joints = [np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in gt.skeletons]
        preds = [] if k is None else [np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in frames[k].skeletons]
        tris = () if k is None or triangulated is None else triangulated[k]
        for t, j in zip(true_joints, _pair(true_joints, preds), strict=True):
            rows_t.append(t)
            rows_s.append(gt.stamp_ns)
            rows_m.append(j is not None)
            rows_p.append(preds[j] if j is not None else np.full((NUM_JOINTS, 3), np.nan))
            rows_tri.append(tris[j] if j is not None and j < len(tris) else np.full((NUM_JOINTS, 3), np.nan))
    n = len(rows_t)
    shape = (n, NUM_JOINTS, 3)
    return MatchedRows(
        stamps_ns=np.asarray(rows_s, dtype=np.int64),
        truth=np.asarray(rows_t, dtype=np.float64).reshape(shape),
        lifted=np.asarray(rows_p, dtype=np.float64).reshape(shape),
        triangulated=None if triangulated is None else np.asarray(rows_tri, dtype=np.float64).reshape(shape),
        matched=np.asarray(rows_m, dtype=bool),
    )


def _method(pred: np.ndarray, truth: np.ndarray, other: np.ndarray | None) -> dict[str, Any]:
    has_truth = np.all(np.isfinite(truth), axis=-1)
    out: dict[str, Any] = summarize(pred, truth, has_truth)
    if other is not None:
        common = has_truth & np.all(np.isfinite(pred), axis=-1) & np.all(np.isfinite(other), axis=-1)
        out["mpjpe_common_mm"] = mpjpe_mm(pred, truth, common)
    out["per_joint"] = {
        name: {
            "mpjpe_mm": mpjpe_mm(pred, truth, has_truth, [j]),
            "pck50": pck(pred, truth, 0.05, has_truth, [j]),
            "pck100": pck(pred, truth, 0.10, has_truth, [j]),
            "pck150": pck(pred, truth, 0.15, has_truth, [j]),
        }
        for j, name in enumerate(COCO17_NAMES)
        if has_truth[:, j].any()
    }
    return out


def score(rows: MatchedRows) -> dict[str, Any]:
    """``{"rows", "matched", "lifter": {...}, "triangulation": {...}}`` (NaN where nothing counts)."""
    out: dict[str, Any] = {"rows": int(rows.matched.size), "matched": int(rows.matched.sum())}
    out["lifter"] = _method(rows.lifted, rows.truth, rows.triangulated)
    if rows.triangulated is not None:
        out["triangulation"] = _method(rows.triangulated, rows.truth, rows.lifted)
    return out


def json_safe(value: Any) -> Any:
    """``value`` with NaN/inf floats as ``None`` and numpy scalars as Python numbers (strict JSON)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _f(value: Any, digits: int = 1) -> str:
    return "-" if value is None or not math.isfinite(float(value)) else f"{float(value):.{digits}f}"


def format_report(scores: Mapping[str, Any]) -> str:
    """A Markdown table: summary rows (all joints, KP*) and per-joint MPJPE / PCK@100 of both methods."""
    methods = [m for m in ("lifter", "triangulation") if m in scores]
    lines = ["| metric | " + " | ".join(methods) + " |", "| --- |" + " --- |" * len(methods)]
    for key, label in (("mpjpe_mm", "MPJPE mm"), ("mpjpe_kpstar_mm", "MPJPE KP* mm"),
                       ("pa_mpjpe_mm", "PA-MPJPE mm"), ("pa_mpjpe_kpstar_mm", "PA-MPJPE KP* mm"),
                       ("mpjpe_common_mm", "MPJPE mm, joints both have"),
                       ("pck50", "PCK@50 %"), ("pck100", "PCK@100 %"), ("pck150", "PCK@150 %"),
                       ("pck100_kpstar", "PCK@100 KP* %"), ("coverage", "coverage %")):
        lines.append(f"| {label} | " + " | ".join(_f(scores[m].get(key)) for m in methods) + " |")
    lines += ["", "| joint | " + " | ".join(f"{m} MPJPE mm | {m} PCK@100 %" for m in methods) + " |",
              "| --- |" + " --- | --- |" * len(methods)]
    for j, name in enumerate(COCO17_NAMES):
        cells = []
        for m in methods:
            pj = scores[m]["per_joint"].get(name)
            cells += [_f(pj["mpjpe_mm"]) if pj else "-", _f(pj["pck100"]) if pj else "-"]
        star = " *" if j in KPSTAR_INDICES else ""
        lines.append(f"| {name}{star} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_report(rows: MatchedRows, scores: Mapping[str, Any], out_dir: str | Path, title: str = "") -> list[Path]:
    """``per_joint_error.png`` (MPJPE per joint, both methods) and ``error_over_time.png`` (per-row MPJPE)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    methods = [("lifter", rows.lifted, "tab:blue"), ("triangulation", rows.triangulated, "tab:orange")]
    methods = [m for m in methods if m[1] is not None and m[0] in scores]
    paths = []
    fig, ax = plt.subplots(figsize=(10, 4))
    x = np.arange(NUM_JOINTS)
    width = 0.8 / max(len(methods), 1)
    for i, (name, _pred, color) in enumerate(methods):
        vals = [scores[name]["per_joint"].get(n, {}).get("mpjpe_mm", np.nan) for n in COCO17_NAMES]
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, np.nan_to_num(np.asarray(vals, dtype=float)), width,
               label=f"{name} ({_f(scores[name]['mpjpe_mm'])} mm)", color=color)
    ax.set_xticks(x, COCO17_NAMES, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title(title or "per-joint error")
    ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "per_joint_error.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 3.5))
    t = (rows.stamps_ns - rows.stamps_ns[0]) / 1e9 if rows.stamps_ns.size else np.zeros(0)
    for name, pred, color in methods:
        err = np.linalg.norm(pred - rows.truth, axis=-1) * 1000.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # rows with no joint give NaN
            per_row = np.nanmean(err, axis=1)
        ax.plot(t, per_row, label=name, color=color, lw=1)
    missing = ~rows.matched
    if missing.any():
        ax.plot(t[missing], np.zeros(int(missing.sum())), "|", color="red", label="no skeleton")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title(title or "error over time")
    ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "error_over_time.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


def dump_json(data: Mapping[str, Any], path: str | Path) -> Path:
    """Write ``json_safe(data)`` indented; returns the path."""
    path = Path(path)
    path.write_text(json.dumps(json_safe(data), indent=1) + "\n", encoding="utf-8")
    return path
