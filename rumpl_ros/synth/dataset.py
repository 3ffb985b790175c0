"""Synthetic 2D-3D training and evaluation batches for the lifter.

Each sample: a mocap pose (optionally augmented), placed in a room with a
random yaw and position, seen by a freshly sampled rig of 1..8 cameras
(:mod:`.scene`), projected and corrupted by the calibrated detector error
model (:mod:`.noise`). Rays are built from the noisy pixels exactly as at
inference (undistorted normalised point ``p = K^-1 [u, v, 1]``, world
direction ``d = R^T p / |R^T p|``, origin the camera centre), so training and
deployment see the same features.

Everything is vectorised numpy over the batch; a seeded ``numpy.random.Generator``
fixes a batch exactly. Units: metres, pixels; world frame REP-103 (z up).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import NamedTuple, Protocol

import numpy as np

from ..skeleton import NUM_JOINTS
from .noise import ErrorModelConfig, corrupt_keypoints
from .scene import SceneConfig, camera_centres, place_person, project_batch, sample_placement, sample_rig

__all__ = ["Batch", "NoiseModel", "SyntheticBatchGenerator", "iterate_eval_set"]

#: ``augment(poses (B, 17, 3), rng) -> poses (B, 17, 3)``.
AugmentFn = Callable[[np.ndarray, np.random.Generator], np.ndarray]


class NoiseModel(Protocol):
    """A 2D error model other than the hand-made one, e.g. ``synth.error_bank.BankErrorModel``.

    ``corrupt`` takes the arguments of :func:`~rumpl_ros.synth.noise.corrupt_keypoints`
    less ``cfg`` and returns ``(pixels (B, V, 17, 2), confidence (B, V, 17))``.
    """

    def corrupt(
        self,
        rng: np.random.Generator,
        pixels_true: np.ndarray,
        depth: np.ndarray,
        image_wh: np.ndarray,
        view_mask: np.ndarray,
        joints_world: np.ndarray,
        rig: object,
    ) -> tuple[np.ndarray, np.ndarray]: ...


class Batch(NamedTuple):
    """One synthetic batch, ``B`` samples padded to ``V`` views, 17 COCO joints.

    Attributes:
        joints_world: (B, 17, 3) float32 target, world metres (after augmentation
            and placement in the room).
        pixels: (B, V, 17, 2) float32 noisy detections, pixels; NaN where missing.
        confidence: (B, V, 17) float32 in [0, 1]; 0 where missing.
        joint_mask: (B, V, 17) bool, True where the joint is observed in that view
            (finite pixel, confidence > 0, real view).
        view_mask: (B, V) bool, True for real (non-padded) views.
        ray_dirs: (B, V, 17, 3) float32 unit world directions from the camera
            towards the point; 0 where missing.
        cam_centres: (B, V, 3) float32 camera centres ``C = -R^T t``, world metres.
        points_norm: (B, V, 17, 2) float64 undistorted normalised coordinates
            (``K^-1 [u, v, 1]``); NaN where missing.
        projections: (B, V, 3, 4) float64 ``[R | t]`` world to normalised coordinates.
        image_wh: (B, V, 2) float32 image width and height, pixels.
        focal_px: (B, V) float32 mean focal length ``(fx + fy) / 2``, pixels.

    Padded views (``view_mask`` False) hold a copy of a real camera of the same
    sample in the camera fields (finite and valid, so batched geometry needs no
    special case) and no keypoints: ``joint_mask`` False, NaN pixels and
    points, zero confidence and rays.
    """

    joints_world: np.ndarray
    pixels: np.ndarray
    confidence: np.ndarray
    joint_mask: np.ndarray
    view_mask: np.ndarray
    ray_dirs: np.ndarray
    cam_centres: np.ndarray
    points_norm: np.ndarray
    projections: np.ndarray
    image_wh: np.ndarray
    focal_px: np.ndarray


class SyntheticBatchGenerator:
    """Draws synthetic batches from a pool of 3D poses.

    Args:
        poses: (N, 17, 3) poses, world metres, z up (COCO-17 order).
        scene_cfg: scene ranges (default :class:`SceneConfig`).
        noise_cfg: detector error model: an :class:`ErrorModelConfig` (the hand-made
            model, default) or a :class:`NoiseModel` (e.g. the MHP error bank).
        min_views: smallest view count drawn when ``sample(num_views=None)``.
        max_views: largest view count drawn when ``sample(num_views=None)``.
        augment: optional ``augment(poses, rng) -> poses`` applied to the drawn
            poses before placement, e.g. ``rumpl_ros.synth.augment.augment_poses``.

    Raises:
        ValueError: bad pose array or view range.
    """

    def __init__(
        self,
        poses: np.ndarray,
        scene_cfg: SceneConfig | None = None,
        noise_cfg: ErrorModelConfig | NoiseModel | None = None,
        *,
        min_views: int = 1,
        max_views: int = 8,
        augment: AugmentFn | None = None,
    ) -> None:
        arr = np.asarray(poses, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3) or arr.shape[0] == 0:
            raise ValueError(f"poses: expected (N, {NUM_JOINTS}, 3) with N >= 1, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("poses: contains non-finite values")
        if not 1 <= min_views <= max_views:
            raise ValueError(f"views: expected 1 <= min_views <= max_views, got {min_views}, {max_views}")
        self.poses = arr
        self.scene_cfg = scene_cfg if scene_cfg is not None else SceneConfig()
        self.noise_cfg = noise_cfg if noise_cfg is not None else ErrorModelConfig()
        self.min_views = int(min_views)
        self.max_views = int(max_views)
        self.augment = augment

    def _view_counts(self, rng: np.random.Generator, batch_size: int, num_views: int | tuple[int, int] | None):
        if num_views is None:
            lo, hi = self.min_views, self.max_views
        elif isinstance(num_views, (int, np.integer)):
            lo = hi = int(num_views)
        else:
            lo, hi = (int(x) for x in num_views)
        if not 1 <= lo <= hi:
            raise ValueError(f"num_views: expected an int >= 1 or (low, high) with 1 <= low <= high, got {num_views}")
        if lo == hi:
            return np.full(batch_size, lo, dtype=np.int64)
        return rng.integers(lo, hi + 1, size=batch_size)

    def sample(
        self, rng: np.random.Generator, batch_size: int, num_views: int | tuple[int, int] | None = None
    ) -> Batch:
        """Draw a batch.

        Args:
            rng: random generator (the only source of randomness).
            batch_size: number of samples ``B``.
            num_views: views per sample: an int (all samples), ``(low, high)``
                inclusive (drawn per sample, mixed in the batch), or ``None``
                for ``(min_views, max_views)``. ``V`` is the batch's largest count.
        """
        counts = self._view_counts(rng, batch_size, num_views)
        poses = self.poses[rng.integers(0, self.poses.shape[0], size=batch_size)]
        if self.augment is not None:
            poses = np.asarray(self.augment(poses, rng), dtype=np.float64)
        return self.render(rng, poses, counts)

    def render(self, rng: np.random.Generator, poses: np.ndarray, num_views: np.ndarray) -> Batch:
        """Place given poses in the room and observe them with fresh rigs.

        Args:
            rng: random generator.
            poses: (B, 17, 3) poses, world metres.
            num_views: (B,) real view count of each sample.
        """
        counts = np.asarray(num_views, dtype=np.int64)
        b = counts.shape[0]
        yaw, offset = sample_placement(rng, self.scene_cfg, b)
        joints = place_person(poses, yaw, offset)
        rig = sample_rig(rng, self.scene_cfg, counts, joints.mean(axis=1))
        px_true, depth = project_batch(rig, joints)
        if isinstance(self.noise_cfg, ErrorModelConfig):
            pixels, conf = corrupt_keypoints(
                rng, px_true, depth, rig.image_wh, rig.view_mask, joints, rig, self.noise_cfg
            )
        else:
            pixels, conf = self.noise_cfg.corrupt(rng, px_true, depth, rig.image_wh, rig.view_mask, joints, rig)
        return _assemble(joints, rig, pixels, conf)


def _assemble(joints: np.ndarray, rig, pixels: np.ndarray, conf: np.ndarray) -> Batch:
    """Rays, normalised points and masks from noisy pixels (pinhole, no distortion)."""
    vm = rig.view_mask
    K = rig.K
    fx, fy = K[..., 0, 0][..., None], K[..., 1, 1][..., None]
    y = (pixels[..., 1] - K[..., 1, 2][..., None]) / fy
    x = (pixels[..., 0] - K[..., 0, 2][..., None] - K[..., 0, 1][..., None] * y) / fx
    mask = np.isfinite(x) & np.isfinite(y) & (conf > 0) & vm[..., None]
    points_norm = np.stack([x, y], axis=-1)
    points_norm[~mask] = np.nan
    # d = R^T p / |p| with p = [x, y, 1]; |R^T p| = |p| (R orthonormal), so normalise p first (float32).
    xf = np.where(mask, x, 0.0).astype(np.float32)
    yf = np.where(mask, y, 0.0).astype(np.float32)
    p = np.stack([xf, yf, np.ones_like(xf)], axis=-1)
    p /= np.sqrt(xf * xf + yf * yf + 1)[..., None]
    d = p @ rig.R.astype(np.float32)  # (B, V, J, 3) @ (B, V, 3, 3): row vectors times R = (R^T p)^T
    d[~mask] = 0.0
    R = rig.R
    # Padded views keep the copy of a real camera that the rig holds there (finite, valid), masked out.
    centres = camera_centres(rig)
    projections = np.concatenate([R, rig.t[..., None]], axis=-1)
    wh = rig.image_wh.astype(np.float32)
    focal = (0.5 * (K[..., 0, 0] + K[..., 1, 1])).astype(np.float32)
    pixels = pixels.astype(np.float32)
    pixels[~mask] = np.nan
    return Batch(
        joints_world=joints.astype(np.float32),
        pixels=pixels,
        confidence=np.where(mask, conf, 0.0).astype(np.float32),
        joint_mask=mask,
        view_mask=vm.copy(),
        ray_dirs=d,
        cam_centres=centres.astype(np.float32),
        points_norm=points_norm,
        projections=projections,
        image_wh=wh,
        focal_px=focal,
    )


def iterate_eval_set(
    poses: np.ndarray,
    seed: int,
    num_views: int | tuple[int, int],
    n: int,
    *,
    batch_size: int = 1024,
    scene_cfg: SceneConfig | None = None,
    noise_cfg: ErrorModelConfig | None = None,
) -> Iterator[Batch]:
    """A deterministic evaluation set of ``n`` samples, yielded in batches.

    The poses are a seeded choice from ``poses`` (each pose once before any
    repeats, no augmentation); chunk ``k`` is drawn from
    ``default_rng([seed, k])``, so the set depends only on
    ``(poses, seed, num_views, n, batch_size)`` and the configs.

    Args:
        poses: (N, 17, 3) evaluation poses, world metres.
        seed: seed of the set.
        num_views: views per sample, an int or ``(low, high)`` inclusive.
        n: number of samples.
        batch_size: samples per yielded batch (the last one may be smaller).
        scene_cfg: scene ranges (default :class:`SceneConfig`).
        noise_cfg: error model (default :class:`ErrorModelConfig`).

    Yields:
        :class:`Batch` objects totalling ``n`` samples.
    """
    if n < 0 or batch_size < 1:
        raise ValueError(f"n must be >= 0 and batch_size >= 1, got n={n}, batch_size={batch_size}")
    lo, hi = (num_views, num_views) if isinstance(num_views, (int, np.integer)) else num_views
    gen = SyntheticBatchGenerator(poses, scene_cfg, noise_cfg, min_views=int(lo), max_views=int(hi))
    order = np.random.default_rng([seed, 2**31 - 1]).permutation(gen.poses.shape[0])
    idx = np.resize(order, n)
    for k, start in enumerate(range(0, n, batch_size)):
        rng = np.random.default_rng([seed, k])
        chunk = gen.poses[idx[start : start + batch_size]]
        counts = gen._view_counts(rng, chunk.shape[0], (lo, hi))
        yield gen.render(rng, chunk, counts)
