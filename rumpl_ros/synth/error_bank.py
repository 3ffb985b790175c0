"""An empirical 2D detector error bank fitted from MHP pairs, and a sampler for the batch generator.

The MHP generator (``rumpl mhp generate``, optional extra) renders posed bodies
and runs a real 2D estimator (MediaPipe) on them; this module turns its pairs
into a bank the lifter's on-the-fly generator draws from, so any number of
random rigs get the estimator's errors without rendering. It needs numpy only
(no anny, no mediapipe) and works in the main venv.

**What the bank holds**, per detected view (subsampled, seeded):

* the residual of every COCO-17 keypoint, ``(detection - true projection) / h``
  in image axes (u right, v down), with ``h`` the person's image height of
  :func:`~rumpl_ros.synth.noise.person_height_px` (posture independent); for a
  left/right swapped pair the residual is taken against the other side's truth;
* the detector's confidence (MediaPipe visibility);
* the left/right swap flag of each pair (``COCO17_LEFT_RIGHT_PAIRS``);
* the view bin (camera azimuth around the body in 8 bins of 45 degrees, 0 = in
  front; elevation below / above 15 degrees) and each keypoint's self-occlusion
  (the capsule test of :func:`~rumpl_ros.synth.noise.self_occlusion`, the same
  one the sampler evaluates on its own poses);
* per view bin, the detection rate and the median residual of each joint (the
  estimator's systematic offset from the 3D definition, ``bias``).

**Sampling** (:class:`BankErrorModel`, the interface of
:func:`~rumpl_ros.synth.noise.corrupt_keypoints`): each view of a batch draws
one bank view from its own view bin, so the errors of one view stay coherent
(common shift, swaps, hard views); a keypoint whose self-occlusion differs from
the drawn view's takes residual and confidence from another bank view of the
same bin, joint and occlusion state. The person is missed with the bin's miss
rate; keypoints whose true position is outside the image by more than
``frame_margin`` of ``h`` are dropped (as in the hand-made model).
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..skeleton import COCO17_LEFT_RIGHT_PAIRS, COCO17_NAMES, NUM_JOINTS
from .noise import (
    ErrorModelConfig,
    face_visibility_cos,
    joint_spread,
    person_height_m,
    person_height_px,
    self_occlusion,
)
from .scene import Rig, camera_centres

__all__ = [
    "AZIMUTH_BINS",
    "ELEVATION_EDGE_DEG",
    "OPENPOSE_BODY_CONF_QUANTILES",
    "BankErrorModel",
    "BankSamplerConfig",
    "ErrorBank",
    "bank_statistics",
    "default_bank_path",
    "fit_error_bank",
    "handmade_statistics",
    "load_error_bank",
    "save_error_bank",
    "view_bins",
]

#: Azimuth bins around the body (45 degrees each, bin 0 centred on the front).
AZIMUTH_BINS = 8
#: Elevation of the camera above the pelvis separating the two elevation bins, degrees.
ELEVATION_EDGE_DEG = 15.0
NUM_BINS = 2 * AZIMUTH_BINS
_PAIRS = np.asarray(COCO17_LEFT_RIGHT_PAIRS, dtype=np.intp)  # (8, 2)
#: Pairs whose swap counts as a limb swap in the statistics (elbows, wrists, knees, ankles).
_LIMB_PAIRS = tuple(k for k, (a, _b) in enumerate(COCO17_LEFT_RIGHT_PAIRS) if a in (7, 9, 13, 15))
_BODY = np.arange(5, NUM_JOINTS)
_BANK_VERSION = 1
#: The shipped bank, relative to the package's share directory (or the source checkout).
DEFAULT_BANK_RELATIVE = "resource/error_bank/mhp_bank.npz"


def default_bank_path() -> Path:
    """The shipped bank (``resource/error_bank/mhp_bank.npz``) of the install or the source checkout.

    Raises:
        FileNotFoundError: no shipped bank found.
    """
    from .. import resources

    candidates = []
    with contextlib.suppress(resources.ResourceNotFoundError):
        candidates.append(resources.share_directory() / DEFAULT_BANK_RELATIVE)
    candidates.append(Path(__file__).resolve().parents[2] / DEFAULT_BANK_RELATIVE)
    candidates = list(dict.fromkeys(candidates))
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f"error bank not found; searched: {', '.join(str(c) for c in candidates)}")


class ErrorBank(NamedTuple):
    """The fitted bank (``M`` views); see the module docstring.

    Attributes:
        residual: (M, 17, 2) float16 residual / person height, image axes.
        confidence: (M, 17) float16 detector confidence in [0, 1].
        swap: (M, 8) bool left/right pair swapped (``COCO17_LEFT_RIGHT_PAIRS`` order).
        view_bin: (M,) int16 view bin (``azimuth_bin + AZIMUTH_BINS * (elevation >= 15 deg)``).
        occluded: (M, 17) bool self-occlusion of each keypoint's true joint.
        detect_rate: (16,) float64 share of in-image views in which the person was detected, per bin.
        bias: (16, 17, 2) float64 median residual per bin and joint (fraction of ``h``).
        stats: summary statistics of all the fitted views (:func:`bank_statistics`).
        provenance: where the bank comes from (shards, seeds, versions, configuration).
    """

    residual: np.ndarray
    confidence: np.ndarray
    swap: np.ndarray
    view_bin: np.ndarray
    occluded: np.ndarray
    detect_rate: np.ndarray
    bias: np.ndarray
    stats: dict[str, Any]
    provenance: dict[str, Any]

    @property
    def num_views(self) -> int:
        return int(self.residual.shape[0])


# --------------------------------------------------------------------------- geometry shared by fit and sampler


def view_bins(joints_world: np.ndarray, camera_centre: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """View bin of each camera relative to each body.

    The body frame: left = shoulder and hip left-right sum, forward = left x up
    (REP-103), both horizontal; azimuth is that of the pelvis -> camera direction
    in it (0 in front, +90 on the person's left), elevation its angle above the
    horizontal plane.

    Args:
        joints_world: (..., 17, 3) poses, world metres.
        camera_centre: (..., 3) camera centres, world metres (broadcast against the poses).

    Returns:
        bins: (...) int in ``0..15``; azimuth_deg: (...) in (-180, 180]; elevation_deg: (...).
    """
    j = np.asarray(joints_world, dtype=np.float64)
    lateral = (j[..., 5, :] - j[..., 6, :]) + (j[..., 11, :] - j[..., 12, :])
    left = np.stack([lateral[..., 0], lateral[..., 1], np.zeros_like(lateral[..., 0])], axis=-1)
    left /= np.maximum(np.linalg.norm(left, axis=-1, keepdims=True), 1e-9)
    forward = np.stack([left[..., 1], -left[..., 0], np.zeros_like(left[..., 0])], axis=-1)  # left x up
    pelvis = 0.5 * (j[..., 11, :] + j[..., 12, :])
    d = np.asarray(camera_centre, dtype=np.float64) - pelvis
    az = np.degrees(np.arctan2(np.sum(d * left, axis=-1), np.sum(d * forward, axis=-1)))
    el = np.degrees(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))
    width = 360.0 / AZIMUTH_BINS
    az_bin = np.floor(((az + 0.5 * width) % 360.0) / width).astype(np.int64) % AZIMUTH_BINS
    bins = az_bin + AZIMUTH_BINS * (el >= ELEVATION_EDGE_DEG)
    return bins, az, el


def _single_view_rig(K: np.ndarray, R: np.ndarray, t: np.ndarray, wh: np.ndarray) -> Rig:
    n = K.shape[0]
    return Rig(K=K[:, None], R=R[:, None], t=t[:, None], image_wh=wh[:, None], view_mask=np.ones((n, 1), dtype=bool))


# --------------------------------------------------------------------------- fitting


def _swap_flags(det: np.ndarray, gt: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(n, 8) True where a pair's labels are crossed: crossing halves the pair's error and the sides are apart."""
    dl, dr = det[:, _PAIRS[:, 0]], det[:, _PAIRS[:, 1]]
    gl, gr = gt[:, _PAIRS[:, 0]], gt[:, _PAIRS[:, 1]]
    straight = np.linalg.norm(dl - gl, axis=-1) + np.linalg.norm(dr - gr, axis=-1)
    crossed = np.linalg.norm(dl - gr, axis=-1) + np.linalg.norm(dr - gl, axis=-1)
    apart = np.linalg.norm(gl - gr, axis=-1) > 0.05 * h[:, None]
    return (crossed < 0.5 * straight) & apart


class _Views(NamedTuple):
    """Geometry of the in-image views of some shards (``n`` views)."""

    pairs: Any  # ViewPairs restricted to these views
    joints: np.ndarray  # (n, 17, 3) ground truth, world metres
    rig: Rig  # (n, 1) cameras
    height_px: np.ndarray  # (n,)
    px: np.ndarray  # (n, 17, 2) true projections
    depth: np.ndarray  # (n, 17)
    occluded: np.ndarray  # (n, 17) capsule self-occlusion
    bins: np.ndarray  # (n,)
    azimuth: np.ndarray  # (n,) degrees
    elevation: np.ndarray  # (n,) degrees
    in_frame: np.ndarray  # (n, 17) true projection inside the image


def _views(pairs: Any, height_per_chain: float = 1.10) -> _Views:
    keep = np.flatnonzero(pairs.in_image)
    per_pose = ("joints_world", "phenotype", "trial", "frame")
    sub = pairs._replace(**{k: getattr(pairs, k)[keep] for k in pairs._fields if k not in per_pose})
    joints = sub.view_joints()
    rig = _single_view_rig(sub.K(), sub.R.astype(np.float64), sub.t.astype(np.float64), sub.image_wh.astype(np.float64))
    h = person_height_px(rig, joints, person_height_m(joints, height_per_chain))[:, 0]
    px, depth = sub.projections()
    occ = self_occlusion(rig, joints, px[:, None], depth[:, None])[:, 0]
    bins, az, el = view_bins(joints, camera_centres(rig)[:, 0])
    wh = sub.image_wh.astype(np.float64)[:, None, :]
    in_frame = np.all((px >= -0.5) & (px <= wh - 0.5), axis=-1)
    return _Views(sub, joints, rig, h, px, depth, occ, bins, az, el, in_frame)


def _measure(pairs: Any, height_per_chain: float = 1.10) -> dict[str, np.ndarray]:
    """Per-view quantities of the in-image views of a :class:`~rumpl_ros.mhp.shards.ViewPairs`."""
    g = _views(pairs, height_per_chain)
    sub, h, px, occ, bins, az, el, in_frame = (
        g.pairs, g.height_px, g.px, g.occluded, g.bins, g.azimuth, g.elevation, g.in_frame
    )
    keep = np.arange(len(h))
    det = sub.detections()
    detected = sub.detected & np.all(np.isfinite(det), axis=(1, 2))
    swap = np.zeros((len(keep), len(_PAIRS)), dtype=bool)
    swap[detected] = _swap_flags(det[detected], px[detected], h[detected])
    src = np.broadcast_to(np.arange(NUM_JOINTS), (len(keep), NUM_JOINTS)).copy()
    for k, (a, b) in enumerate(_PAIRS):
        src[swap[:, k], a], src[swap[:, k], b] = b, a
    gt_src = np.take_along_axis(px, src[..., None], axis=1)
    residual = (det - gt_src) / h[:, None, None]
    occ_src = np.take_along_axis(occ, src, axis=1)
    return {
        "residual": residual,
        "error": np.linalg.norm(det - px, axis=-1) / h[:, None],  # against the labelled joint (swaps count)
        "confidence": sub.confidence.astype(np.float64),
        "swap": swap,
        "occluded": occ_src,
        "bins": bins,
        "azimuth": az,
        "elevation": el,
        "detected": detected,
        "in_frame": in_frame,
        "height_px": h,
    }


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    if a.size < 3:
        return float("nan")
    ra = np.argsort(np.argsort(a)).astype(np.float64)
    rb = np.argsort(np.argsort(b)).astype(np.float64)
    return float(np.corrcoef(ra, rb)[0, 1])


def _finite(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64).ravel()
    return x[np.isfinite(x)]


def _median(x: np.ndarray) -> float:
    v = _finite(x)
    return float(np.median(v)) if v.size else float("nan")


def _quantile(x: np.ndarray, q: float) -> float:
    v = _finite(x)
    return float(np.quantile(v, q)) if v.size else float("nan")


def bank_statistics(m: dict[str, np.ndarray]) -> dict[str, Any]:
    """Summary of measured views (errors as fractions of the person height ``h``).

    Errors are those of keypoints whose true position is inside the image and
    that the detector reported, in views where it found the person. Keys:
    ``views_in_image``, ``detection_rate``, ``reported_rate`` (in-image
    keypoints reported in detected views), ``all_median`` / ``all_p90`` /
    ``all_gt10`` (all 17 keypoints), ``body_*`` (shoulders to ankles), per-joint
    medians and p90 (``joint_median``, ``joint_p90``), ``worst_joints``,
    ``limb_swap_view_rate`` (views with an elbow, wrist, knee or ankle pair
    crossed), ``any_swap_view_rate``, ``pair_swap_rate``, ``occluded_median`` /
    ``visible_median`` (body), ``occluded_share``, ``median_by_azimuth_bin``,
    ``confidence_quantiles`` (body: q01 q05 q10 q25 q50 q75 q90 q99),
    ``spearman_conf_error`` (body), ``detection_rate_by_azimuth_bin``.
    """
    det = m["detected"]
    in_frame = m["in_frame"][det]
    err = np.where(in_frame, m["error"][det], np.nan)
    occ = m["occluded"][det]
    conf = np.where(np.isfinite(err), m["confidence"][det], np.nan)
    body = err[:, _BODY]
    qs = (0.01, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99)
    jm = np.array([_median(err[:, j]) for j in range(NUM_JOINTS)])
    az_bin = m["bins"] % AZIMUTH_BINS
    occ_body = occ[:, _BODY]
    swap = m["swap"][det]
    fin = np.isfinite(body)
    ok_b, c_b = fin & np.isfinite(conf[:, _BODY]), conf[:, _BODY]
    stats: dict[str, Any] = {
        "views_in_image": int(det.size),
        "views_detected": int(det.sum()),
        "detection_rate": float(det.mean()) if det.size else float("nan"),
        "reported_rate": float(np.isfinite(err).sum() / max(in_frame.sum(), 1)),
        "all_median": _median(err),
        "all_p90": _quantile(err, 0.9),
        "all_gt10": float(np.mean(_finite(err) > 0.10)),
        "body_median": _median(body),
        "body_p90": _quantile(body, 0.9),
        "body_p99": _quantile(body, 0.99),
        "body_gt10": float(np.mean(_finite(body) > 0.10)),
        "joint_median": {n: float(v) for n, v in zip(COCO17_NAMES, jm, strict=True)},
        "joint_p90": {n: _quantile(err[:, j], 0.9) for j, n in enumerate(COCO17_NAMES)},
        "worst_joints": [COCO17_NAMES[i] for i in np.argsort(-np.nan_to_num(jm))[:4]],
        "limb_swap_view_rate": float(np.mean(np.any(swap[:, list(_LIMB_PAIRS)], axis=1))),
        "any_swap_view_rate": float(np.mean(np.any(swap, axis=1))),
        "pair_swap_rate": {
            f"{COCO17_NAMES[a]}/{COCO17_NAMES[b]}": float(np.mean(swap[:, k])) for k, (a, b) in enumerate(_PAIRS)
        },
        "occluded_share": float(np.mean(occ_body[fin])),
        "occluded_median": _median(body[occ_body & fin]),
        "visible_median": _median(body[~occ_body & fin]),
        "median_by_azimuth_bin": [_median(body[az_bin[det] == k]) for k in range(AZIMUTH_BINS)],
        "detection_rate_by_azimuth_bin": [
            float(det[az_bin == k].mean()) if np.any(az_bin == k) else float("nan") for k in range(AZIMUTH_BINS)
        ],
        "confidence_quantiles": [_quantile(c_b, q) for q in qs],
        "spearman_conf_error": _spearman(c_b[ok_b], body[ok_b]),
        "median_height_px": _median(m["height_px"]),
    }
    return stats


def fit_error_bank(
    shard_paths: Iterable[str | Path], *, seed: int = 0, max_views: int = 20000, height_per_chain: float = 1.10
) -> ErrorBank:
    """Fit the bank from MHP shards.

    Args:
        shard_paths: ``.npz`` shards of ``rumpl mhp generate``.
        seed: seed of the subsampling to ``max_views`` (the statistics use every view).
        max_views: most detected views kept in the bank.
        height_per_chain: body height per bone chain (as the error model's).

    Returns:
        The bank; a fixed seed and the same shards give the same bank.
    """
    from ..mhp.shards import load_shards

    paths = sorted(Path(p) for p in shard_paths)
    pairs, metas = load_shards(paths)
    m = _measure(pairs, height_per_chain)
    stats = bank_statistics(m)
    det = np.flatnonzero(m["detected"])
    rng = np.random.default_rng(seed)
    keep = np.sort(rng.choice(det, size=min(max_views, det.size), replace=False))
    bins = m["bins"]
    detect_rate = np.full(NUM_BINS, stats["detection_rate"])
    bias = np.zeros((NUM_BINS, NUM_JOINTS, 2))
    for k in range(NUM_BINS):
        in_bin = bins == k
        if in_bin.sum() >= 20:
            detect_rate[k] = m["detected"][in_bin].mean()
        rows = in_bin & m["detected"]
        if rows.sum() >= 20:
            bias[k] = np.median(m["residual"][rows], axis=0)
    provenance = {
        "bank_version": _BANK_VERSION,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "shards": [p.name for p in paths],
        "shard_seeds": sorted({int(x["seed"]) for x in metas}),
        "generator": metas[0].get("config") if metas else None,
        "versions": metas[0].get("versions") if metas else None,
        "subsample_seed": int(seed),
        "height_per_chain": float(height_per_chain),
        "detector": "mediapipe solutions.pose, model_complexity=1, person crop, BlazePose-33 -> COCO-17",
        "ground_truth": "anny cmu_mb body, COCO-17 vertex regressor (anny/data/keypoints/coco.pth)",
    }
    return ErrorBank(
        residual=m["residual"][keep].astype(np.float16),
        confidence=m["confidence"][keep].astype(np.float16),
        swap=m["swap"][keep],
        view_bin=bins[keep].astype(np.int16),
        occluded=m["occluded"][keep],
        detect_rate=detect_rate,
        bias=bias,
        stats=stats,
        provenance=provenance,
    )


def handmade_statistics(
    shard_paths: Iterable[str | Path], noise_cfg: Any = None, *, seed: int = 0, height_per_chain: float = 1.10
) -> dict[str, Any]:
    """:func:`bank_statistics` of the hand-made error model on the very views and ground truth of some shards.

    The hand-made model (``synth.noise``, default :class:`~rumpl_ros.synth.noise.ErrorModelConfig`)
    corrupts the exact projections of the shards' ground truth into the shards' cameras,
    and the result goes through the same measurement as the bank: a like-for-like comparison.
    """
    from ..mhp.shards import load_shards
    from .noise import ErrorModelConfig, corrupt_keypoints

    pairs, _ = load_shards(shard_paths)
    g = _views(pairs, height_per_chain)
    cfg = noise_cfg if noise_cfg is not None else ErrorModelConfig()
    n = len(g.height_px)
    pix, conf, details = corrupt_keypoints(
        np.random.default_rng(seed),
        g.px[:, None],
        g.depth[:, None],
        g.rig.image_wh,
        np.ones((n, 1), dtype=bool),
        g.joints,
        g.rig,
        cfg,
        return_details=True,
    )
    pix, conf, src = pix[:, 0], conf[:, 0], details.source[:, 0]
    swap = np.stack([src[:, a] == b for a, b in _PAIRS], axis=1)
    m = {
        "error": np.linalg.norm(pix - g.px, axis=-1) / g.height_px[:, None],
        "confidence": conf,
        "swap": swap,
        "occluded": details.occluded[:, 0],
        "bins": g.bins,
        "detected": np.any(np.isfinite(pix[..., 0]), axis=1),
        "in_frame": g.in_frame,
        "height_px": g.height_px,
    }
    return bank_statistics(m)


def save_error_bank(bank: ErrorBank, path: str | Path) -> Path:
    """Write the bank as a compressed ``.npz`` (statistics and provenance as JSON strings)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: getattr(bank, k) for k in ErrorBank._fields if k not in ("stats", "provenance")}
    np.savez_compressed(
        path,
        stats=np.str_(json.dumps(bank.stats, sort_keys=True)),
        provenance=np.str_(json.dumps(bank.provenance, sort_keys=True)),
        **arrays,
    )
    return path


def load_error_bank(path: str | Path) -> ErrorBank:
    """Read a bank written by :func:`save_error_bank`."""
    with np.load(path, allow_pickle=False) as npz:
        fields = {k: npz[k] for k in ErrorBank._fields if k not in ("stats", "provenance")}
        return ErrorBank(stats=json.loads(str(npz["stats"])), provenance=json.loads(str(npz["provenance"])), **fields)


# --------------------------------------------------------------------------- sampling


@dataclass(frozen=True)
class BankSamplerConfig:
    """Options of :class:`BankErrorModel`.

    Attributes:
        remove_bias: subtract the bank's per-bin, per-joint median residual (the
            estimator's systematic offset from the regressor's 3D definition,
            which another detector would not share); the spread, tails, swaps and
            correlations stay.
        frame_margin: keypoints whose true projection lies outside the image by
            more than this fraction of ``h`` are dropped.
        height_per_chain: body height per bone chain (``person_height_m``).
        confidence: ``openpose``: the bank's confidences (MediaPipe visibility,
            mostly near 1) are mapped, by rank with ties broken at random, onto
            the score distribution of real OpenPose body keypoints on the
            Pose2Sim demo (``OPENPOSE_BODY_CONF_QUANTILES``), so a lifter trained
            on the bank sees scores like the detectors it is deployed with; the
            ordering, hence the error-confidence correlation, is kept.
            ``detector``: the bank's own values.
        view_shift: per-axis std of an extra shift of all keypoints of a view, as a
            fraction of ``h`` (0: the bank as measured). Renders have perfect
            calibration and synchronisation; real rigs do not: the hand-made
            model's calibrated 0.0109 reproduces the real per-view common shift
            (docs/mhp.md compares both).
        hidden_face: ``handmade``: face keypoints turned away from the camera
            follow the hand-made model (back-face test of
            :func:`~rumpl_ros.synth.noise.face_visibility_cos`; dropped with
            probability ``0.60 s``, extra Gaussian error of ``8.5 s`` times the
            model's spread of that keypoint, confidence logit ``-2.6 s`` for
            hiddenness ``s``), as real OpenPose does; MediaPipe
            reports all 33 landmarks, hidden faces included, with small errors on
            the renders' featureless heads. ``bank``: keep the bank's.
    """

    remove_bias: bool = True
    confidence: str = "openpose"
    view_shift: float = 0.0
    hidden_face: str = "handmade"
    frame_margin: float = 0.03
    height_per_chain: float = 1.10

    def __post_init__(self) -> None:
        if self.hidden_face not in ("handmade", "bank"):
            raise ValueError(f"BankSamplerConfig.hidden_face: expected 'handmade' or 'bank', got {self.hidden_face!r}")
        if self.confidence not in ("openpose", "detector"):
            raise ValueError(
                f"BankSamplerConfig.confidence: expected 'openpose' or 'detector', got {self.confidence!r}"
            )


#: Real OpenPose BODY_25B body-keypoint scores on the Pose2Sim demo (docs/synthetic-data.md):
#: (cumulative probability, score); the ends (0 and 1) are extrapolated.
OPENPOSE_BODY_CONF_QUANTILES: tuple[tuple[float, float], ...] = (
    (0.0, 0.05),
    (0.01, 0.348),
    (0.05, 0.460),
    (0.10, 0.536),
    (0.25, 0.611),
    (0.50, 0.646),
    (0.75, 0.671),
    (0.90, 0.697),
    (0.99, 0.794),
    (1.0, 0.90),
)


class BankErrorModel:
    """Draws detector errors from an :class:`ErrorBank` (drop-in for ``corrupt_keypoints``).

    Args:
        bank: the bank, or a path to a bank file.
        cfg: sampler options.
    """

    def __init__(self, bank: ErrorBank | str | Path, cfg: BankSamplerConfig | None = None) -> None:
        self.bank = bank if isinstance(bank, ErrorBank) else load_error_bank(bank)
        self.cfg = cfg if cfg is not None else BankSamplerConfig()
        b = self.bank
        if b.num_views == 0:
            raise ValueError("error bank holds no view")
        residual = b.residual.astype(np.float32)
        if self.cfg.remove_bias:
            residual = residual - b.bias[b.view_bin.astype(np.intp)].astype(np.float32)
        self._residual = residual
        self._confidence = b.confidence.astype(np.float32)
        # Rank table of the float16 confidences (non-negative float16 order = bit-pattern order):
        # entries below each value and entries equal to it.
        bits = np.clip(b.confidence, 0, 1).astype(np.float16).ravel().view(np.uint16)
        self._conf_count = np.bincount(bits, minlength=1 << 16)
        self._conf_below = np.cumsum(self._conf_count) - self._conf_count
        self._conf_total = int(bits.size)
        # Views sorted by bin; bins without views borrow from the same azimuth at the other elevation, else all.
        order = np.argsort(b.view_bin, kind="stable")
        counts = np.bincount(b.view_bin, minlength=NUM_BINS)
        starts = np.r_[0, np.cumsum(counts)[:-1]]
        self._view_order, self._bin_start, self._bin_count = order, starts.copy(), counts.copy()
        for k in range(NUM_BINS):
            if counts[k] == 0:
                other = (k + AZIMUTH_BINS) % NUM_BINS
                if counts[other] > 0:
                    self._bin_start[k], self._bin_count[k] = starts[other], counts[other]
                else:
                    self._bin_start[k], self._bin_count[k] = 0, b.num_views  # the whole (bin-sorted) bank
        # Per (bin, joint, occluded) pools of views, for keypoints whose occlusion differs from the drawn view.
        key = (b.view_bin.astype(np.int64)[:, None] * NUM_JOINTS + np.arange(NUM_JOINTS)) * 2 + b.occluded
        flat_key = key.ravel()
        pool_order = np.argsort(flat_key, kind="stable")
        pool_counts = np.bincount(flat_key, minlength=NUM_BINS * NUM_JOINTS * 2)
        self._pool_view = (pool_order // NUM_JOINTS).astype(np.int64)
        self._pool_start = np.r_[0, np.cumsum(pool_counts)[:-1]]
        self._pool_count = pool_counts

    def corrupt(
        self,
        rng: np.random.Generator,
        pixels_true: np.ndarray,
        depth: np.ndarray,
        image_wh: np.ndarray,
        view_mask: np.ndarray,
        joints_world: np.ndarray,
        rig: Rig,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Detector output for exact projections (the arguments of ``corrupt_keypoints``, less ``cfg``).

        Returns:
            pixels: (B, V, 17, 2) float64, NaN where dropped.
            confidence: (B, V, 17) float64 in [0, 1], 0 where dropped.
        """
        px_true = np.asarray(pixels_true, dtype=np.float64)
        b, v = np.shape(view_mask)
        j = NUM_JOINTS
        if px_true.shape != (b, v, j, 2) or np.shape(depth) != (b, v, j) or np.shape(joints_world) != (b, j, 3):
            raise ValueError(
                f"pixels_true ({b}, {v}, {j}, 2), depth ({b}, {v}, {j}) and joints_world ({b}, {j}, 3) expected, got "
                f"{px_true.shape}, {np.shape(depth)} and {np.shape(joints_world)}"
            )
        vmask = np.asarray(view_mask, dtype=bool)
        joints = np.asarray(joints_world, dtype=np.float64)
        h = person_height_px(rig, joints, person_height_m(joints, self.cfg.height_per_chain))
        h = np.nan_to_num(h, nan=1.0)
        bins, _, _ = view_bins(joints[:, None], camera_centres(rig))  # (B, V)
        occluded = self_occlusion(rig, joints, px_true, depth)
        # One bank view per (b, v), from its bin.
        u = rng.random((b, v))
        count = self._bin_count[bins]
        pick = self._view_order[self._bin_start[bins] + np.minimum((u * count).astype(np.int64), count - 1)]
        res = self._residual[pick]  # (B, V, 17, 2)
        conf = self._confidence[pick]
        swap = self.bank.swap[pick]  # (B, V, 8)
        src = np.broadcast_to(np.arange(j), (b, v, j)).copy()
        for k, (a, c) in enumerate(_PAIRS):
            s = swap[..., k]
            src[s, a], src[s, c] = c, a
        occ_src = np.take_along_axis(occluded, src, axis=-1)
        # Keypoints whose occlusion state differs from the drawn view's: redraw from the matching pool.
        mismatch = occ_src != self.bank.occluded[pick]
        if mismatch.any():
            bi, vi, ji = np.nonzero(mismatch)
            key = (bins[bi, vi] * j + ji) * 2 + occ_src[bi, vi, ji]
            cnt = self._pool_count[key]
            has = cnt > 0
            bi, vi, ji, key, cnt = bi[has], vi[has], ji[has], key[has], cnt[has]
            r = np.minimum((rng.random(key.size) * cnt).astype(np.int64), cnt - 1)
            other = self._pool_view[self._pool_start[key] + r]
            res[bi, vi, ji] = self._residual[other, ji]
            conf[bi, vi, ji] = self._confidence[other, ji]
        px_src = np.take_along_axis(px_true, src[..., None], axis=2)
        pixels = px_src + res.astype(np.float64) * h[..., None, None]
        confidence = np.clip(conf.astype(np.float64), 0.0, 1.0)
        # Drop-outs: missed person (per bin), keypoints out of the frame, padded views.
        missed = rng.random((b, v)) >= self.bank.detect_rate[bins]
        wh = np.asarray(image_wh, dtype=np.float64)[:, :, None, :]
        margin = (self.cfg.frame_margin * h)[..., None, None]
        with np.errstate(invalid="ignore"):
            inside = (px_src >= -margin) & (px_src <= wh + margin)
        dropped = ~(inside[..., 0] & inside[..., 1]) | ~vmask[..., None] | missed[..., None]
        if self.cfg.confidence == "openpose":
            confidence = self._to_openpose(rng, confidence)
        if self.cfg.view_shift > 0:
            pixels += (self.cfg.view_shift * h)[..., None, None] * rng.standard_normal((b, v, 1, 2))
        if self.cfg.hidden_face == "handmade":
            dropped |= self._hide_faces(rng, rig, joints, res, h, pixels, confidence)
        pixels[dropped] = np.nan
        confidence[dropped] = 0.0
        return pixels, confidence

    def _hide_faces(
        self,
        rng: np.random.Generator,
        rig: Rig,
        joints: np.ndarray,
        res: np.ndarray,
        h: np.ndarray,
        pixels: np.ndarray,
        confidence: np.ndarray,
    ) -> np.ndarray:
        """Hand-made hidden-face behaviour on the face keypoints (in place); returns the extra drops (B, V, 17)."""
        hm = ErrorModelConfig()
        thr = np.asarray(hm.face_hidden_cos)
        s = np.clip((thr - face_visibility_cos(rig, joints)) / (thr + 1.0), 0.0, 1.0)  # (B, V, 5)
        # The hand-made model's extra spread of a hidden face keypoint, added to the bank's residual.
        std = hm.spread_scale * joint_spread(hm.sigma_exponent)[:5] * hm.face_hidden_scale * s * h[..., None]
        pixels[..., :5, :] += std[..., None] * rng.standard_normal((*s.shape, 2))
        c = np.clip(confidence[..., :5], 1e-6, 1 - 1e-6)
        confidence[..., :5] = 1.0 / (1.0 + np.exp(-(np.log(c / (1 - c)) + hm.face_hidden_logit * s)))
        drop = np.zeros(confidence.shape, dtype=bool)
        drop[..., :5] = rng.random(s.shape) < hm.face_hidden_drop_prob * s
        return drop

    def _to_openpose(self, rng: np.random.Generator, conf: np.ndarray) -> np.ndarray:
        """Map bank confidences onto the real OpenPose score distribution by rank (ties at random)."""
        bits = conf.astype(np.float16).view(np.uint16)  # the bank's own float16 values
        p = (self._conf_below[bits] + rng.random(conf.shape) * self._conf_count[bits]) / self._conf_total
        qs, scores = zip(*OPENPOSE_BODY_CONF_QUANTILES, strict=True)
        return np.interp(p, qs, scores)
