"""Scene sampler: placement, rig ranges, azimuth separation, batched projection."""

from __future__ import annotations

import numpy as np
import pytest
from synth_helpers import STANDING

from rumpl_ros.geometry import project_points_world
from rumpl_ros.synth.scene import (
    Rig,
    SceneConfig,
    camera_centres,
    place_person,
    project_batch,
    rig_to_cameras,
    sample_placement,
    sample_rig,
)


def _scene(seed: int, b: int, views: int | np.ndarray, cfg: SceneConfig | None = None):
    rng = np.random.default_rng(seed)
    cfg = cfg or SceneConfig()
    yaw, offset = sample_placement(rng, cfg, b)
    joints = place_person(np.broadcast_to(STANDING, (b, 17, 3)), yaw, offset)
    counts = np.full(b, views) if np.isscalar(views) else np.asarray(views)
    rig = sample_rig(rng, cfg, counts, joints.mean(axis=1))
    return joints, rig, cfg


def _in_image(pixels: np.ndarray, wh: np.ndarray) -> np.ndarray:
    return np.all((pixels >= 0) & (pixels <= wh[..., None, :]), axis=-1)


def test_place_person_rotates_about_pelvis_and_moves_it() -> None:
    poses = np.broadcast_to(STANDING, (3, 17, 3))
    yaw = np.array([0.0, np.pi / 2, -2.0])
    offset = np.array([[1.0, 2.0], [-3.0, 0.5], [0.0, 0.0]])
    out = place_person(poses, yaw, offset)
    np.testing.assert_allclose(0.5 * (out[:, 11, :2] + out[:, 12, :2]), offset, atol=1e-12)
    np.testing.assert_allclose(out[..., 2], poses[..., 2])
    dist = np.linalg.norm(out[:, :, None] - out[:, None], axis=-1)
    np.testing.assert_allclose(dist, np.linalg.norm(poses[:, :, None] - poses[:, None], axis=-1), atol=1e-12)
    # 90 degrees counter-clockwise: the nose (facing +x) now points to +y.
    assert out[1, 0, 1] - offset[1, 1] == pytest.approx(0.10)


def test_project_batch_matches_camera_projection() -> None:
    joints, rig, _ = _scene(0, 6, np.array([1, 3, 8, 2, 5, 4]))
    pixels, depth = project_batch(rig, joints)
    assert pixels.shape == (6, 8, 17, 2) and depth.shape == (6, 8, 17)
    for b in range(6):
        cams = rig_to_cameras(rig, b)
        assert len(cams) == int(rig.view_mask[b].sum())
        for v, cam in zip(np.flatnonzero(rig.view_mask[b]), cams, strict=True):
            px, z = project_points_world(cam, joints[b])
            np.testing.assert_allclose(pixels[b, v], px, atol=1e-9)
            np.testing.assert_allclose(depth[b, v], z, atol=1e-12)
    assert np.all(np.isnan(pixels[~rig.view_mask]))


def test_rig_is_valid_and_padded() -> None:
    counts = np.array([1, 8, 3, 5])
    _, rig, _ = _scene(1, 4, counts)
    assert isinstance(rig, Rig)
    assert rig.K.shape == (4, 8, 3, 3) and rig.R.shape == (4, 8, 3, 3) and rig.t.shape == (4, 8, 3)
    assert rig.image_wh.shape == (4, 8, 2) and rig.view_mask.shape == (4, 8)
    np.testing.assert_array_equal(rig.view_mask.sum(axis=1), counts)
    np.testing.assert_array_equal(rig.view_mask, np.arange(8)[None] < counts[:, None])
    eye = np.eye(3)
    np.testing.assert_allclose(rig.R @ np.swapaxes(rig.R, -1, -2), np.broadcast_to(eye, rig.R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rig.R), 1.0, atol=1e-12)
    for arr in rig:
        assert np.all(np.isfinite(arr))


def test_camera_ranges() -> None:
    joints, rig, cfg = _scene(2, 2000, 4)
    centre = joints.mean(axis=1)
    C = camera_centres(rig)
    assert np.all((C[..., 2] >= cfg.camera_height_m[0]) & (C[..., 2] <= cfg.camera_height_m[1]))
    horizontal = np.linalg.norm(C[..., :2] - centre[:, None, :2], axis=-1)
    assert np.all((horizontal >= cfg.camera_distance_m[0] - 1e-9) & (horizontal <= cfg.camera_distance_m[1] + 1e-9))
    wh = rig.image_wh.reshape(-1, 2)
    assert {tuple(map(int, s)) for s in wh} == set(cfg.image_sizes)
    fx, fy = rig.K[..., 0, 0], rig.K[..., 1, 1]
    np.testing.assert_allclose(fy / fx, 1.0, atol=0.01)
    fov = np.rad2deg(2 * np.arctan(0.5 * rig.image_wh.max(axis=-1) / fx))
    assert fov.min() >= cfg.fov_long_side_deg[0] - 1e-6 and fov.max() <= cfg.fov_long_side_deg[1] + 1e-6
    pp = rig.K[..., :2, 2] / rig.image_wh
    assert np.all(np.abs(pp - 0.5) < 0.06)
    # Roll: angle of the optical x axis out of the horizontal plane.
    roll = np.rad2deg(np.arcsin(np.clip(rig.R[..., 0, 2], -1, 1)))
    assert np.abs(roll).max() <= cfg.roll_max_deg + 1e-6
    assert 1.5 < np.std(roll) < 3.5


def test_cameras_look_at_person() -> None:
    joints, rig, cfg = _scene(3, 2000, 4)
    pixels, depth = project_batch(rig, joints)
    assert np.all(depth > 0.5)
    inside = _in_image(pixels, rig.image_wh)
    assert inside.mean() > 0.95
    assert np.mean(inside.all(axis=-1)) > 0.85  # most views see the whole body
    # The body centre projects near the image centre: within the jitter's angle.
    centre_px, _ = project_batch(rig, joints.mean(axis=1, keepdims=True))
    off = np.linalg.norm(centre_px[:, :, 0] - rig.K[..., :2, 2], axis=-1) / rig.K[..., 0, 0]
    max_angle = np.arctan(np.sqrt(3) * cfg.target_jitter_m / cfg.camera_distance_m[0])
    assert np.all(off <= np.tan(max_angle) * 1.05)
    assert np.median(off) < 0.1


def test_person_fill_range() -> None:
    joints, rig, cfg = _scene(4, 2000, 4)
    pixels, _ = project_batch(rig, joints)
    height = (pixels[..., 1].max(axis=-1) - pixels[..., 1].min(axis=-1)) / rig.image_wh[..., 1]
    assert np.quantile(height, 0.02) > 0.5 * cfg.person_fill[0]
    assert np.quantile(height, 0.99) < 1.5 * cfg.person_fill[1]


def _min_azimuth_gap_deg(rig: Rig, joints: np.ndarray) -> np.ndarray:
    C = camera_centres(rig)
    rel = C[..., :2] - joints.mean(axis=1)[:, None, :2]
    az = np.arctan2(rel[..., 1], rel[..., 0])
    gaps = np.full(len(az), np.inf)
    for b in range(len(az)):
        a = np.sort(az[b, rig.view_mask[b]])
        if len(a) > 1:
            gaps[b] = np.rad2deg(np.min(np.diff(np.r_[a, a[0] + 2 * np.pi])))
    return gaps


@pytest.mark.parametrize("views", [2, 5, 8])
def test_azimuth_separation(views: int) -> None:
    joints, rig, cfg = _scene(5, 500, views)
    gaps = _min_azimuth_gap_deg(rig, joints)
    assert gaps.min() >= cfg.min_azimuth_sep_deg - 1e-6


def test_azimuth_separation_relaxed_when_impossible() -> None:
    cfg = SceneConfig(min_azimuth_sep_deg=60.0)
    joints, rig, _ = _scene(6, 300, 8, cfg)
    gaps = _min_azimuth_gap_deg(rig, joints)
    assert gaps.min() >= 0.9 * 45.0 - 1e-6


def test_view_order_is_shuffled() -> None:
    joints, rig, _ = _scene(7, 400, 3)
    rel = camera_centres(rig)[..., :2] - joints.mean(axis=1)[:, None, :2]
    az = np.arctan2(rel[..., 1], rel[..., 0])
    ccw = np.mod(az[:, 1] - az[:, 0], 2 * np.pi) < np.pi
    assert 0.3 < ccw.mean() < 0.7


def test_seeded_reproducibility() -> None:
    _, rig_a, _ = _scene(8, 16, 4)
    _, rig_b, _ = _scene(8, 16, 4)
    _, rig_c, _ = _scene(9, 16, 4)
    for a, b in zip(rig_a, rig_b, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.allclose(rig_a.t, rig_c.t)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"camera_height_m": (3.0, 1.0)}, "camera_height_m"),
        ({"camera_distance_m": (0.0, 3.0)}, "camera_distance_m"),
        ({"fov_long_side_deg": (40.0, 190.0)}, "fov_long_side_deg"),
        ({"image_size_probs": (1.0,)}, "image_size_probs"),
    ],
)
def test_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SceneConfig(**kwargs)


def test_bad_shapes_raise() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="person_centre_world"):
        sample_rig(rng, SceneConfig(), np.array([2, 3]), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="num_views"):
        sample_rig(rng, SceneConfig(), np.array([0, 3]), np.zeros((2, 3)))
    _, rig, _ = _scene(0, 2, 2)
    with pytest.raises(ValueError, match="points_world"):
        project_batch(rig, np.zeros((3, 17, 3)))
