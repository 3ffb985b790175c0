"""A 2D keypoint detector error model calibrated on real OpenPose detections.

Turns the exact projections of a 3D pose into what a 2D detector reports:
noisy pixels, missing keypoints and confidences. Vectorised over ``(B, V, J)``
and driven by a caller-owned ``numpy.random.Generator``.

Components (each documented, with its calibration, in ``docs/synthetic-data.md``):

* **Scale.** Errors are relative to the person's height in the image,
  ``h_px = f * H / z`` (``f`` focal length in pixels, ``H`` body height from
  the pose's bone lengths, ``z`` optical depth of the body centre), so they
  do not depend on the image resolution or the camera distance.
* **Spread.** Per joint, the COCO keypoint sigmas (the face is pinpointed
  better than the hips) times one global factor, plus a small pixel floor.
* **Per-view shift** of the whole skeleton (calibration, synchronisation,
  detector bias), the largest component of the real residuals.
* **Heavy tails.** A log-normal scale per view (some views are harder) and
  per keypoint (scale mixture), and a small fraction of gross outliers.
* **Left/right swaps** of a whole limb or of the whole body in a view.
* **Drop-outs.** Face keypoints turned away from the camera (back-face test
  on the head) and keypoints outside the image (beyond a small margin).
  Self-occluded body keypoints are, like a real detector's, mostly still
  reported, with a larger error and a lower confidence.
* **Confidence** from the latent difficulty of each keypoint (so it
  anticorrelates with the error), matched to the real score distribution.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..skeleton import COCO17_FLIP, NUM_JOINTS
from .scene import Rig, camera_centres

__all__ = [
    "COCO_SIGMAS",
    "REAL_OPENPOSE_STATS",
    "CorruptionDetails",
    "ErrorModelConfig",
    "corrupt_keypoints",
    "face_visibility_cos",
    "joint_spread",
    "person_height_m",
    "person_height_px",
    "self_occlusion",
    "truncate_views",
]

#: COCO keypoint OKS sigmas, COCO-17 order (Ronchi & Perona; cocoapi).
COCO_SIGMAS: np.ndarray = np.array(
    [
        0.026,
        0.025,
        0.025,
        0.035,
        0.035,
        0.079,
        0.079,
        0.072,
        0.072,
        0.062,
        0.062,
        0.107,
        0.107,
        0.087,
        0.087,
        0.089,
        0.089,
    ]
)
COCO_SIGMAS.setflags(write=False)

#: Real OpenPose (BODY_25B) statistics measured on the Pose2Sim demo (4 cameras,
#: 100 frames, ``scripts/calibrate_error_model.py``): residuals of the detections
#: against the reprojection of their confidence-weighted 4-view DLT, as a
#: fraction of the person's image height, and the detector's scores. ``body`` =
#: shoulders to ankles, ``all`` adds the face keypoints.
REAL_OPENPOSE_STATS: dict[str, float] = {
    "all_median": 0.0149,
    "all_p90": 0.0342,
    "all_gt10": 0.0083,
    "body_median": 0.0166,
    "body_p90": 0.0324,
    "body_p99": 0.0537,
    "body_gt10": 0.0067,
    "body_conf_q10": 0.536,
    "body_conf_q50": 0.646,
    "body_conf_q90": 0.697,
    "body_spearman": -0.070,
}

_SIGMA_REF = 0.079  # COCO sigma of the shoulders
_FACE = np.arange(5)
_BODY = np.arange(5, NUM_JOINTS)

#: Limb chains swapped together, as (left joints, right joints).
_LIMB_SWAPS: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...] = (
    ((7, 9), (8, 10)),  # forearms: elbows and wrists
    ((13, 15), (14, 16)),  # shins: knees and ankles
    ((9,), (10,)),  # wrists
    ((15,), (16,)),  # ankles
)

#: Body occluders: (joint a, joint b, radius m); -1 stands for a synthetic point
#: (torso: pelvis -> neck; head: ear midpoint, a sphere).
_CAPSULES: tuple[tuple[str, int, int, float], ...] = (
    ("torso", -1, -1, 0.15),
    ("head", -1, -1, 0.10),
    ("l_upper_arm", 5, 7, 0.05),
    ("r_upper_arm", 6, 8, 0.05),
    ("l_forearm", 7, 9, 0.04),
    ("r_forearm", 8, 10, 0.04),
    ("l_thigh", 11, 13, 0.07),
    ("r_thigh", 12, 14, 0.07),
    ("l_shin", 13, 15, 0.05),
    ("r_shin", 14, 16, 0.05),
)


@dataclass(frozen=True)
class ErrorModelConfig:
    """Parameters of the 2D error model (defaults calibrated, see ``docs/synthetic-data.md``).

    Lengths are relative to the person's image height ``h_px`` unless stated;
    confidences are modelled as logits (``conf = sigmoid(logit)``).

    Attributes:
        spread_scale: per-axis error std of a joint with the COCO sigma of a
            shoulder (0.079), as a fraction of ``h_px``, before the scale factors.
        sigma_exponent: joint ``j`` gets ``spread_scale * (COCO_SIGMAS[j] /
            0.079) ** sigma_exponent``; 1 keeps the COCO ratios between joints,
            0 makes all joints alike.
        pixel_floor_px: per-axis std added in quadrature, pixels (detector
            resolution limit on small persons).
        view_shift: per-axis std of a per-view shift of all keypoints together
            (fraction of ``h_px``), the largest single component of the real
            residuals (calibration, synchronisation and detector bias).
        view_shift_deg: per-axis std of an additional per-view shift given as an
            angle (pixels ``f * tan``), i.e. extrinsic calibration error that
            grows with the camera distance; 0 in the calibrated model (the demo
            covers 2.4-4.1 m only, so ``view_shift`` carries it), a knob for
            robustness to worse calibrations.
        view_log_std: std of the log of a per-view error scale (hard views);
            uniform in log space, so no view is arbitrarily bad.
        joint_log_std: std of the log of a per-keypoint error scale (heavy tail).
        outlier_prob: probability that a keypoint is a gross outlier.
        outlier_range: log-uniform range of an outlier's displacement.
        body_swap_prob: per view, probability of a whole-body left/right swap.
        limb_swap_prob: per view and limb chain, probability of a left/right swap.
        occluded_scale: error multiplier of a self-occluded body keypoint.
        occluded_drop_prob: probability that a self-occluded body keypoint is dropped.
        occlusion_margin_m: a body keypoint is occluded when a body part lies in
            front of it (on its pixel) by more than this, metres.
        face_hidden_cos: per face keypoint (nose, eyes, ears), the cosine of the
            back-face test (:func:`face_visibility_cos`) below which it starts
            to be hidden; hiddenness ``s`` rises linearly to 1 at cosine -1.
        face_hidden_drop_prob: a hidden face keypoint is dropped with
            probability ``s * face_hidden_drop_prob``.
        face_hidden_scale: its error is multiplied by ``1 + s * face_hidden_scale``.
        face_hidden_logit: its confidence logit is shifted by ``s * face_hidden_logit``.
        frame_margin: keypoints whose true projection is outside the image by
            more than this (fraction of ``h_px``) are dropped; closer ones are
            kept, like a detector that still places a cut-off wrist near the
            border. Gross outliers are clamped to the image plus this margin.
        random_drop_prob: drop probability of any keypoint (missed detection).
        view_drop_prob: probability that the person is not detected at all in a view.
        truncation_prob: per view, probability that the person straddles an image border
            (walking into or out of the view): the keypoints beyond a cut across the
            person's image extent are dropped as out of frame (``truncate_views``).
            0 in the calibrated model (its cameras frame the person); the one-view
            refiner and the uncertainty head are fitted with it on.
        conf_logit_mean: per COCO joint mean of the confidence logit.
        conf_difficulty_slope: the logit drops by this per unit of the log error
            scale (per-view and per-keypoint factors): confidence anticorrelates
            with the error.
        conf_logit_std: scale of the logistic logit noise (heavier tails than a
            Gaussian, both ways, like the real scores).
        conf_logit_tail: mean of an exponential subtracted from the logit (the
            long low-confidence tail of real scores).
        conf_occluded_logit: logit shift of a self-occluded body keypoint.
        conf_outlier_logit: (mean, std) of a gross outlier's logit.
        height_per_chain: body height = this * bone chain length (see
            :func:`person_height_m`), so ``h_px`` holds for any posture.
    """

    spread_scale: float = 0.01018
    sigma_exponent: float = 0.7898
    pixel_floor_px: float = 1.0
    view_shift: float = 0.01092
    view_shift_deg: float = 0.0
    view_log_std: float = 0.2632
    joint_log_std: float = 0.1646
    outlier_prob: float = 0.006071
    outlier_range: tuple[float, float] = (0.1, 0.5)
    body_swap_prob: float = 0.001
    limb_swap_prob: float = 0.001
    occluded_scale: float = 1.363
    occluded_drop_prob: float = 0.01
    occlusion_margin_m: float = 0.05
    face_hidden_cos: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, -0.4, -0.4)
    face_hidden_drop_prob: float = 0.601
    face_hidden_scale: float = 8.525
    face_hidden_logit: float = -2.629
    frame_margin: float = 0.03
    random_drop_prob: float = 0.001
    view_drop_prob: float = 0.0025
    truncation_prob: float = 0.0
    conf_logit_mean: tuple[float, ...] = (0.4858,) * 5 + (0.8261,) * 12
    conf_difficulty_slope: float = 0.07435
    conf_logit_std: float = 0.1175
    conf_logit_tail: float = 0.262
    conf_occluded_logit: float = -0.1002
    conf_outlier_logit: tuple[float, float] = (-1.4, 0.6)
    height_per_chain: float = 1.10

    def __post_init__(self) -> None:
        if len(self.face_hidden_cos) != 5:
            raise ValueError(f"ErrorModelConfig.face_hidden_cos: expected 5 values, got {len(self.face_hidden_cos)}")
        if len(self.conf_logit_mean) != NUM_JOINTS:
            raise ValueError(
                f"ErrorModelConfig.conf_logit_mean: expected {NUM_JOINTS} values, got {len(self.conf_logit_mean)}"
            )
        probs = (
            "outlier_prob",
            "body_swap_prob",
            "limb_swap_prob",
            "occluded_drop_prob",
            "face_hidden_drop_prob",
            "random_drop_prob",
            "view_drop_prob",
            "truncation_prob",
        )
        for name in probs:
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"ErrorModelConfig.{name} must be a probability in [0, 1], got {p}")
        lo, hi = self.outlier_range
        if not 0 < lo <= hi:
            raise ValueError(f"ErrorModelConfig.outlier_range: expected 0 < low <= high, got {self.outlier_range}")

    @classmethod
    def noise_free(cls) -> ErrorModelConfig:
        """Exact projections: no pixel error, swaps or random drop-outs (out-of-frame keypoints still drop).

        The paper's scenario B (projected 2D without estimator noise); confidences
        keep their calibrated distribution.
        """
        return cls(
            spread_scale=0.0,
            pixel_floor_px=0.0,
            view_shift=0.0,
            view_shift_deg=0.0,
            outlier_prob=0.0,
            body_swap_prob=0.0,
            limb_swap_prob=0.0,
            occluded_scale=1.0,
            occluded_drop_prob=0.0,
            face_hidden_drop_prob=0.0,
            face_hidden_scale=0.0,
            random_drop_prob=0.0,
            view_drop_prob=0.0,
        )


class CorruptionDetails(NamedTuple):
    """What :func:`corrupt_keypoints` did to each keypoint (for tests and calibration).

    Attributes:
        height_px: (B, V) person height in the image, pixels.
        source: (B, V, J) index of the true joint whose image position was
            reported for joint ``j`` (``j`` itself unless swapped).
        outlier: (B, V, J) gross outliers.
        occluded: (B, V, J) self-occluded body keypoints.
        face_hidden: (B, V, J) hiddenness ``s`` in [0, 1] of face keypoints (0 for the body).
        out_of_frame: (B, V, J) dropped for being outside the image.
        dropped: (B, V, J) missing in the output, any reason (padded views included).
        error_scale: (B, V, J) latent per-axis error std, fraction of ``height_px``.
    """

    height_px: np.ndarray
    source: np.ndarray
    outlier: np.ndarray
    occluded: np.ndarray
    face_hidden: np.ndarray
    out_of_frame: np.ndarray
    dropped: np.ndarray
    error_scale: np.ndarray


def joint_spread(sigma_exponent: float = 1.0) -> np.ndarray:
    """(17,) relative per-joint error spread, ``(COCO_SIGMAS / 0.079) ** sigma_exponent`` (shoulders = 1)."""
    return (COCO_SIGMAS / _SIGMA_REF) ** sigma_exponent


def _mid(joints: np.ndarray, a: int, b: int) -> np.ndarray:
    return 0.5 * (joints[..., a, :] + joints[..., b, :])


def person_height_m(joints_world: np.ndarray, height_per_chain: float = 1.10) -> np.ndarray:
    """(B,) body height estimate from bone lengths (posture independent), metres.

    ``H = height_per_chain * (mean shin + mean thigh + |pelvis - neck| + |neck - nose|)``
    with neck = shoulder midpoint; 1.10 maps the chain of the Pose2Sim demo
    subject (1.56 m) to the subject's 1.72 m.

    Args:
        joints_world: (B, 17, 3) poses, metres.
    """
    j = np.asarray(joints_world, dtype=np.float64)

    def length(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.linalg.norm(a - b, axis=-1)

    shin = 0.5 * (length(j[:, 15], j[:, 13]) + length(j[:, 16], j[:, 14]))
    thigh = 0.5 * (length(j[:, 13], j[:, 11]) + length(j[:, 14], j[:, 12]))
    neck = _mid(j, 5, 6)
    chain = shin + thigh + length(_mid(j, 11, 12), neck) + length(neck, j[:, 0])
    return height_per_chain * chain


def person_height_px(rig: Rig, joints_world: np.ndarray, height_m: np.ndarray) -> np.ndarray:
    """(B, V) person height in each image, ``f * H / z_centre``, pixels (NaN behind the camera).

    Args:
        rig: the cameras.
        joints_world: (B, 17, 3) poses, metres.
        height_m: (B,) body heights, metres.
    """
    centre = np.mean(joints_world, axis=1)
    z = np.einsum("bvk,bk->bv", rig.R[:, :, 2, :], centre) + rig.t[:, :, 2]
    f = 0.5 * (rig.K[..., 0, 0] + rig.K[..., 1, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(z > 1e-6, f * height_m[:, None] / z, np.nan)


def face_visibility_cos(rig: Rig, joints_world: np.ndarray) -> np.ndarray:
    """(B, V, 5) back-face test of the face keypoints (nose, eyes, ears).

    Cosine between the outward direction (ear midpoint -> keypoint) and the
    direction from the keypoint to the camera: 1 faces the camera, -1 faces away.
    """
    face = joints_world[:, :5, :]
    normal = face - _mid(joints_world, 3, 4)[:, None, :]
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-9)
    centres = camera_centres(rig)
    dot = np.zeros((*rig.view_mask.shape, 5))
    sq = np.zeros_like(dot)
    for k in range(3):  # per component on (B, V, 5): avoids reductions over a length-3 axis
        to_cam = centres[:, :, None, k] - face[:, None, :, k]
        dot += to_cam * normal[:, None, :, k]
        sq += to_cam * to_cam
    return dot / np.maximum(np.sqrt(sq), 1e-9)


def self_occlusion(
    rig: Rig, joints_world: np.ndarray, pixels: np.ndarray, depth: np.ndarray, margin_m: float = 0.05
) -> np.ndarray:
    """(B, V, 17) True where a body keypoint is hidden behind another body part.

    Body parts are capsules (torso pelvis -> neck, limb segments) and a head
    sphere. A keypoint is occluded when its pixel falls inside a part's image
    footprint (radius projected at the part's depth) and the part's axis, at the
    closest point, is nearer to the camera than the keypoint by more than
    ``margin_m``. Parts touching the keypoint (its own bones) are skipped. Face
    keypoints are handled by :func:`face_visibility_cos` and never flagged here.
    The test runs in the image, in float32: part axes join the projections of
    their end joints (pelvis, neck and head centre as midpoints of projections,
    a negligible perspective approximation).

    Args:
        rig: the cameras (focal lengths and view mask).
        joints_world: (B, 17, 3) poses, metres (only its shape is checked; the
            geometry is in ``pixels`` and ``depth``).
        pixels: (B, V, 17, 2) exact projections, pixels.
        depth: (B, V, 17) optical depth of each joint, metres.
        margin_m: depth margin, metres.
    """
    b, v = rig.view_mask.shape
    if np.shape(pixels) != (b, v, NUM_JOINTS, 2) or np.shape(depth) != (b, v, NUM_JOINTS):
        raise ValueError(
            f"pixels ({b}, {v}, {NUM_JOINTS}, 2) and depth ({b}, {v}, {NUM_JOINTS}) expected, "
            f"got {np.shape(pixels)} and {np.shape(depth)}"
        )
    if np.shape(joints_world) != (b, NUM_JOINTS, 3):
        raise ValueError(f"joints_world: expected ({b}, {NUM_JOINTS}, 3), got {np.shape(joints_world)}")
    n = b * v
    # Point-major layout (point, sample-view): row gathers are contiguous copies.
    u = np.empty((NUM_JOINTS + 3, n), dtype=np.float32)
    w = np.empty_like(u)
    z = np.empty_like(u)
    u[:NUM_JOINTS] = np.reshape(pixels[..., 0], (n, NUM_JOINTS)).T
    w[:NUM_JOINTS] = np.reshape(pixels[..., 1], (n, NUM_JOINTS)).T
    z[:NUM_JOINTS] = np.reshape(depth, (n, NUM_JOINTS)).T
    for arr in (u, w, z):
        for k, (ja, jb) in enumerate(((11, 12), (5, 6), (3, 4))):  # pelvis, neck, head centre
            np.add(arr[ja], arr[jb], out=arr[NUM_JOINTS + k])
            arr[NUM_JOINTS + k] *= 0.5
        np.nan_to_num(arr, copy=False, nan=-1e6)
    r = np.reshape(rig.K[..., 0, 0], (1, n)).astype(np.float32)
    hit = np.empty((len(_PAIR_J), n), dtype=bool)
    for lo in range(0, n, _OCCLUSION_CHUNK):  # cache-sized chunks
        sl = slice(lo, lo + _OCCLUSION_CHUNK)
        _occlusion_chunk(u[:, sl], w[:, sl], z[:, sl], r[:, sl], np.float32(margin_m), hit[:, sl])
    occluded = np.zeros((b, v, NUM_JOINTS), dtype=bool)
    occluded[..., _PAIR_JOINTS] = np.logical_or.reduceat(hit, _PAIR_STARTS, axis=0).T.reshape(b, v, -1)
    return occluded & rig.view_mask[:, :, None]


_OCCLUSION_CHUNK = 512


def _occlusion_chunk(
    u: np.ndarray, w: np.ndarray, z: np.ndarray, f: np.ndarray, margin: np.float32, out: np.ndarray
) -> None:
    """Pair tests of :func:`self_occlusion` on (points, n) float32 columns; writes (pairs, n) into ``out``."""
    ua, wa, za = u[_PAIR_A], w[_PAIR_A], z[_PAIR_A]
    du = u[_PAIR_B] - ua
    dw = w[_PAIR_B] - wa
    qu = u[_PAIR_J] - ua
    qw = w[_PAIR_J] - wa
    s = qu * du + qw * dw
    s /= np.maximum(du * du + dw * dw, np.float32(1e-6))
    np.clip(s, 0.0, 1.0, out=s)
    du *= s
    du -= qu
    dw *= s
    dw -= qw
    z_axis = z[_PAIR_B] - za
    z_axis *= s
    z_axis += za
    r = _PAIR_R[:, None] * f  # part radius (px) times its depth
    du *= du
    dw *= dw
    du += dw
    du *= z_axis * z_axis
    np.less(du, r * r, out=out)
    out &= z_axis + margin < z[_PAIR_J]
    out &= z_axis > 0


def _occlusion_pairs() -> tuple[np.ndarray, ...]:
    """(keypoint, part) pairs to test, sorted by keypoint: indices, radii, ``reduceat`` starts."""
    synthetic = {"torso": (NUM_JOINTS, NUM_JOINTS + 1), "head": (NUM_JOINTS + 2, NUM_JOINTS + 2)}
    rows = []
    for j in _BODY:
        for name, ja, jb, radius in _CAPSULES:
            if j in (ja, jb):
                continue  # its own bone
            a, b = synthetic.get(name, (ja, jb))
            rows.append((j, a, b, radius))
    arr = np.array(rows)
    joints = arr[:, 0].astype(np.intp)
    starts = np.flatnonzero(np.r_[True, joints[1:] != joints[:-1]])
    return (
        joints,
        arr[:, 1].astype(np.intp),
        arr[:, 2].astype(np.intp),
        arr[:, 3].astype(np.float32),
        starts,
        joints[starts],
    )


_PAIR_J, _PAIR_A, _PAIR_B, _PAIR_R, _PAIR_STARTS, _PAIR_JOINTS = _occlusion_pairs()


def _swap_sources(rng: np.random.Generator, cfg: ErrorModelConfig, b: int, v: int) -> np.ndarray | None:
    """(B, V, J) source joint of each reported keypoint after left/right swaps (None: no swap)."""
    src = None
    for left, right in _LIMB_SWAPS:
        hit = rng.random((b, v)) < cfg.limb_swap_prob
        if hit.any():
            if src is None:
                src = np.broadcast_to(np.arange(NUM_JOINTS), (b, v, NUM_JOINTS)).copy()
            sub = src[hit]
            sub[:, list(left) + list(right)] = sub[:, list(right) + list(left)]
            src[hit] = sub
    body = rng.random((b, v)) < cfg.body_swap_prob
    if body.any():
        if src is None:
            src = np.broadcast_to(np.arange(NUM_JOINTS), (b, v, NUM_JOINTS)).copy()
        src[body] = COCO17_FLIP[src[body]]
    return src


def _gather_swapped(values: np.ndarray, src: np.ndarray, rows: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """``values[b, v, src[b, v, j]]`` on the swapped views ``rows`` only (copy)."""
    out = values.copy()
    bi, vi = rows
    out[bi, vi] = values[bi[:, None], vi[:, None], src[bi, vi]]
    return out


#: Image side a truncation cuts from (left, right, top, bottom) and how often: people mostly leave
#: a view sideways.
_TRUNCATION_SIDE_PROBS = (0.35, 0.35, 0.1, 0.2)
#: Range of the kept share of the person's image extent along the cut axis.
_TRUNCATION_KEPT = (0.15, 0.85)


def truncate_views(rng: np.random.Generator, pixels: np.ndarray, view_mask: np.ndarray, prob: float) -> np.ndarray:
    """(B, V, J) keypoints an image border cuts off, in a share ``prob`` of the (person, view) pairs.

    The border runs parallel to an image side (``_TRUNCATION_SIDE_PROBS``) through the person's
    image extent (``pixels`` (B, V, J, 2), NaN = not projected), so that a uniform share
    ``_TRUNCATION_KEPT`` of that extent stays inside; everything beyond it is cut.
    """
    b, v = view_mask.shape
    hit = (rng.random((b, v)) < prob) & view_mask
    side = rng.choice(4, size=(b, v), p=_TRUNCATION_SIDE_PROBS)
    kept = rng.uniform(*_TRUNCATION_KEPT, size=(b, v))
    cut = np.zeros(pixels.shape[:3], dtype=bool)
    if not hit.any():
        return cut
    axis = np.where(side < 2, 0, 1)  # left/right cut along x, top/bottom along y
    coord = np.take_along_axis(pixels, axis[..., None, None], axis=-1)[..., 0]  # (B, V, J)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN views
        lo, hi = np.nanmin(coord, axis=-1), np.nanmax(coord, axis=-1)
        from_low = (side == 0) | (side == 2)  # the border at the low coordinate (left or top)
        border = np.where(from_low, hi - kept * (hi - lo), lo + kept * (hi - lo))
        beyond = np.where(from_low[..., None], coord < border[..., None], coord > border[..., None])
    return beyond & hit[..., None]


def corrupt_keypoints(
    rng: np.random.Generator,
    pixels_true: np.ndarray,
    depth: np.ndarray,
    image_wh: np.ndarray,
    view_mask: np.ndarray,
    joints_world: np.ndarray,
    rig: Rig,
    cfg: ErrorModelConfig,
    *,
    return_details: bool = False,
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, CorruptionDetails]:
    """Simulate a 2D detector on exact projections.

    Args:
        rng: random generator.
        pixels_true: (B, V, 17, 2) exact projections, pixels.
        depth: (B, V, 17) optical depth of each joint, metres.
        image_wh: (B, V, 2) image width and height, pixels.
        view_mask: (B, V) bool, real views (padded views come out all missing).
        joints_world: (B, 17, 3) the 3D poses, world metres (body height, the
            face back-face test).
        rig: the cameras of ``pixels_true`` (focal lengths, poses).
        cfg: error model parameters.
        return_details: also return a :class:`CorruptionDetails`.

    Returns:
        pixels: (B, V, 17, 2) float64 detected pixels, NaN where dropped.
        confidence: (B, V, 17) float64 in (0, 1), 0 where dropped.
        details: only with ``return_details``.
    """
    px_true = np.asarray(pixels_true, dtype=np.float64)
    b, v = np.shape(view_mask)
    j = NUM_JOINTS
    if px_true.shape != (b, v, j, 2) or np.shape(depth) != (b, v, j):
        raise ValueError(
            f"pixels_true ({b}, {v}, {j}, 2) and depth ({b}, {v}, {j}) expected for view_mask {(b, v)}, "
            f"got {px_true.shape} and {np.shape(depth)}"
        )
    if np.shape(joints_world) != (b, j, 3):
        raise ValueError(f"joints_world: expected ({b}, {j}, 3), got {np.shape(joints_world)}")
    vmask = np.asarray(view_mask, dtype=bool)
    f32 = np.float32
    height_px = person_height_px(rig, joints_world, person_height_m(joints_world, cfg.height_per_chain))
    h = np.nan_to_num(height_px, nan=1.0).astype(f32)[..., None]  # (B, V, 1)

    # Visibility of the true joints.
    occluded = self_occlusion(rig, joints_world, px_true, depth, cfg.occlusion_margin_m)
    thr = np.asarray(cfg.face_hidden_cos, dtype=f32)
    face_hidden = np.zeros((b, v, j), dtype=f32)
    face_hidden[..., :5] = np.clip((thr - face_visibility_cos(rig, joints_world)) / (thr + 1), 0.0, 1.0)

    # Left/right swaps: keypoint k reports the image evidence of joint src[k].
    src = _swap_sources(rng, cfg, b, v)
    px_src = px_true
    if src is not None:
        rows = np.nonzero(np.any(src != np.arange(j), axis=-1))
        px_src = _gather_swapped(px_true, src, rows)
        occluded = _gather_swapped(occluded, src, rows)
        face_hidden = _gather_swapped(face_hidden, src, rows)

    # Error scale: fraction of the person height, per axis.
    log_scale = f32(cfg.view_log_std * np.sqrt(3.0)) * (2 * rng.random((b, v, 1), dtype=f32) - 1)
    log_scale = log_scale + f32(cfg.joint_log_std) * rng.standard_normal((b, v, j), dtype=f32)
    base = (cfg.spread_scale * joint_spread(cfg.sigma_exponent)).astype(f32)
    scale = base * np.exp(log_scale)
    if cfg.occluded_scale != 1.0:
        scale *= np.where(occluded, f32(cfg.occluded_scale), f32(1.0))
    scale *= 1 + f32(cfg.face_hidden_scale) * face_hidden
    std_px = np.sqrt((scale * h) ** 2 + f32(cfg.pixel_floor_px) ** 2)
    offset = rng.standard_normal((b, v, j, 2), dtype=f32)
    offset *= std_px[..., None]
    shift = (cfg.view_shift * h) * rng.standard_normal((b, v, 2), dtype=f32)
    if cfg.view_shift_deg > 0:
        focal = np.stack([rig.K[..., 0, 0], rig.K[..., 1, 1]], axis=-1)
        shift += (np.tan(np.deg2rad(cfg.view_shift_deg) * rng.standard_normal((b, v, 2))) * focal).astype(f32)
    offset += shift[:, :, None, :]

    outlier = rng.random((b, v, j), dtype=f32) < cfg.outlier_prob
    n_out = int(np.count_nonzero(outlier))
    if n_out:
        lo, hi = np.log(cfg.outlier_range)
        mag = np.exp(rng.uniform(lo, hi, n_out)) * np.broadcast_to(h, (b, v, j))[outlier]
        ang = rng.uniform(0.0, 2 * np.pi, n_out)
        offset[outlier] = np.stack([mag * np.cos(ang), mag * np.sin(ang)], axis=-1)
    pixels = px_src + offset

    # Confidence: the logit falls with the latent difficulty; heavy tails, long low tail.
    logit = np.asarray(cfg.conf_logit_mean, dtype=f32) - f32(cfg.conf_difficulty_slope) * log_scale
    u = rng.random((b, v, j), dtype=f32)
    np.clip(u, f32(1e-7), f32(1 - 1e-7), out=u)
    logit += f32(cfg.conf_logit_std) * np.log(u / (1 - u))  # standard logistic
    if cfg.conf_logit_tail > 0:
        logit -= rng.standard_exponential((b, v, j), dtype=f32) * f32(cfg.conf_logit_tail)
    logit += f32(cfg.conf_occluded_logit) * occluded
    logit += f32(cfg.face_hidden_logit) * face_hidden
    if n_out:
        m, s = cfg.conf_outlier_logit
        logit[outlier] = m + s * rng.standard_normal(n_out, dtype=f32)
    confidence = 1.0 / (1.0 + np.exp(-logit.astype(np.float64)))

    # Drop-outs.
    wh = np.asarray(image_wh, dtype=np.float64)[:, :, None, :]
    margin = (cfg.frame_margin * h.astype(np.float64))[..., None]
    with np.errstate(invalid="ignore"):
        inside = (px_src >= -margin) & (px_src <= wh + margin)
    out_of_frame = ~(inside[..., 0] & inside[..., 1])  # NaN (behind the camera) counts as outside
    if cfg.truncation_prob > 0:
        out_of_frame |= truncate_views(rng, px_src, vmask, cfg.truncation_prob)
    u = rng.random((b, v, j), dtype=f32)
    dropped = out_of_frame | ~vmask[..., None]
    dropped |= u < cfg.random_drop_prob
    dropped |= u > 1 - cfg.face_hidden_drop_prob * face_hidden  # disjoint tail of the same uniform
    if cfg.occluded_drop_prob > 0:
        dropped |= occluded & (rng.random((b, v, j), dtype=f32) < cfg.occluded_drop_prob)
    dropped |= (rng.random((b, v)) < cfg.view_drop_prob)[..., None]
    if n_out:  # gross outliers stay inside the image (plus margin), as a detector's output does
        lo = np.broadcast_to(-margin, pixels.shape)[outlier]
        hi = np.broadcast_to(wh + margin, pixels.shape)[outlier]
        pixels[outlier] = np.clip(pixels[outlier], lo, hi)
    pixels[dropped] = np.nan
    confidence[dropped] = 0.0
    if not return_details:
        return pixels, confidence
    details = CorruptionDetails(
        height_px=height_px,
        source=np.broadcast_to(np.arange(j), (b, v, j)).copy() if src is None else src,
        outlier=outlier & ~dropped,
        occluded=occluded,
        face_hidden=face_hidden,
        out_of_frame=out_of_frame & vmask[..., None],
        dropped=dropped,
        error_scale=scale,
    )
    return pixels, confidence, details
