"""Accuracy of replayed (or recorded) skeletons against ground truth from a bag: tables, JSON and plots.

Ground truth is matched to the lifted frames by stamp (nearest within a slop).
Every ground-truth skeleton whose stamp lies within the span of the input
keypoints is one evaluated row; a row with no lifted skeleton (no set, too few
views) counts as missing, which lowers ``coverage``. Several people are paired
greedily by mean joint distance. The lifter and the robust triangulation of the
same synchronised sets are scored on the same rows with
:func:`rumpl_ros.evaluation.metrics.summarize` (MPJPE, PA-MPJPE, PCK@50/100/150
mm, all joints and KP*), plus per joint, plus on the joints both have
(``mpjpe_common_mm``, KP* ``mpjpe_kpstar_common_mm``), since the lifter also outputs joints
seen by one view: its all-joint and KP* rows include those (larger) errors, which the
triangulation does not return, so only the common rows compare like with like.

Where the lifted skeletons carry a predicted covariance (``Skeleton3D.covariance_world_m2``: a
model with an uncertainty head), the lifter's scores add ``calibration``
(``evaluation.calibration``): over all its joints and per number of cameras that saw the joint
(``Skeleton3D.joint_views``), the share of joints whose error lies inside the predicted 1-sigma
and 2-sigma ellipsoids against the Gaussian 19.9 % and 73.9 %, per principal axis against
68.3 % and 95.4 %, with the reliability curve (``plot_calibration``: ``calibration.png``).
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
    "format_calibration_report",
    "format_report",
    "json_safe",
    "match_ground_truth",
    "plot_calibration",
    "plot_report",
    "score",
    "score_calibration",
]


class MatchedRows(NamedTuple):
    """Evaluated rows, one per ground-truth skeleton (N rows).

    Attributes:
        stamps_ns: (N,) ground-truth stamps.
        truth: (N, 17, 3) ground truth, world metres (NaN where the truth lacks a joint).
        lifted: (N, 17, 3) lifted joints (NaN where none / not matched).
        triangulated: (N, 17, 3) robust triangulation of the same set (NaN where none), or None.
        matched: (N,) a lifted skeleton was paired with the row.
        covariance: (N, 17, 3, 3) the lifted joints' predicted covariance, m^2 (NaN where none), or
            None when no lifted skeleton has one.
        joint_views: (N, 17) cameras that saw each lifted joint (0 where unknown or none), or None
            when no lifted skeleton says.
    """

    stamps_ns: np.ndarray
    truth: np.ndarray
    lifted: np.ndarray
    triangulated: np.ndarray | None
    matched: np.ndarray
    covariance: np.ndarray | None = None
    joint_views: np.ndarray | None = None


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


def _nearest_within(sorted_stamps: np.ndarray, stamp_ns: int, slop_ns: int) -> int | None:
    """Index of the stamp in ``sorted_stamps`` (ascending, ns) nearest ``stamp_ns``, if within ``slop_ns``."""
    if not sorted_stamps.size:
        return None
    pos = int(np.searchsorted(sorted_stamps, stamp_ns))
    near = [q for q in (pos - 1, pos) if 0 <= q < sorted_stamps.size]
    best = min(near, key=lambda q: abs(int(sorted_stamps[q]) - stamp_ns))
    return best if abs(int(sorted_stamps[best]) - stamp_ns) <= slop_ns else None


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
    rows_t, rows_p, rows_tri, rows_s, rows_m, rows_c, rows_v = [], [], [], [], [], [], []
    any_cov = any_views = False
    for gt in truth:
        if span_ns is not None and not span_ns[0] - slop_ns <= gt.stamp_ns <= span_ns[1] + slop_ns:
            continue
        if not gt.skeletons:
            continue
        best = _nearest_within(stamps, gt.stamp_ns, slop_ns)
        k = None if best is None else index[best]
        true_joints = [np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in gt.skeletons]
        preds = [] if k is None else [np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in frames[k].skeletons]
        tris = () if k is None or triangulated is None else triangulated[k]
        lifted_sk = () if k is None else frames[k].skeletons
        for t, j in zip(true_joints, _pair(true_joints, preds), strict=True):
            rows_t.append(t)
            rows_s.append(gt.stamp_ns)
            rows_m.append(j is not None)
            rows_p.append(preds[j] if j is not None else np.full((NUM_JOINTS, 3), np.nan))
            rows_tri.append(tris[j] if j is not None and j < len(tris) else np.full((NUM_JOINTS, 3), np.nan))
            cov = None if j is None else getattr(lifted_sk[j], "covariance_world_m2", None)
            views = None if j is None else getattr(lifted_sk[j], "joint_views", None)
            any_cov |= cov is not None
            any_views |= views is not None
            rows_c.append(np.full((NUM_JOINTS, 3, 3), np.nan) if cov is None else np.asarray(cov, dtype=np.float64))
            rows_v.append(np.zeros(NUM_JOINTS, np.int64) if views is None else np.asarray(views, dtype=np.int64))
    n = len(rows_t)
    shape = (n, NUM_JOINTS, 3)
    return MatchedRows(
        stamps_ns=np.asarray(rows_s, dtype=np.int64),
        truth=np.asarray(rows_t, dtype=np.float64).reshape(shape),
        lifted=np.asarray(rows_p, dtype=np.float64).reshape(shape),
        triangulated=None if triangulated is None else np.asarray(rows_tri, dtype=np.float64).reshape(shape),
        matched=np.asarray(rows_m, dtype=bool),
        covariance=np.asarray(rows_c, dtype=np.float64).reshape(n, NUM_JOINTS, 3, 3) if any_cov else None,
        joint_views=np.asarray(rows_v, dtype=np.int64).reshape(n, NUM_JOINTS) if any_views else None,
    )


def _method(pred: np.ndarray, truth: np.ndarray, other: np.ndarray | None) -> dict[str, Any]:
    has_truth = np.all(np.isfinite(truth), axis=-1)
    out: dict[str, Any] = summarize(pred, truth, has_truth)
    if other is not None:
        common = has_truth & np.all(np.isfinite(pred), axis=-1) & np.all(np.isfinite(other), axis=-1)
        out["mpjpe_common_mm"] = mpjpe_mm(pred, truth, common)
        out["mpjpe_kpstar_common_mm"] = mpjpe_mm(pred, truth, common, KPSTAR_INDICES)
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


def score_calibration(rows: MatchedRows) -> dict[str, Any] | None:
    """The lifter's calibration: ``{"all": summary, "by_views": {cameras: summary}}``
    (``calibration.calibration_summary``; ``by_views`` by the cameras that saw each joint, joints of
    unknown count left out), or None when the rows have no covariance."""
    from .calibration import calibration_by_group, calibration_summary

    if rows.covariance is None:
        return None
    has_truth = np.all(np.isfinite(rows.truth), axis=-1)
    out: dict[str, Any] = {"all": calibration_summary(rows.lifted, rows.truth, rows.covariance, has_truth),
                           "by_views": {}}
    if rows.joint_views is not None:
        views = np.where(rows.joint_views > 0, rows.joint_views, -1)
        out["by_views"] = calibration_by_group(rows.lifted, rows.truth, rows.covariance, views, has_truth)
    return out


def score(rows: MatchedRows) -> dict[str, Any]:
    """``{"rows", "matched", "lifter": {...}, "triangulation": {...}}`` (NaN where nothing counts);
    the lifter's has ``calibration`` (``score_calibration``) when the rows have a covariance."""
    out: dict[str, Any] = {"rows": int(rows.matched.size), "matched": int(rows.matched.sum())}
    out["lifter"] = _method(rows.lifted, rows.truth, rows.triangulated)
    calibration = score_calibration(rows)
    if calibration is not None:
        out["lifter"]["calibration"] = calibration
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
                       ("mpjpe_kpstar_common_mm", "MPJPE KP* mm, joints both have"),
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


def format_calibration_report(calibration: Mapping[str, Any]) -> str:
    """Markdown table of ``score_calibration``: all joints, then per number of cameras."""
    from .calibration import format_calibration

    table = {"all": calibration["all"]}
    table.update({str(v): s for v, s in calibration.get("by_views", {}).items()})
    return format_calibration(table, label="cameras that saw the joint")


def plot_calibration(calibration: Mapping[str, Any], out_dir: str | Path, title: str = "") -> Path | None:
    """``calibration.png``: the reliability curve of all joints and per number of cameras; None when
    no joint counted."""
    from .calibration import plot_reliability

    curves = {"all": calibration["all"]} if calibration["all"]["count"] else {}
    curves.update({f"{v} camera{'' if str(v) == '1' else 's'}": s for v, s in calibration.get("by_views", {}).items()
                   if s["count"]})
    if not curves:
        return None
    return plot_reliability(curves, Path(out_dir) / "calibration.png", title=title or "calibration")


def dump_json(data: Mapping[str, Any], path: str | Path) -> Path:
    """Write ``json_safe(data)`` indented; returns the path."""
    path = Path(path)
    path.write_text(json.dumps(json_safe(data), indent=1) + "\n", encoding="utf-8")
    return path


# --------------------------------------------------------------------------- several people


class MultiPersonFrame(NamedTuple):
    """One evaluated ground-truth instant of a multi-person replay (P predicted, G true people).

    Attributes:
        stamp_ns: ground-truth stamp.
        truth: (G, 17, 3) ground truth, world metres (NaN where unknown).
        truth_ids: (G,) ground-truth person ids.
        lifted: (P, 17, 3) lifted people of the nearest set (NaN = joint not returned).
        triangulated: (P, 17, 3) robust triangulation of the same associated people.
        scores: (P,) detection score of each person (``person_scores`` of the lifter's confidences).
        track_ids: (P,) the pipeline's track ids of the lifted people (-1 untracked).
        triangulated_track_ids: (P,) ids of the same tracker settings run on the triangulations.
        predicted_groups: the association's people: camera -> detection index.
        truth_groups: the true people's detections (``ground_truth_groups``); None without a set.
    """

    stamp_ns: int
    truth: np.ndarray
    truth_ids: tuple[int, ...]
    lifted: np.ndarray
    triangulated: np.ndarray
    scores: np.ndarray
    track_ids: np.ndarray
    triangulated_track_ids: np.ndarray
    predicted_groups: tuple[dict[str, int], ...]
    truth_groups: tuple[dict[str, int], ...] | None


def _stack(poses: Sequence[np.ndarray]) -> np.ndarray:
    return np.asarray(poses, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)


def match_multi_person(
    frames: Sequence[SkeletonFrame],
    sets: Sequence[Any],
    truth: Sequence[SkeletonFrame],
    cameras: Mapping[str, Any],
    *,
    slop_ns: int,
    span_ns: tuple[int, int] | None = None,
    tracker: Any = None,
) -> list[MultiPersonFrame]:
    """Pair every ground-truth instant with the nearest set (within ``slop_ns``) for multi-person scoring.

    Args:
        frames: lifted frames in processing order (``ReplayResult.frames``, empty ones included).
        sets: the ``SetRecord`` of each frame (``ReplayResult.sets``).
        truth: ground-truth frames (one skeleton per person, ``person_id`` = ground-truth id).
        cameras: camera name -> calibration, to label the detections (``ground_truth_groups``).
        slop_ns: largest stamp difference of a match.
        span_ns: only ground truth within ``[first - slop, last + slop]`` counts.
        tracker: ``TrackerConfig`` run on the triangulated people (default: ``TrackerConfig()``),
            so triangulation gets track ids from the same tracker as the lifter.

    Returns:
        One ``MultiPersonFrame`` per ground-truth instant with at least one person; instants with no
        set in reach have no predictions (they lower recall and AP) and ``truth_groups = None``.
    """
    from rumpl_ros.pipeline.tracking import Tracker, TrackerConfig
    from rumpl_ros.types import Skeleton3D

    from .multi_person import ground_truth_groups, person_scores

    if len(sets) != len(frames):
        raise ValueError(f"{len(frames)} frames but {len(sets)} set records")
    track = Tracker(tracker if tracker is not None else TrackerConfig())
    tri_ids: list[np.ndarray] = []
    for f in frames:
        tris = [np.asarray(s.triangulated_world_m if s.triangulated_world_m is not None
                           else np.full((NUM_JOINTS, 3), np.nan), dtype=np.float64) for s in f.skeletons]
        people = [Skeleton3D(np.nan_to_num(t), np.ones(NUM_JOINTS), np.all(np.isfinite(t), axis=-1)) for t in tris]
        tri_ids.append(np.array([s.person_id for s in track.update(f.stamp_ns, people)], dtype=int))
    stamps = np.array([f.stamp_ns for f in frames], dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    sorted_stamps = stamps[order]
    out: list[MultiPersonFrame] = []
    for gt in truth:
        outside = span_ns is not None and not span_ns[0] - slop_ns <= gt.stamp_ns <= span_ns[1] + slop_ns
        if not gt.skeletons or outside:
            continue
        best = _nearest_within(sorted_stamps, gt.stamp_ns, slop_ns)
        k = None if best is None else int(order[best])
        true = _stack([np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in gt.skeletons])
        ids = tuple(int(s.person_id) for s in gt.skeletons)
        if k is None:
            empty = np.zeros((0, NUM_JOINTS, 3))
            out.append(MultiPersonFrame(gt.stamp_ns, true, ids, empty, empty, np.zeros(0), np.zeros(0, int),
                                        np.zeros(0, int), (), None))
            continue
        frame, record = frames[k], sets[k]
        sk = frame.skeletons
        lifted = _stack([np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in sk])
        tri = _stack([s.triangulated_world_m if s.triangulated_world_m is not None
                      else np.full((NUM_JOINTS, 3), np.nan) for s in sk])
        scores = person_scores(np.array([s.confidence for s in sk]).reshape(-1, NUM_JOINTS),
                               np.array([s.valid for s in sk]).reshape(-1, NUM_JOINTS))
        labels = ground_truth_groups(record.views, cameras, true)
        out.append(MultiPersonFrame(gt.stamp_ns, true, ids, lifted, tri, scores,
                                    np.array([s.person_id for s in sk], dtype=int), tri_ids[k],
                                    tuple(record.associations), tuple(labels)))
    return out


def _multi_method(rows: Sequence[MultiPersonFrame], poses: str, ids: str, other: str) -> dict[str, Any]:
    from .multi_person import average_precision, id_switches, match_people, pcp

    preds = [getattr(r, poses) for r in rows]
    truth = [r.truth for r in rows]
    per_person = [match_people(p, g) for p, g in zip(preds, truth, strict=True)]
    mpjpe = np.concatenate([m.mpjpe_mm for m in per_person]) if per_person else np.zeros(0)
    matched = int(mpjpe.size)
    # the same matched people on the joints both methods return (lifted and triangulated rows are aligned)
    common_err: list[np.ndarray] = []
    for r, p, g, m in zip(rows, preds, truth, per_person, strict=True):
        q = getattr(r, other)[m.pred_index]
        both = np.all(np.isfinite(q), axis=-1)
        common_err.append(np.linalg.norm(np.where(both[..., None], p[m.pred_index], np.nan) - g[m.gt_index], axis=-1))
    errs = np.concatenate([e.reshape(-1) for e in common_err]) if common_err else np.zeros(0)
    errs = errs[np.isfinite(errs)]
    # joints of the matched people: how many true joints the method returned
    have = want = 0
    for p, g, m in zip(preds, truth, per_person, strict=True):
        true_has = np.all(np.isfinite(g[m.gt_index]), axis=-1)
        want += int(true_has.sum())
        have += int((true_has & np.all(np.isfinite(p[m.pred_index]), axis=-1)).sum())
    sw = id_switches(preds, [getattr(r, ids) for r in rows], truth, [r.truth_ids for r in rows])
    people = sum(g.shape[0] for g in truth)
    out: dict[str, Any] = {
        "per_person_mpjpe_mm": float(np.mean(mpjpe)) if matched else float("nan"),
        "mpjpe_common_mm": 1000.0 * float(np.mean(errs)) if errs.size else float("nan"),
        "matched_people": matched,
        "recall": 100.0 * matched / people if people else float("nan"),
        "joint_coverage": 100.0 * have / want if want else float("nan"),
        "pcp": pcp(preds, truth),
    }
    scores = [r.scores for r in rows]
    out.update(average_precision(preds, scores, truth, missing="fail"))
    out.update({f"{k}_returned": v for k, v in average_precision(preds, scores, truth, missing="ignore").items()})
    out.update(id_switches=sw.switches, id_switches_per_1000=sw.per_1000,
               tracked_person_frames=sw.matched_person_frames)
    return out


def score_multi_person(rows: Sequence[MultiPersonFrame]) -> dict[str, Any]:
    """Multi-person scores of the lifter and of triangulation of the same associations (NaN where none).

    ``{"frames", "people", "association": {precision, recall, f1 (0-1), true_positive, predicted,
    ground_truth}, "lifter": {...}, "triangulation": {...}}``; per method: ``per_person_mpjpe_mm``
    (matched people, the joints it and the truth have), ``mpjpe_common_mm`` (its matched people, on the
    joints both methods return: the like-for-like comparison), ``matched_people``, ``recall`` (% of true
    people matched), ``joint_coverage`` (% of the matched people's true joints returned), ``pcp``,
    ``ap25`` ... ``ap150`` (%; a person lacking a true joint is no hit) and ``ap25_returned`` ... (on the
    joints it returns),
    ``id_switches``, ``id_switches_per_1000`` (per tracked, matched person-frame), ``tracked_person_frames``.
    """
    from .multi_person import AssociationCounts, association_counts

    counts = AssociationCounts()
    for r in rows:
        if r.truth_groups is not None:
            counts += association_counts(r.predicted_groups, r.truth_groups)
    return {
        "frames": len(rows),
        "people": int(sum(r.truth.shape[0] for r in rows)),
        "association": {"precision": counts.precision, "recall": counts.recall, "f1": counts.f1,
                        "true_positive": counts.true_positive, "predicted": counts.predicted,
                        "ground_truth": counts.ground_truth},
        "lifter": _multi_method(rows, "lifted", "track_ids", "triangulated"),
        "triangulation": _multi_method(rows, "triangulated", "triangulated_track_ids", "lifted"),
    }


def format_multi_report(scores: Mapping[str, Any]) -> str:
    """Markdown: association precision/recall/F1, then per-method multi-person metrics side by side."""
    a = scores["association"]
    lines = [f"association (same-person detection pairs): precision {_f(a['precision'], 3)}, "
             f"recall {_f(a['recall'], 3)}, F1 {_f(a['f1'], 3)} ({a['true_positive']} of {a['predicted']} "
             f"predicted pairs correct, {a['ground_truth']} true pairs); {scores['frames']} instants, "
             f"{scores['people']} person-frames", "",
             "| metric | lifter | triangulation |", "| --- | --- | --- |"]
    for key, label, digits in (("per_person_mpjpe_mm", "per-person MPJPE mm (matched)", 1),
                               ("mpjpe_common_mm", "MPJPE mm, matched people, joints both return", 1),
                               ("recall", "people matched %", 1), ("joint_coverage", "joint coverage %", 1),
                               ("pcp", "PCP %", 1), ("ap25", "AP@25 %", 1), ("ap50", "AP@50 %", 1),
                               ("ap100", "AP@100 %", 1), ("ap150", "AP@150 %", 1),
                               ("ap50_returned", "AP@50 %, returned joints only", 1),
                               ("ap100_returned", "AP@100 %, returned joints only", 1),
                               ("id_switches", "id switches", 0),
                               ("id_switches_per_1000", "id switches / 1,000 person-frames", 2)):
        lines.append(f"| {label} | " + " | ".join(_f(scores[m].get(key), digits)
                                                 for m in ("lifter", "triangulation")) + " |")
    return "\n".join(lines)


def plot_multi_person(rows: Sequence[MultiPersonFrame], scores: Mapping[str, Any], out_dir: str | Path,
                      title: str = "") -> Path:
    """``multi_person.png``: AP / PCP of both methods (left) and each true person's MPJPE over time (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .multi_person import match_people

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4), gridspec_kw={"width_ratios": [1, 2]})
    keys = ["ap25", "ap50", "ap100", "ap150", "pcp"]
    x = np.arange(len(keys))
    for i, (name, color) in enumerate((("lifter", "tab:blue"), ("triangulation", "tab:orange"))):
        vals = np.nan_to_num(np.array([scores[name].get(k, np.nan) for k in keys], dtype=float))
        left.bar(x + (i - 0.5) * 0.4, vals, 0.4, label=name, color=color)
    left.set_xticks(x, ["AP25", "AP50", "AP100", "AP150", "PCP"])
    left.set_ylim(0, 118)
    left.set_yticks(range(0, 101, 20))
    left.set_ylabel("%")
    left.legend(loc="upper left", ncol=2, fontsize=8)
    left.set_title(f"association F1 {_f(scores['association']['f1'], 3)}")
    t0 = rows[0].stamp_ns if rows else 0
    series: dict[int, list[tuple[float, float]]] = {}
    for r in rows:
        m = match_people(r.lifted, r.truth)
        for g, err in zip(m.gt_index, m.mpjpe_mm, strict=True):
            series.setdefault(r.truth_ids[g], []).append(((r.stamp_ns - t0) / 1e9, float(err)))
    for who, pts in sorted(series.items()):
        t, e = np.array(pts).T
        right.plot(t, e, lw=1, label=f"person {who}")
    right.set_xlabel("time (s)")
    right.set_ylabel("lifter per-person MPJPE (mm)")
    right.set_title(title or "multi-person")
    if series:
        right.legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / "multi_person.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
