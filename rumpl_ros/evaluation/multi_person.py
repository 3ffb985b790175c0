"""Multi-person metrics: matching, per-person MPJPE, PCP, AP@mm, association precision/recall, id switches.

Conventions (as in ``rumpl_ros.evaluation.metrics``): poses are world metres, ``(P, J, 3)`` per frame
with NaN for joints a person does not have; a joint enters a distance only where both poses have it.
Reported errors and thresholds are millimetres; percentages are 0-100.
"""

from __future__ import annotations

import warnings
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from rumpl_ros.geometry import Camera, project_points_world
from rumpl_ros.skeleton import COCO17_BONES, COCO17_FLIP
from rumpl_ros.types import Detections2D

__all__ = [
    "AP_THRESHOLDS_MM",
    "DEFAULT_MAX_LABEL_ERROR",
    "DEFAULT_MAX_MATCH_DISTANCE_M",
    "LIMB_BONES",
    "AssociationCounts",
    "IdSwitches",
    "Matches",
    "association_counts",
    "average_precision",
    "ground_truth_groups",
    "id_switches",
    "match_people",
    "pairwise_mpjpe_m",
    "pcp",
    "person_scores",
]

#: Thresholds of the AP metrics, millimetres (multi-person CMU Panoptic convention).
AP_THRESHOLDS_MM: tuple[int, ...] = (25, 50, 100, 150)
#: Predicted and ground-truth people further apart than this (mean joint distance) are never matched, metres.
DEFAULT_MAX_MATCH_DISTANCE_M = 0.5
#: ``ground_truth_groups``: a detection belongs to a ground-truth person only when its median keypoint
#: distance to the person's projection is at most this fraction of the projection's size (bounding-box diagonal).
DEFAULT_MAX_LABEL_ERROR = 0.2
#: The limb bones of COCO-17 used by PCP: upper arms, forearms, thighs, shins (no face, no torso).
LIMB_BONES: tuple[tuple[int, int], ...] = tuple(
    b for b in COCO17_BONES if b in {(5, 7), (7, 9), (6, 8), (8, 10), (11, 13), (13, 15), (12, 14), (14, 16)}
)


def _poses(x: np.ndarray | Sequence, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        return a.reshape(0, 17 if a.ndim < 2 else a.shape[-2], 3)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (P, J, 3), got {a.shape}")
    return a


def pairwise_mpjpe_m(pred: np.ndarray, gt: np.ndarray, *, missing: str = "ignore") -> np.ndarray:
    """Mean joint distance between every predicted and every ground-truth person.

    Args:
        pred: (P, J, 3) predicted people, metres (NaN = joint missing).
        gt: (G, J, 3) ground-truth people, metres (NaN = joint missing).
        missing: ``"ignore"``: the mean over the joints both have; ``"fail"``: the mean over every joint
            the ground truth has, and a predicted person that lacks one of them is ``inf`` away from that
            ground-truth person (a pose with a joint missing is never a hit; see ``average_precision``).
    Returns:
        (P, G) mean Euclidean distance, metres; ``inf`` where they share no joint (or, with ``"fail"``,
        where the prediction lacks a true joint).
    """
    if missing not in ("ignore", "fail"):
        raise ValueError(f"missing must be 'ignore' or 'fail', got {missing!r}")
    pred, gt = _poses(pred, "pred"), _poses(gt, "gt")
    if pred.shape[1:] != gt.shape[1:] and pred.shape[0] and gt.shape[0]:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} must have the same joints")
    d = np.linalg.norm(pred[:, None] - gt[None], axis=-1)  # (P, G, J), NaN where either is missing
    ok = np.isfinite(d)
    n = ok.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(ok, d, 0.0).sum(-1) / n
    out = np.where(n > 0, mean, np.inf)
    if missing == "fail":
        lacks = (np.all(np.isfinite(gt), axis=-1)[None] & ~np.all(np.isfinite(pred), axis=-1)[:, None]).any(-1)
        out = np.where(lacks, np.inf, out)
    return out


class Matches(NamedTuple):
    """One frame's one-to-one matching of predicted to ground-truth people."""

    pred_index: np.ndarray  # (M,) int, into the predictions
    gt_index: np.ndarray  # (M,) int, into the ground truth
    mpjpe_mm: np.ndarray  # (M,) per-person MPJPE of each matched pair, millimetres


def match_people(
    pred: np.ndarray, gt: np.ndarray, max_distance_m: float = DEFAULT_MAX_MATCH_DISTANCE_M
) -> Matches:
    """Hungarian matching of predicted to ground-truth people on mean joint distance.

    Args:
        pred: (P, J, 3) predicted people, metres.
        gt: (G, J, 3) ground-truth people, metres.
        max_distance_m: pairs whose mean joint distance exceeds this (or that share no joint) stay unmatched.
    Returns:
        ``Matches``; its ``mpjpe_mm`` is the per-person MPJPE (millimetres) of the matched people.
    """
    cost = pairwise_mpjpe_m(pred, gt)
    if cost.size == 0:
        empty = np.zeros(0, dtype=int)
        return Matches(empty, empty, np.zeros(0))
    allowed = cost <= max_distance_m
    big = 1e6 * (1.0 + float(np.max(cost, where=np.isfinite(cost), initial=0.0)))
    rows, cols = linear_sum_assignment(np.where(allowed, cost, big))
    keep = allowed[rows, cols]
    rows, cols = rows[keep], cols[keep]
    return Matches(rows.astype(int), cols.astype(int), cost[rows, cols] * 1000.0)


def pcp(
    pred_frames: Iterable[np.ndarray],
    gt_frames: Iterable[np.ndarray],
    *,
    bones: Sequence[tuple[int, int]] = LIMB_BONES,
    factor: float = 0.5,
    max_distance_m: float = DEFAULT_MAX_MATCH_DISTANCE_M,
) -> float:
    """Percentage of correct parts over every ground-truth person of every frame (0-100).

    Each frame's people are matched with ``match_people``. A bone of a ground-truth person counts when
    the person has both endpoints; it is correct when its matched prediction has both endpoints and
    the mean of the two endpoint errors is at most ``factor`` x the ground-truth bone length. Bones of
    unmatched ground-truth people count as incorrect.

    Args:
        pred_frames: per frame, (P, J, 3) predicted people, metres.
        gt_frames: per frame, (G, J, 3) ground-truth people, metres.
        bones: (a, b) joint index pairs; default the COCO-17 limbs.
    Returns:
        PCP in percent; NaN when no ground-truth bone counts.
    """
    idx = np.asarray(bones, dtype=int).reshape(-1, 2)
    correct = total = 0
    for pred, gt in zip(pred_frames, gt_frames, strict=True):
        pred, gt = _poses(pred, "pred"), _poses(gt, "gt")
        if not gt.shape[0]:
            continue
        has = np.all(np.isfinite(gt), axis=-1)  # (G, J)
        counted = has[:, idx[:, 0]] & has[:, idx[:, 1]]  # (G, B)
        total += int(counted.sum())
        m = match_people(pred, gt, max_distance_m)
        if not len(m.gt_index):
            continue
        p, g = pred[m.pred_index], gt[m.gt_index]
        err = np.linalg.norm(p - g, axis=-1)  # (M, J), NaN where the prediction lacks the joint
        length = np.linalg.norm(g[:, idx[:, 0]] - g[:, idx[:, 1]], axis=-1)
        mean_err = 0.5 * (err[:, idx[:, 0]] + err[:, idx[:, 1]])
        with np.errstate(invalid="ignore"):
            ok = counted[m.gt_index] & (mean_err <= factor * length)
        correct += int(ok.sum())
    return 100.0 * correct / total if total else float("nan")


def person_scores(confidence: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Detection score of each predicted person: the mean confidence of its valid joints.

    Args:
        confidence: (P, J) per-joint confidence in [0, 1].
        valid: (P, J) bool, joints that count (default: all).
    Returns:
        (P,) scores in [0, 1] (0 for a person without valid joints).
    """
    c = np.asarray(confidence, dtype=np.float64)
    v = np.ones(c.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    n = v.sum(-1)
    return np.where(n > 0, np.where(v, c, 0.0).sum(-1) / np.maximum(n, 1), 0.0)


def _voc_ap(tp: np.ndarray, num_gt: int) -> float:
    """Area under the precision-recall curve, all-points interpolated (VOC 2010+); ``tp`` in score order."""
    if num_gt == 0:
        return float("nan")
    ctp = np.cumsum(tp)
    recall = ctp / num_gt
    precision = ctp / np.arange(1, len(tp) + 1)
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]  # precision envelope: max precision at any higher recall
    step = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[step + 1] - mrec[step]) * mpre[step + 1]))


def average_precision(
    pred_frames: Iterable[np.ndarray],
    score_frames: Iterable[np.ndarray],
    gt_frames: Iterable[np.ndarray],
    thresholds_mm: Sequence[float] = AP_THRESHOLDS_MM,
    *,
    missing: str = "ignore",
) -> dict[str, float]:
    """Average precision of 3D person detection at MPJPE thresholds, in percent (0-100).

    All predictions of all frames are taken in decreasing score order (stable for ties). A prediction
    is a true positive at threshold ``t`` when, among the ground-truth people of its frame not yet taken
    by a higher-scored prediction, the one with the smallest MPJPE to it is below ``t`` mm; that person
    is then taken. Otherwise it is a false positive. AP is the area under the precision-recall curve
    with all-points interpolation (PASCAL VOC 2010+), recall over every ground-truth person.

    The MPJPE is ``pairwise_mpjpe_m(..., missing=missing)``. With ``"ignore"`` it is over the joints
    both have, which favours a method that returns only its easy joints (a triangulation has none for
    joints seen by one camera). With ``"fail"`` it is over every true joint, as in the CMU Panoptic
    protocol where every method returns full poses, and a prediction that lacks a true joint is a false
    positive at every threshold. Compare methods that return different joints with ``"fail"``.

    Args:
        pred_frames: per frame, (P, J, 3) predicted people, metres.
        score_frames: per frame, (P,) scores (e.g. ``person_scores``).
        gt_frames: per frame, (G, J, 3) ground-truth people, metres.
        thresholds_mm: MPJPE thresholds, millimetres.
        missing: ``"ignore"`` or ``"fail"``, how joints the prediction lacks count (above).
    Returns:
        ``{"ap25": ..., "ap50": ..., ...}`` (keys ``f"ap{t:g}"``); NaN when there is no ground truth.
    """
    dists: list[np.ndarray] = []
    scores: list[np.ndarray] = []
    frame_of: list[np.ndarray] = []
    num_gt = 0
    for f, (pred, score, gt) in enumerate(zip(pred_frames, score_frames, gt_frames, strict=True)):
        d = pairwise_mpjpe_m(pred, gt, missing=missing) * 1000.0
        s = np.asarray(score, dtype=np.float64).reshape(-1)
        if s.shape[0] != d.shape[0]:
            raise ValueError(f"frame {f}: {d.shape[0]} predictions but {s.shape[0]} scores")
        dists.append(d)
        scores.append(s)
        frame_of.append(np.full(len(s), f))
        num_gt += d.shape[1]
    all_scores = np.concatenate(scores) if scores else np.zeros(0)
    frames = np.concatenate(frame_of) if frame_of else np.zeros(0, dtype=int)
    local = np.concatenate([np.arange(len(s)) for s in scores]) if scores else np.zeros(0, dtype=int)
    order = np.argsort(-all_scores, kind="stable")
    out: dict[str, float] = {}
    for t in thresholds_mm:
        taken = [np.zeros(d.shape[1], dtype=bool) for d in dists]
        tp = np.zeros(len(order))
        for k, i in enumerate(order):
            f, p = frames[i], local[i]
            row = np.where(taken[f], np.inf, dists[f][p])
            g = int(np.argmin(row)) if row.size else -1
            if g >= 0 and row[g] < t:
                taken[f][g] = True
                tp[k] = 1.0
        out[f"ap{t:g}"] = 100.0 * _voc_ap(tp, num_gt)
    return out


def _pairs(groups: Iterable[Mapping[Hashable, int] | Iterable[Hashable]]) -> set[frozenset]:
    out: set[frozenset] = set()
    for g in groups:
        members = list(g.items()) if isinstance(g, Mapping) else list(g)
        out.update(frozenset(p) for p in combinations(members, 2) if p[0] != p[1])
    return out


@dataclass(frozen=True)
class AssociationCounts:
    """Same-person pairs of detections: correct, predicted and ground-truth counts (add frames with ``+``)."""

    true_positive: int = 0
    predicted: int = 0
    ground_truth: int = 0

    def __add__(self, other: AssociationCounts) -> AssociationCounts:
        return AssociationCounts(self.true_positive + other.true_positive, self.predicted + other.predicted,
                                 self.ground_truth + other.ground_truth)

    @property
    def precision(self) -> float:
        """Fraction of predicted same-person pairs that are correct (NaN with none predicted)."""
        return self.true_positive / self.predicted if self.predicted else float("nan")

    @property
    def recall(self) -> float:
        """Fraction of ground-truth same-person pairs that were predicted (NaN with none to find)."""
        return self.true_positive / self.ground_truth if self.ground_truth else float("nan")

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r > 0 else (0.0 if np.isfinite(p + r) else float("nan"))


def association_counts(
    pred_groups: Iterable[Mapping[Hashable, int] | Iterable[Hashable]],
    gt_groups: Iterable[Mapping[Hashable, int] | Iterable[Hashable]],
) -> AssociationCounts:
    """Pairwise association precision/recall counts of one frame.

    A group is one person: either a mapping camera -> detection index (like ``Association.members``)
    or an iterable of ``(camera, detection index)`` items. Every unordered pair of members of one group
    is a same-person pair; a predicted pair is correct when the same pair is in one ground-truth group.
    False detections belong to no ground-truth group, so any pair with one is wrong.

    Returns:
        ``AssociationCounts`` (``.precision``, ``.recall``, ``.f1`` in [0, 1]; sum frames with ``+``).
    """
    pred, gt = _pairs(pred_groups), _pairs(gt_groups)
    return AssociationCounts(len(pred & gt), len(pred), len(gt))


class IdSwitches(NamedTuple):
    """Identity switches of a sequence."""

    switches: int
    matched_person_frames: int  # ground-truth person-frames matched to a tracked prediction

    @property
    def per_1000(self) -> float:
        """Switches per 1,000 matched person-frames (NaN with none matched)."""
        return 1000.0 * self.switches / self.matched_person_frames if self.matched_person_frames else float("nan")


def id_switches(
    pred_frames: Iterable[np.ndarray],
    pred_ids: Iterable[Sequence[int]],
    gt_frames: Iterable[np.ndarray],
    gt_ids: Iterable[Sequence[Hashable]],
    max_distance_m: float = DEFAULT_MAX_MATCH_DISTANCE_M,
) -> IdSwitches:
    """Count track id switches over a sequence.

    Per frame, predictions with a track id (``>= 0``; ``-1`` = untracked, ignored) are matched to the
    ground truth with ``match_people``. A switch is counted each time a ground-truth person's matched
    track id differs from the id it was last matched to; frames where it is unmatched are skipped (they
    neither count nor reset). So two people exchanging ids mid-sequence is 2 switches (one each), and
    one person whose id changes and later changes back is 2 as well.

    Args:
        pred_frames: per frame, (P, J, 3) predicted people, metres.
        pred_ids: per frame, (P,) track ids.
        gt_frames: per frame, (G, J, 3) ground-truth people, metres.
        gt_ids: per frame, (G,) ground-truth identities (any hashable).
    Returns:
        ``IdSwitches`` (count and matched person-frames; ``.per_1000``).
    """
    last: dict[Hashable, int] = {}
    switches = matched = 0
    for pred, pids, gt, gids in zip(pred_frames, pred_ids, gt_frames, gt_ids, strict=True):
        pred, gt = _poses(pred, "pred"), _poses(gt, "gt")
        pids = np.asarray(pids, dtype=int).reshape(-1)
        gids = list(gids)
        if len(pids) != pred.shape[0] or len(gids) != gt.shape[0]:
            raise ValueError("each frame needs one id per predicted and per ground-truth person")
        tracked = np.flatnonzero(pids >= 0)
        m = match_people(pred[tracked], gt, max_distance_m)
        for p, g in zip(m.pred_index, m.gt_index, strict=True):
            tid, who = int(pids[tracked[p]]), gids[g]
            matched += 1
            if who in last and last[who] != tid:
                switches += 1
            last[who] = tid
    return IdSwitches(switches, matched)


def ground_truth_groups(
    views: Mapping[str, Detections2D],
    cameras: Mapping[str, Camera],
    gt: np.ndarray,
    *,
    min_keypoints: int = 3,
    max_error: float = DEFAULT_MAX_LABEL_ERROR,
) -> list[dict[str, int]]:
    """Which 2D detection of each view shows which ground-truth person, found by projecting the ground truth.

    For bags that carry 3D ground truth but no per-detection labels (any bag, not only synthetic ones).
    Per camera, each ground-truth person is projected into the raw image (lens distortion included); the
    cost of (detection, person) is the median, over the joints the detection has and the person projects
    in front of the camera, of the pixel distance, divided by the size of the person's projection (the
    diagonal of its bounding box, pixels). The left/right mirrored detection is tried too (a swapped
    detection is still that person) and the smaller cost kept. Detections and people are then paired by
    the Hungarian method; pairs above ``max_error`` stay unpaired (false detections, people the camera
    does not see). Detections with fewer than ``min_keypoints`` keypoints are not labelled (the association
    ignores them as well).

    Args:
        views: camera name -> detections of one set (pixels, confidence 0 = missing).
        cameras: camera name -> calibrated camera; views without one are skipped.
        gt: (G, 17, 3) ground-truth people of the set's instant, world metres (NaN = joint unknown).
        min_keypoints: keypoints (confidence > 0) a detection needs to be labelled.
        max_error: largest median keypoint error of a pairing, as a fraction of the projection size.

    Returns:
        One dict per ground-truth person (same order as ``gt``): camera -> detection index.
    """
    gt = _poses(gt, "gt")
    out: list[dict[str, int]] = [{} for _ in range(gt.shape[0])]
    if not gt.shape[0]:
        return out
    flip = np.asarray(COCO17_FLIP)
    for name, det in views.items():
        cam = cameras.get(name)
        if cam is None or det.num_persons == 0:
            continue
        proj, depth = project_points_world(cam, gt)  # (G, 17, 2), (G, 17)
        proj = np.where((depth > 0)[..., None], proj, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a person wholly behind the camera: NaN size
            size = np.linalg.norm(np.nanmax(proj, axis=1) - np.nanmin(proj, axis=1), axis=-1)  # (G,)
        has = det.confidence > 0  # (D, 17)
        usable = has.sum(axis=1) >= min_keypoints
        px = np.where(has[..., None], det.pixels, np.nan)
        cost = np.full((det.num_persons, gt.shape[0]), np.inf)
        for variant in (px, px[:, flip]):
            d = np.linalg.norm(variant[:, None] - proj[None], axis=-1)  # (D, G, 17)
            ok = np.isfinite(d)
            # median over the usable joints: sort with the unusable ones (inf) last, take the middle of the rest
            n_ok = ok.sum(-1)
            srt = np.sort(np.where(ok, d, np.inf), axis=-1)
            lo = np.take_along_axis(srt, np.maximum((n_ok - 1) // 2, 0)[..., None], -1)[..., 0]
            hi = np.take_along_axis(srt, np.maximum(n_ok // 2, 0)[..., None], -1)[..., 0]
            with np.errstate(invalid="ignore"):
                med = np.where(n_ok >= min_keypoints, 0.5 * (lo + hi), np.inf)
                rel = med / size[None]
            cost = np.fmin(cost, np.where(np.isfinite(rel), rel, np.inf))
        cost[~usable] = np.inf
        allowed = cost <= max_error
        if not allowed.any():
            continue
        rows, cols = linear_sum_assignment(np.where(allowed, cost, 1e6))
        for r, c in zip(rows, cols, strict=True):
            if allowed[r, c]:
                out[c][name] = int(r)
    return out
