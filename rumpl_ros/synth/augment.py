"""3D pose augmentations for COCO-17 world keypoints (numpy, vectorised over a batch).

All functions take ``poses`` of shape ``(B, 17, 3)`` in the world frame (REP-103: metres, z up)
and return a new array of the same shape (inputs are never modified). Randomness comes only
from the ``np.random.Generator`` passed in, and every random draw is made for the whole batch
whatever the probabilities, so a seed fixes the result.

Kinematic tree used by bone scaling and limb rotations (``P`` = hip centre, ``S`` = shoulder
centre)::

    P -> left/right hip -> knee -> ankle
    P -> S -> left/right shoulder -> elbow -> wrist
         S -> nose -> eyes, ears   (the face is rigid: moved with the nose, scaled by "head")

:func:`augment_poses` chains, each with its probability from :class:`AugmentConfig`:
upper/lower body mixing, bone-length scaling, limb-angle perturbation, body-size scaling,
mirroring, yaw rotation, then ground handling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..skeleton import COCO17_FLIP, NUM_JOINTS

__all__ = [
    "BONE_NAMES",
    "LIMB_SEGMENTS",
    "AugmentConfig",
    "augment_poses",
    "mirror_poses",
    "mix_upper_lower",
    "perturb_limb_angles",
    "rotate_limb_segments",
    "rotate_yaw",
    "scale_body",
    "scale_bone_lengths",
]

_NOSE, _FACE = 0, (1, 2, 3, 4)
_LSH, _RSH, _LEL, _REL, _LWR, _RWR = 5, 6, 7, 8, 9, 10
_LHIP, _RHIP, _LKN, _RKN, _LAN, _RAN = 11, 12, 13, 14, 15, 16
_LOWER = (_LHIP, _RHIP, _LKN, _RKN, _LAN, _RAN)
_UPPER = (0, 1, 2, 3, 4, _LSH, _RSH, _LEL, _REL, _LWR, _RWR)

#: Bones of :func:`scale_bone_lengths`, in the order of its ``factors`` columns.
#: ``pelvis`` scales hip centre -> hips (both), ``shoulders`` shoulder centre -> shoulders (both),
#: ``trunk`` hip centre -> shoulder centre, ``neck`` shoulder centre -> nose, ``head`` the face
#: joints about the nose; the rest are one side each.
BONE_NAMES: tuple[str, ...] = (
    "pelvis",
    "left_thigh",
    "right_thigh",
    "left_shin",
    "right_shin",
    "trunk",
    "shoulders",
    "left_upper_arm",
    "right_upper_arm",
    "left_forearm",
    "right_forearm",
    "neck",
    "head",
)
_BONE = {name: k for k, name in enumerate(BONE_NAMES)}
#: Left/right bone pairs (column indices into ``BONE_NAMES``).
_BONE_PAIRS = tuple((_BONE[f"left_{n}"], _BONE[f"right_{n}"]) for n in ("thigh", "shin", "upper_arm", "forearm"))

#: Limb segments of :func:`rotate_limb_segments`: ``(name, pivot joint, moved joints)``, in
#: tree order (a segment's rotation moves everything below it).
LIMB_SEGMENTS: tuple[tuple[str, int, tuple[int, ...]], ...] = (
    ("left_thigh", _LHIP, (_LKN, _LAN)),
    ("right_thigh", _RHIP, (_RKN, _RAN)),
    ("left_shin", _LKN, (_LAN,)),
    ("right_shin", _RKN, (_RAN,)),
    ("left_upper_arm", _LSH, (_LEL, _LWR)),
    ("right_upper_arm", _RSH, (_REL, _RWR)),
    ("left_forearm", _LEL, (_LWR,)),
    ("right_forearm", _REL, (_RWR,)),
)


@dataclass(frozen=True)
class AugmentConfig:
    """Probabilities and ranges of :func:`augment_poses` (angles in degrees, lengths in metres).

    Attributes:
        p_mix: probability that a pose takes its upper body from another pose of the batch.
        mix_max_relative_yaw_deg: after mixing, the shoulders' yaw relative to the hips is
            clamped to this magnitude.
        p_bone_scale: probability of per-bone length noise.
        bone_scale_sigma: std of ``log(factor)`` shared by a left/right bone pair (and per
            unpaired bone); about 0.06 -> factors mostly in 0.89-1.13.
        bone_asymmetry_sigma: extra per-side std of ``log(factor)`` for paired bones.
        bone_scale_clip: factors are clipped to ``[1 / clip, clip]``.
        bone_overrides: per-bone ``(name, sigma, clip)`` replacing ``bone_scale_sigma`` and
            ``bone_scale_clip`` for that bone (names from ``BONE_NAMES``; a pair's left and
            right entries should agree, the left one sets the shared factor). Used for the
            bones whose length depends on where a 2D detector puts the joint rather than on
            the body (hip width, shoulder width, forearm, neck: docs/motion-data.md).
        p_limb_angle: probability of limb-angle noise.
        limb_angle_sigma_deg: std of each segment's rotation angle (random axis), clipped at 3 sigma.
        p_body_scale: probability of whole-body scaling.
        body_scale_range: uniform range of the body scale factor.
        p_mirror: probability of a left/right mirror.
        p_yaw: probability of a yaw rotation.
        yaw_range_deg: uniform range of the yaw angle.
        keep_ground: after bone/limb changes, shift each pose vertically so its lowest ankle
            is back at its original height (feet stay on the ground plane).
        ankle_height_m: ankle height above the ground assumed by body scaling, which scales
            about the ground point under the lowest ankle (hip-centre x, y; ankle z minus this).
        drop_to_floor: finally translate each pose so its lowest joint is at ``floor_z_m``.
        floor_z_m: see ``drop_to_floor``.
    """

    p_mix: float = 0.2
    mix_max_relative_yaw_deg: float = 60.0
    p_bone_scale: float = 0.8
    bone_scale_sigma: float = 0.06
    bone_asymmetry_sigma: float = 0.015
    bone_scale_clip: float = 1.3
    bone_overrides: tuple[tuple[str, float, float], ...] = ()
    p_limb_angle: float = 0.5
    limb_angle_sigma_deg: float = 6.0
    p_body_scale: float = 1.0
    body_scale_range: tuple[float, float] = (0.88, 1.15)
    p_mirror: float = 0.5
    p_yaw: float = 1.0
    yaw_range_deg: tuple[float, float] = (-180.0, 180.0)
    keep_ground: bool = True
    ankle_height_m: float = 0.08
    drop_to_floor: bool = False
    floor_z_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("p_mix", "p_bone_scale", "p_limb_angle", "p_body_scale", "p_mirror", "p_yaw"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"AugmentConfig.{name} must be in [0, 1], got {value}")
        for name in ("bone_scale_sigma", "bone_asymmetry_sigma", "limb_angle_sigma_deg", "mix_max_relative_yaw_deg"):
            if getattr(self, name) < 0:
                raise ValueError(f"AugmentConfig.{name} must be >= 0, got {getattr(self, name)}")
        for entry in self.bone_overrides:
            if len(entry) != 3 or entry[0] not in BONE_NAMES or entry[1] < 0 or entry[2] < 1.0:
                raise ValueError(f"AugmentConfig.bone_overrides: expected (bone in {BONE_NAMES}, sigma >= 0, "
                                 f"clip >= 1), got {entry}")
        if self.bone_scale_clip < 1.0:
            raise ValueError(f"AugmentConfig.bone_scale_clip must be >= 1, got {self.bone_scale_clip}")
        lo, hi = self.body_scale_range
        if not 0 < lo <= hi:
            raise ValueError(f"AugmentConfig.body_scale_range must satisfy 0 < lo <= hi, got {self.body_scale_range}")
        if self.yaw_range_deg[0] > self.yaw_range_deg[1]:
            raise ValueError(f"AugmentConfig.yaw_range_deg must be (lo, hi) with lo <= hi, got {self.yaw_range_deg}")

    @classmethod
    def disabled(cls) -> AugmentConfig:
        """Every augmentation off (``augment_poses`` then returns a copy)."""
        return cls(p_mix=0.0, p_bone_scale=0.0, p_limb_angle=0.0, p_body_scale=0.0, p_mirror=0.0, p_yaw=0.0)


# --------------------------------------------------------------------------- helpers


def _check(poses: np.ndarray) -> np.ndarray:
    poses = np.asarray(poses)
    if poses.ndim != 3 or poses.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"poses must be (B, {NUM_JOINTS}, 3), got {poses.shape}")
    return poses


def _mid(poses: np.ndarray, a: int, b: int) -> np.ndarray:
    return 0.5 * (poses[:, a] + poses[:, b])


def _rodrigues(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` from unit axes ``(..., 3)`` and angles ``(...)``."""
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(*axis.shape[:-1], 3, 3)
    s = np.sin(angle_rad)[..., None, None]
    c = np.cos(angle_rad)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _yaw_matrix(angle_rad: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(*np.shape(c), 3, 3)


def _heading(vec_left: np.ndarray) -> np.ndarray:
    """Yaw (rad) of the forward direction of a left-pointing vector: forward = left x up."""
    return np.arctan2(-vec_left[..., 0], vec_left[..., 1])


def _wrap(angle_rad: np.ndarray) -> np.ndarray:
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


def _lowest_ankle_z(poses: np.ndarray) -> np.ndarray:
    return np.minimum(poses[:, _LAN, 2], poses[:, _RAN, 2])


# --------------------------------------------------------------------------- single augmentations


def mirror_poses(poses: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Mirror left/right: reflect across the vertical x-z plane through the hip centre, swap labels.

    Args:
        poses: ``(B, 17, 3)``.
        mask: optional ``(B,)`` bool, which poses to mirror (default all).

    Returns:
        ``(B, 17, 3)``; mirroring twice gives the input back.
    """
    poses = _check(poses)
    centre_y = _mid(poses, _LHIP, _RHIP)[:, 1]
    mirrored = poses[:, COCO17_FLIP].copy()
    mirrored[..., 1] = 2.0 * centre_y[:, None] - mirrored[..., 1]
    if mask is None:
        return mirrored
    return np.where(np.asarray(mask, dtype=bool)[:, None, None], mirrored, poses)


def rotate_yaw(poses: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Rotate each pose about the vertical axis through its hip centre.

    Args:
        poses: ``(B, 17, 3)``.
        angle_rad: ``(B,)`` yaw angles (counter-clockwise seen from above).
    """
    poses = _check(poses)
    centre = _mid(poses, _LHIP, _RHIP)[:, None, :] * np.array([1.0, 1.0, 0.0])
    rot = _yaw_matrix(np.asarray(angle_rad, dtype=np.float64))
    return np.einsum("bij,bkj->bki", rot, poses - centre) + centre


def scale_body(poses: np.ndarray, scale: np.ndarray, ankle_height_m: float = 0.08) -> np.ndarray:
    """Scale whole bodies about the ground point under them.

    The fixed point is (hip-centre x, hip-centre y, lowest ankle z - ``ankle_height_m``), so a
    standing subject stays on the floor and keeps its place.

    Args:
        poses: ``(B, 17, 3)``.
        scale: ``(B,)`` factors.
        ankle_height_m: assumed ankle height above the ground.
    """
    poses = _check(poses)
    anchor = _mid(poses, _LHIP, _RHIP)
    anchor[:, 2] = _lowest_ankle_z(poses) - ankle_height_m
    s = np.asarray(scale, dtype=np.float64)[:, None, None]
    return anchor[:, None, :] + s * (poses - anchor[:, None, :])


def scale_bone_lengths(poses: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """Multiply bone lengths along the COCO-17 tree, keeping every bone's direction.

    The hip centre stays fixed; each child is re-attached to its (moved) parent:
    ``child' = parent' + f · (child - parent)``.

    Args:
        poses: ``(B, 17, 3)``.
        factors: ``(B, len(BONE_NAMES))`` length factors, columns as ``BONE_NAMES``.

    Returns:
        ``(B, 17, 3)``. E.g. ``|knee' - hip'| = f_thigh · |knee - hip|``.
    """
    poses = _check(poses)
    f = np.asarray(factors, dtype=np.float64)
    if f.shape != (poses.shape[0], len(BONE_NAMES)):
        raise ValueError(f"factors must be ({poses.shape[0]}, {len(BONE_NAMES)}), got {f.shape}")
    out = poses.astype(np.float64, copy=True)
    pelvis = _mid(poses, _LHIP, _RHIP)
    shoulder_c = _mid(poses, _LSH, _RSH)

    def attach(child: int, parent_new: np.ndarray, parent_old: np.ndarray, bone: str) -> None:
        out[:, child] = parent_new + f[:, _BONE[bone], None] * (poses[:, child] - parent_old)

    for side, hip, knee, ankle in (("left", _LHIP, _LKN, _LAN), ("right", _RHIP, _RKN, _RAN)):
        attach(hip, pelvis, pelvis, "pelvis")
        attach(knee, out[:, hip], poses[:, hip], f"{side}_thigh")
        attach(ankle, out[:, knee], poses[:, knee], f"{side}_shin")
    shoulder_c_new = pelvis + f[:, _BONE["trunk"], None] * (shoulder_c - pelvis)
    for side, sh, el, wr in (("left", _LSH, _LEL, _LWR), ("right", _RSH, _REL, _RWR)):
        attach(sh, shoulder_c_new, shoulder_c, "shoulders")
        attach(el, out[:, sh], poses[:, sh], f"{side}_upper_arm")
        attach(wr, out[:, el], poses[:, el], f"{side}_forearm")
    attach(_NOSE, shoulder_c_new, shoulder_c, "neck")
    for j in _FACE:
        attach(j, out[:, _NOSE], poses[:, _NOSE], "head")
    return out


def rotate_limb_segments(poses: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Rotate limb segments about their parent joint, moving everything below them.

    Args:
        poses: ``(B, 17, 3)``.
        rotations: ``(B, len(LIMB_SEGMENTS), 3, 3)`` rotation per segment (world axes), in
            ``LIMB_SEGMENTS`` order; applied in that (tree) order.
    """
    poses = _check(poses)
    rot = np.asarray(rotations, dtype=np.float64)
    if rot.shape != (poses.shape[0], len(LIMB_SEGMENTS), 3, 3):
        raise ValueError(f"rotations must be ({poses.shape[0]}, {len(LIMB_SEGMENTS)}, 3, 3), got {rot.shape}")
    out = poses.astype(np.float64, copy=True)
    for k, (_name, pivot, moved) in enumerate(LIMB_SEGMENTS):
        idx = list(moved)
        p = out[:, pivot, None, :]
        out[:, idx] = np.einsum("bij,bkj->bki", rot[:, k], out[:, idx] - p) + p
    return out


def perturb_limb_angles(poses: np.ndarray, rng: np.random.Generator, sigma_deg: float) -> np.ndarray:
    """Random small rotations (random axis, angle ~ N(0, sigma) clipped at 3 sigma) of every limb segment."""
    poses = _check(poses)
    return rotate_limb_segments(poses, _random_limb_rotations(rng, poses.shape[0], sigma_deg))


def _random_limb_rotations(rng: np.random.Generator, batch: int, sigma_deg: float) -> np.ndarray:
    axis = rng.normal(size=(batch, len(LIMB_SEGMENTS), 3))
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    angle = np.clip(rng.normal(size=(batch, len(LIMB_SEGMENTS))), -3.0, 3.0) * np.deg2rad(sigma_deg)
    return _rodrigues(axis, angle)


def mix_upper_lower(
    poses: np.ndarray, partner: np.ndarray, max_relative_yaw_deg: float = 60.0, mask: np.ndarray | None = None
) -> np.ndarray:
    """Combine each pose's lower body with the upper body of ``poses[partner]``.

    The partner's upper body (shoulders, arms, face) is translated so its hip centre lands on
    this pose's hip centre, and turned about the vertical so that its shoulders keep the yaw
    relative to the hips they had in the partner pose, clamped to ``±max_relative_yaw_deg``.

    Args:
        poses: ``(B, 17, 3)``.
        partner: ``(B,)`` int, index of the pose that gives the upper body.
        max_relative_yaw_deg: clamp of the shoulders' yaw relative to the hips.
        mask: optional ``(B,)`` bool, which poses to mix (default all).
    """
    poses = _check(poses)
    partner = np.asarray(partner, dtype=np.int64)
    donor = poses[partner]
    hip_yaw_self = _heading(poses[:, _LHIP] - poses[:, _RHIP])
    hip_yaw_donor = _heading(donor[:, _LHIP] - donor[:, _RHIP])
    sh_yaw_donor = _heading(donor[:, _LSH] - donor[:, _RSH])
    limit = np.deg2rad(max_relative_yaw_deg)
    relative = np.clip(_wrap(sh_yaw_donor - hip_yaw_donor), -limit, limit)
    # Turn the donor's upper body so that its shoulder yaw = own hip yaw + relative.
    turn = _wrap(hip_yaw_self + relative - sh_yaw_donor)
    rot = _yaw_matrix(turn)
    pivot_donor = _mid(donor, _LHIP, _RHIP)
    pivot_self = _mid(poses, _LHIP, _RHIP)
    upper = list(_UPPER)
    moved = np.einsum("bij,bkj->bki", rot, donor[:, upper] - pivot_donor[:, None]) + pivot_self[:, None]
    out = poses.astype(np.float64, copy=True)
    out[:, upper] = moved
    if mask is None:
        return out
    return np.where(np.asarray(mask, dtype=bool)[:, None, None], out, poses)


# --------------------------------------------------------------------------- pipeline


def _bone_factors(rng: np.random.Generator, batch: int, cfg: AugmentConfig) -> np.ndarray:
    sigma = np.full(len(BONE_NAMES), cfg.bone_scale_sigma)
    clip = np.full(len(BONE_NAMES), np.log(cfg.bone_scale_clip))
    for name, bone_sigma, bone_clip in cfg.bone_overrides:
        sigma[_BONE[name]], clip[_BONE[name]] = bone_sigma, np.log(bone_clip)
    shared = rng.normal(size=(batch, len(BONE_NAMES))) * sigma
    asym = rng.normal(size=(batch, len(BONE_NAMES))) * cfg.bone_asymmetry_sigma
    log_f = shared.copy()
    for left, right in _BONE_PAIRS:
        log_f[:, right] = shared[:, left]  # one shared factor per pair ...
        log_f[:, left] += asym[:, left]  # ... plus a small per-side asymmetry
        log_f[:, right] += asym[:, right]
    return np.exp(np.clip(log_f, -clip, clip))


def augment_poses(poses: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig | None = None) -> np.ndarray:
    """Random augmentation of a batch of COCO-17 world poses.

    Order: upper/lower mixing, bone lengths, limb angles, (ground restored if
    ``cfg.keep_ground``), body scale, mirror, yaw, (``drop_to_floor``). Each step is applied
    to a random subset (its ``p_*``); all random numbers are drawn for the whole batch in a
    fixed order, so the same generator state gives the same output.

    Args:
        poses: ``(B, 17, 3)`` world keypoints, metres, z up (finite).
        rng: the random generator (e.g. ``np.random.default_rng(seed)``).
        cfg: parameters (default ``AugmentConfig()``).

    Returns:
        ``(B, 17, 3)`` augmented poses, same dtype as ``poses``.
    """
    poses = _check(poses)
    cfg = AugmentConfig() if cfg is None else cfg
    batch = poses.shape[0]
    dtype = poses.dtype if np.issubdtype(poses.dtype, np.floating) else np.float64
    if batch == 0:
        return poses.astype(dtype, copy=True)
    draw = rng.random(size=(batch, 6))  # one uniform per step and pose, fixed order
    partner = rng.integers(0, batch, size=batch)
    factors = _bone_factors(rng, batch, cfg)
    limb_rot = _random_limb_rotations(rng, batch, cfg.limb_angle_sigma_deg)
    body_scale = rng.uniform(*cfg.body_scale_range, size=batch)
    yaw = np.deg2rad(rng.uniform(*cfg.yaw_range_deg, size=batch))

    out = poses.astype(np.float64, copy=True)
    mix = (draw[:, 0] < cfg.p_mix) & (partner != np.arange(batch))
    if mix.any():
        out = mix_upper_lower(out, partner, cfg.mix_max_relative_yaw_deg, mask=mix)
    ground = _lowest_ankle_z(out)
    bones = draw[:, 1] < cfg.p_bone_scale
    if bones.any():
        out = scale_bone_lengths(out, np.where(bones[:, None], factors, 1.0))
    limbs = draw[:, 2] < cfg.p_limb_angle
    if limbs.any():
        out = rotate_limb_segments(out, np.where(limbs[:, None, None, None], limb_rot, np.eye(3)))
    if cfg.keep_ground:
        out[..., 2] += (ground - _lowest_ankle_z(out))[:, None]
    scaled = draw[:, 3] < cfg.p_body_scale
    if scaled.any():
        out = scale_body(out, np.where(scaled, body_scale, 1.0), cfg.ankle_height_m)
    mirror = draw[:, 4] < cfg.p_mirror
    if mirror.any():
        out = mirror_poses(out, mask=mirror)
    turn = draw[:, 5] < cfg.p_yaw
    if turn.any():
        out = rotate_yaw(out, np.where(turn, yaw, 0.0))
    if cfg.drop_to_floor:
        out[..., 2] += (cfg.floor_z_m - out[..., 2].min(axis=1))[:, None]
    return out.astype(dtype, copy=False)
