"""Coverage and error by the number of cameras that see a joint or a person (``rumpl eval``).

Every ground-truth instant is paired with the nearest processed set (within the slop), the true
people with the lifted ones (``multi_person.match_people``), and the true people with their
detections (``multi_person.ground_truth_groups``: the ground truth projected into each camera), so
that for every true joint it is known how many cameras detected it, and for every output joint from
how many cameras it was lifted (``Skeleton3D.joint_views``; the person's ``views``):

* ``by_true_joint_views``: per number of cameras that detected a true joint (0, 1, 2, 3+): the true
  joints and the share returned (coverage, %); a true person no skeleton matched returns nothing;
* ``by_joint_views``: per number of cameras an output joint was lifted from: its error (mean,
  median, p90, mm);
* ``by_person_views``: per number of cameras a person was lifted from (1: a single-view person):
  person-frames, per-person MPJPE (mm) and the coverage of their true joints;
* ``single_view``: the single-view persons split by what their depth could come from: ``with_track``
  (their track had been lifted from two or more cameras before) and ``without_track`` (never), each
  with the MPJPE by distance of the person (true pelvis) to the camera that sees it;
* ``coverage``: returned share of all true joints, and of the true joints at least one camera detects.

People are matched within ``MATCH_DISTANCE_M`` (1 m) mean joint distance.

Errors in millimetres, distances in metres, shares in percent.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rumpl_ros.skeleton import NUM_JOINTS
from rumpl_ros.types import SkeletonFrame

__all__ = ["DISTANCE_BINS_M", "MATCH_DISTANCE_M", "format_by_views", "score_by_views"]

#: Gate of the person matching, metres (mean joint distance): wider than the multi-person scores' 0.5 m, so
#: that a single-view person whose depth is off by more still counts in the error rather than vanishing.
MATCH_DISTANCE_M = 1.0

#: Edges of the distance bins of single-view persons, metres (camera centre to true pelvis).
DISTANCE_BINS_M = (0.0, 3.0, 4.0, 5.0, 6.0, 8.0, np.inf)


def _label(n: int) -> str:
    return "3+" if n >= 3 else str(n)


def _errors(err_mm: Sequence[float]) -> dict[str, Any]:
    e = np.asarray(err_mm, dtype=np.float64)
    if not e.size:
        return {"joints": 0, "mean_mm": float("nan"), "median_mm": float("nan"), "p90_mm": float("nan")}
    return {"joints": int(e.size), "mean_mm": float(e.mean()), "median_mm": float(np.median(e)),
            "p90_mm": float(np.percentile(e, 90))}


def _bin_name(lo: float, hi: float) -> str:
    return f">= {lo:g} m" if not np.isfinite(hi) else f"{lo:g}-{hi:g} m"


def score_by_views(frames: Sequence[SkeletonFrame], sets: Sequence[Any], truth: Sequence[SkeletonFrame],
                   cameras: Mapping[str, Any], *, slop_ns: int, span_ns: tuple[int, int] | None = None
                   ) -> dict[str, Any]:
    """The breakdown of the module docstring.

    Args:
        frames: lifted frames in processing order (empty ones included).
        sets: the ``SetRecord`` of each frame (``replay_bag(..., record_sets=True)``).
        truth: ground-truth frames.
        cameras: camera name -> calibration (``ReplayResult.calibrated``).
        slop_ns: largest stamp difference of a ground-truth instant and a set.
        span_ns: only ground truth within ``[first - slop, last + slop]`` counts.
    """
    from .multi_person import ground_truth_groups, match_people
    from .replay_report import _nearest_within

    if len(sets) != len(frames):
        raise ValueError(f"{len(frames)} frames but {len(sets)} set records")
    stamps = np.array([f.stamp_ns for f in frames], dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    sorted_stamps = stamps[order]
    multi_seen: set[int] = set()  # track ids lifted from two or more cameras so far (processing order)
    had_multi: list[list[bool]] = []
    for f in frames:
        had_multi.append([s.person_id >= 0 and s.person_id in multi_seen for s in f.skeletons])
        multi_seen.update(s.person_id for s in f.skeletons if s.person_id >= 0 and s.views >= 2)
    true_views_total: dict[str, list[int]] = {}  # label -> [true joints, returned]
    joint_err: dict[str, list[float]] = {}
    person_rows: dict[str, list[tuple[float, int, int]]] = {}  # label -> (mpjpe mm, true joints, returned)
    single: dict[str, list[tuple[float, float]]] = {"with_track": [], "without_track": []}  # (distance m, mpjpe)
    for gt in truth:
        outside = span_ns is not None and not span_ns[0] - slop_ns <= gt.stamp_ns <= span_ns[1] + slop_ns
        if not gt.skeletons or outside:
            continue
        true = np.stack([np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in gt.skeletons])
        has_true = np.all(np.isfinite(true), axis=-1)  # (G, 17)
        best = _nearest_within(sorted_stamps, gt.stamp_ns, slop_ns)
        k = None if best is None else int(order[best])
        seen_by = np.zeros(has_true.shape, dtype=int)
        returned = np.zeros(has_true.shape, dtype=bool)
        if k is not None:
            record, sk = sets[k], frames[k].skeletons
            for g, members in enumerate(ground_truth_groups(record.views, cameras, true)):
                for cam, det in members.items():
                    seen_by[g] += record.views[cam].confidence[det] > 0
            if sk:
                pred = np.stack([np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in sk])
                m = match_people(pred, true, max_distance_m=MATCH_DISTANCE_M)
                for p, g, mpjpe in zip(m.pred_index, m.gt_index, m.mpjpe_mm, strict=True):
                    s = sk[int(p)]
                    ok = np.all(np.isfinite(pred[p]), axis=-1) & has_true[g]
                    returned[g] = ok
                    jv = s.joint_views if s.joint_views is not None else np.full(NUM_JOINTS, s.views)
                    err = np.linalg.norm(pred[p] - true[g], axis=-1) * 1000.0
                    for j in np.flatnonzero(ok):
                        joint_err.setdefault(_label(int(jv[j])), []).append(float(err[j]))
                    person_rows.setdefault(_label(int(s.views)), []).append(
                        (float(mpjpe), int(has_true[g].sum()), int(ok.sum())))
                    if s.views == 1 and int(p) < len(record.members) and record.members[int(p)]:
                        cam = next(iter(record.members[int(p)]))
                        pelvis = 0.5 * (true[g, 11] + true[g, 12])
                        if cam in cameras and np.all(np.isfinite(pelvis)):
                            dist = float(np.linalg.norm(pelvis - cameras[cam].centre_world))
                            single["with_track" if had_multi[k][int(p)] else "without_track"].append(
                                (dist, float(mpjpe)))
        for g in range(true.shape[0]):
            for j in np.flatnonzero(has_true[g]):
                cell = true_views_total.setdefault(_label(int(seen_by[g, j])), [0, 0])
                cell[0] += 1
                cell[1] += int(returned[g, j])
    all_true = sum(c[0] for c in true_views_total.values())
    all_ret = sum(c[1] for c in true_views_total.values())
    seen_true = sum(c[0] for n, c in true_views_total.items() if n != "0")
    seen_ret = sum(c[1] for n, c in true_views_total.items() if n != "0")

    def pct(a: int, b: int) -> float:
        return 100.0 * a / b if b else float("nan")

    def split(rows: list[tuple[float, float]]) -> dict[str, Any]:
        out: dict[str, Any] = {"person_frames": len(rows),
                               "mpjpe_mm": float(np.mean([e for _, e in rows])) if rows else float("nan"),
                               "by_distance": {}}
        for lo, hi in itertools.pairwise(DISTANCE_BINS_M):
            inside = [e for d, e in rows if lo <= d < hi]
            if inside:
                out["by_distance"][_bin_name(lo, hi)] = {"person_frames": len(inside),
                                                         "mpjpe_mm": float(np.mean(inside))}
        return out

    return {
        "coverage": {"all_true_joints": pct(all_ret, all_true), "true_joints_detected": pct(seen_ret, seen_true),
                     "true_joints": all_true},
        "by_true_joint_views": {n: {"true_joints": c[0], "coverage": pct(c[1], c[0])}
                                for n, c in sorted(true_views_total.items())},
        "by_joint_views": {n: _errors(e) for n, e in sorted(joint_err.items())},
        "by_person_views": {n: {"person_frames": len(r), "mpjpe_mm": float(np.mean([x[0] for x in r])),
                                "coverage": pct(sum(x[2] for x in r), sum(x[1] for x in r))}
                            for n, r in sorted(person_rows.items())},
        "single_view": {key: split(rows) for key, rows in single.items()},
    }


def format_by_views(scores: Mapping[str, Any]) -> str:
    """Markdown tables of ``score_by_views``."""
    def f(v: Any, digits: int = 1) -> str:
        return "-" if v is None or not np.isfinite(float(v)) else f"{float(v):.{digits}f}"

    c = scores["coverage"]
    lines = [f"coverage of true joints: {f(c['all_true_joints'])} % of {c['true_joints']} "
             f"({f(c['true_joints_detected'])} % of those at least one camera detects)", "",
             "| cameras detecting a true joint | true joints | returned % |", "| --- | --- | --- |"]
    lines += [f"| {n} | {v['true_joints']} | {f(v['coverage'])} |" for n, v in scores["by_true_joint_views"].items()]
    lines += ["", "| cameras an output joint was lifted from | joints | mean mm | median mm | p90 mm |",
              "| --- | --- | --- | --- | --- |"]
    lines += [f"| {n} | {v['joints']} | {f(v['mean_mm'])} | {f(v['median_mm'])} | {f(v['p90_mm'])} |"
              for n, v in scores["by_joint_views"].items()]
    lines += ["", "| cameras a person was lifted from | person-frames | MPJPE mm | coverage % |",
              "| --- | --- | --- | --- |"]
    lines += [f"| {n} | {v['person_frames']} | {f(v['mpjpe_mm'])} | {f(v['coverage'])} |"
              for n, v in scores["by_person_views"].items()]
    lines += ["", "| single-view persons | distance to the camera | person-frames | MPJPE mm |",
              "| --- | --- | --- | --- |"]
    for key, label in (("with_track", "with a multi-view track"), ("without_track", "without")):
        v = scores["single_view"][key]
        lines.append(f"| {label} | all | {v['person_frames']} | {f(v['mpjpe_mm'])} |")
        lines += [f"| | {b} | {x['person_frames']} | {f(x['mpjpe_mm'])} |" for b, x in v["by_distance"].items()]
    return "\n".join(lines)
