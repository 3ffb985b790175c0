"""3D pose augmentations: shapes, invariants, requested bone lengths, reproducibility."""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.skeleton import COCO17_LEFT_RIGHT_PAIRS, joint_index
from rumpl_ros.synth.augment import (
    BONE_NAMES,
    LIMB_SEGMENTS,
    AugmentConfig,
    augment_poses,
    mirror_poses,
    mix_upper_lower,
    perturb_limb_angles,
    rotate_yaw,
    scale_body,
    scale_bone_lengths,
)

#: A standing person facing +x (REP-103), left on +y, metres.
STANDING = np.array(
    [
        [0.10, 0.00, 1.62],  # nose
        [0.08, 0.03, 1.65],
        [0.08, -0.03, 1.65],  # eyes
        [0.00, 0.07, 1.62],
        [0.00, -0.07, 1.62],  # ears
        [0.00, 0.19, 1.42],
        [0.00, -0.19, 1.42],  # shoulders
        [0.00, 0.22, 1.13],
        [0.00, -0.22, 1.13],  # elbows
        [0.05, 0.22, 0.88],
        [0.05, -0.22, 0.88],  # wrists
        [0.00, 0.10, 0.92],
        [0.00, -0.10, 0.92],  # hips
        [0.02, 0.10, 0.50],
        [0.02, -0.10, 0.50],  # knees
        [0.00, 0.10, 0.08],
        [0.00, -0.10, 0.08],  # ankles
    ]
)


def _batch(b: int = 16, seed: int = 0) -> np.ndarray:
    """Standing poses, each turned and shifted at random, with small joint noise."""
    rng = np.random.default_rng(seed)
    poses = rotate_yaw(np.repeat(STANDING[None], b, axis=0), rng.uniform(-np.pi, np.pi, b))
    poses = poses + rng.uniform(-2, 2, (b, 1, 3)) * np.array([1.0, 1.0, 0.0])
    return poses + rng.normal(0, 0.01, poses.shape)


def _length(poses: np.ndarray, a: str, b: str) -> np.ndarray:
    return np.linalg.norm(poses[:, joint_index(a)] - poses[:, joint_index(b)], axis=-1)


def test_mirror_twice_is_identity() -> None:
    poses = _batch()
    np.testing.assert_allclose(mirror_poses(mirror_poses(poses)), poses, atol=1e-12)


def test_mirror_swaps_sides_and_keeps_left_on_the_left() -> None:
    mirrored = mirror_poses(STANDING[None])[0]
    for left, right in COCO17_LEFT_RIGHT_PAIRS:
        np.testing.assert_allclose(mirrored[left], STANDING[right] * [1, -1, 1])
    # For a symmetric pose the mirror is the pose itself (labels swap, positions reflect).
    symmetric = STANDING.copy()
    symmetric[9:11, 0] = 0.05
    np.testing.assert_allclose(mirror_poses(symmetric[None])[0], symmetric, atol=1e-12)


def test_yaw_keeps_heights_and_hip_centre() -> None:
    poses = _batch()
    turned = rotate_yaw(poses, np.full(len(poses), 1.0))
    np.testing.assert_allclose(turned[..., 2], poses[..., 2])
    np.testing.assert_allclose(turned[:, 11:13].mean(1), poses[:, 11:13].mean(1), atol=1e-12)
    np.testing.assert_allclose(
        _length(turned, "left_wrist", "right_ankle"), _length(poses, "left_wrist", "right_ankle")
    )


def test_bone_lengths_scaled_as_requested() -> None:
    poses = _batch(8)
    rng = np.random.default_rng(3)
    factors = rng.uniform(0.7, 1.3, (8, len(BONE_NAMES)))
    out = scale_bone_lengths(poses, factors)
    f = {name: factors[:, k] for k, name in enumerate(BONE_NAMES)}
    for side in ("left", "right"):
        np.testing.assert_allclose(
            _length(out, f"{side}_hip", f"{side}_knee"),
            f[f"{side}_thigh"] * _length(poses, f"{side}_hip", f"{side}_knee"),
        )
        np.testing.assert_allclose(
            _length(out, f"{side}_knee", f"{side}_ankle"),
            f[f"{side}_shin"] * _length(poses, f"{side}_knee", f"{side}_ankle"),
        )
        np.testing.assert_allclose(
            _length(out, f"{side}_shoulder", f"{side}_elbow"),
            f[f"{side}_upper_arm"] * _length(poses, f"{side}_shoulder", f"{side}_elbow"),
        )
        np.testing.assert_allclose(
            _length(out, f"{side}_elbow", f"{side}_wrist"),
            f[f"{side}_forearm"] * _length(poses, f"{side}_elbow", f"{side}_wrist"),
        )
    np.testing.assert_allclose(
        _length(out, "left_hip", "right_hip"), f["pelvis"] * _length(poses, "left_hip", "right_hip")
    )
    np.testing.assert_allclose(
        _length(out, "left_shoulder", "right_shoulder"),
        f["shoulders"] * _length(poses, "left_shoulder", "right_shoulder"),
    )
    np.testing.assert_allclose(
        _length(out, "left_ear", "right_ear"), f["head"] * _length(poses, "left_ear", "right_ear")
    )
    trunk = np.linalg.norm(out[:, 5:7].mean(1) - out[:, 11:13].mean(1), axis=-1)
    np.testing.assert_allclose(
        trunk, f["trunk"] * np.linalg.norm(poses[:, 5:7].mean(1) - poses[:, 11:13].mean(1), axis=-1)
    )
    # Bone directions are kept and the hip centre does not move.
    np.testing.assert_allclose(out[:, 11:13].mean(1), poses[:, 11:13].mean(1), atol=1e-12)
    d_in = poses[:, 13] - poses[:, 11]
    d_out = out[:, 13] - out[:, 11]
    np.testing.assert_allclose(np.cross(d_in, d_out), 0.0, atol=1e-12)


def test_unit_factors_are_identity() -> None:
    poses = _batch()
    np.testing.assert_allclose(scale_bone_lengths(poses, np.ones((len(poses), len(BONE_NAMES)))), poses, atol=1e-12)


def test_limb_angles_keep_bone_lengths() -> None:
    poses = _batch()
    out = perturb_limb_angles(poses, np.random.default_rng(1), sigma_deg=10.0)
    for _name, pivot, moved in LIMB_SEGMENTS:
        before = np.linalg.norm(poses[:, moved[0]] - poses[:, pivot], axis=-1)
        np.testing.assert_allclose(np.linalg.norm(out[:, moved[0]] - out[:, pivot], axis=-1), before)
    assert not np.allclose(out, poses)
    np.testing.assert_allclose(out[:, :7], poses[:, :7])  # face and shoulders untouched
    np.testing.assert_allclose(out[:, 11:13], poses[:, 11:13])  # hips untouched


def test_body_scale_keeps_feet_on_ground() -> None:
    poses = _batch()
    out = scale_body(poses, np.full(len(poses), 1.2), ankle_height_m=0.08)
    ankle_in = np.minimum(poses[:, 15, 2], poses[:, 16, 2])
    ground = ankle_in - 0.08
    np.testing.assert_allclose(np.minimum(out[:, 15, 2], out[:, 16, 2]) - ground, 1.2 * 0.08)
    np.testing.assert_allclose(_length(out, "nose", "left_ankle"), 1.2 * _length(poses, "nose", "left_ankle"))


def test_mix_keeps_lower_body_and_bounds_relative_yaw() -> None:
    poses = _batch(8)
    partner = np.roll(np.arange(8), 1)
    out = mix_upper_lower(poses, partner, max_relative_yaw_deg=30.0)
    np.testing.assert_allclose(out[:, 11:], poses[:, 11:])  # own legs
    # Upper body is the partner's, rigidly moved: arm lengths are the partner's.
    np.testing.assert_allclose(
        _length(out, "left_shoulder", "left_wrist"), _length(poses[partner], "left_shoulder", "left_wrist")
    )
    hips = out[:, 11] - out[:, 12]
    shoulders = out[:, 5] - out[:, 6]
    relative = np.arctan2(
        hips[:, 0] * shoulders[:, 1] - hips[:, 1] * shoulders[:, 0], np.sum(hips[:, :2] * shoulders[:, :2], axis=1)
    )
    assert np.all(np.abs(relative) <= np.deg2rad(30.0) + 1e-9)
    # The upper body sits on the own hip centre at the partner's trunk height.
    trunk_out = out[:, 5:7].mean(1) - out[:, 11:13].mean(1)
    trunk_partner = poses[partner, 5:7].mean(1) - poses[partner, 11:13].mean(1)
    np.testing.assert_allclose(trunk_out[:, 2], trunk_partner[:, 2])


@pytest.mark.parametrize("batch", [1, 5, 64])
def test_augment_shapes_finite_and_dtype(batch: int) -> None:
    poses = _batch(batch).astype(np.float32)
    cfg = AugmentConfig(p_mix=0.5, p_bone_scale=1.0, p_limb_angle=1.0)
    out = augment_poses(poses, np.random.default_rng(0), cfg)
    assert out.shape == poses.shape and out.dtype == np.float32
    assert np.isfinite(out).all()
    assert not np.shares_memory(out, poses)


def test_augment_is_reproducible() -> None:
    poses = _batch(32)
    a = augment_poses(poses, np.random.default_rng(42))
    b = augment_poses(poses, np.random.default_rng(42))
    c = augment_poses(poses, np.random.default_rng(43))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_augment_disabled_is_copy() -> None:
    poses = _batch()
    np.testing.assert_allclose(augment_poses(poses, np.random.default_rng(0), AugmentConfig.disabled()), poses)


def test_augment_keeps_ground_and_drops_to_floor() -> None:
    poses = _batch(64)
    cfg = AugmentConfig(p_mix=0.5, p_bone_scale=1.0, p_limb_angle=1.0, p_body_scale=0.0)
    out = augment_poses(poses, np.random.default_rng(5), cfg)
    np.testing.assert_allclose(np.minimum(out[:, 15, 2], out[:, 16, 2]), np.minimum(poses[:, 15, 2], poses[:, 16, 2]))
    dropped = augment_poses(poses, np.random.default_rng(5), AugmentConfig(drop_to_floor=True, floor_z_m=0.0))
    np.testing.assert_allclose(dropped[..., 2].min(axis=1), 0.0, atol=1e-12)


def test_bad_config_and_shape() -> None:
    with pytest.raises(ValueError, match="p_mirror"):
        AugmentConfig(p_mirror=1.5)
    with pytest.raises(ValueError, match=r"poses must be \(B, 17, 3\)"):
        augment_poses(np.zeros((2, 16, 3)), np.random.default_rng(0))


def test_bone_overrides_widen_only_the_named_bones() -> None:
    poses = _batch(512, seed=3)
    only_bones = {"p_mix": 0.0, "p_limb_angle": 0.0, "p_body_scale": 0.0, "p_mirror": 0.0, "p_yaw": 0.0,
                  "p_bone_scale": 1.0}
    base = augment_poses(poses, np.random.default_rng(9), AugmentConfig(**only_bones))
    wide_cfg = AugmentConfig(**only_bones, bone_overrides=(("pelvis", 0.2, 1.6),
                                                           ("left_forearm", 0.15, 1.5), ("right_forearm", 0.15, 1.5)))
    wide = augment_poses(poses, np.random.default_rng(9), wide_cfg)
    hip_base, hip_wide = _length(base, "left_hip", "right_hip"), _length(wide, "left_hip", "right_hip")
    assert np.std(np.log(hip_wide)) > 2.0 * np.std(np.log(hip_base))
    assert hip_wide.max() / np.median(hip_wide) > 1.35  # past the default clip of 1.3
    arm_base, arm_wide = _length(base, "left_elbow", "left_wrist"), _length(wide, "left_elbow", "left_wrist")
    assert np.std(np.log(arm_wide)) > 1.8 * np.std(np.log(arm_base))
    # Same random draws: the bones not overridden keep their lengths exactly.
    np.testing.assert_allclose(_length(wide, "left_knee", "left_ankle"), _length(base, "left_knee", "left_ankle"))
    np.testing.assert_allclose(_length(wide, "left_shoulder", "left_elbow"),
                               _length(base, "left_shoulder", "left_elbow"))
    with pytest.raises(ValueError, match="bone_overrides"):
        AugmentConfig(bone_overrides=(("tail", 0.1, 1.2),))
    with pytest.raises(ValueError, match="bone_overrides"):
        AugmentConfig(bone_overrides=(("pelvis", 0.1, 0.5),))
