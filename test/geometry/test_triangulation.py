"""Plain and robust triangulation on synthetic rigs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rumpl_ros.geometry import (
    Camera,
    look_at_rotation,
    pixels_to_normalized,
    points_world_to_camera,
    project_points_world,
)
from rumpl_ros.geometry.triangulation import (
    triangulate_dlt,
    triangulate_pixels,
    triangulate_robust,
    triangulate_robust_normalized,
)

from .rigs import DISTORTIONS, body_points, ring_rig

PROPERTY = settings(max_examples=20, deadline=None)


def _observe(cams: list[Camera], pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(1, V, J, 2) pixels, (N, V, 2) normalised points and (V, 3, 4) projections of (J, 3) points."""
    px = np.stack([project_points_world(c, pts)[0] for c in cams])[None]
    norm = np.stack([pixels_to_normalized(c, px[0, i]) for i, c in enumerate(cams)], axis=1)
    proj = np.stack([c.projection_matrix for c in cams])
    return px, norm, proj


@PROPERTY
@given(
    model=st.sampled_from(sorted(DISTORTIONS)),
    num_views=st.integers(2, 6),
    seed=st.integers(0, 2**31 - 1),
)
def test_noise_free_is_exact(model: str, num_views: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    cams = ring_rig(num_views, model=model, rng=rng)
    pts = body_points(17, rng)
    px, norm, proj = _observe(cams, pts)
    w = rng.uniform(0.3, 1.0, (17, num_views))
    plain, ok = triangulate_dlt(norm, proj, w)
    assert ok.all()
    np.testing.assert_allclose(plain, pts, atol=1e-6)
    for error_model in ("relative", "pixel"):
        res = triangulate_robust(norm, proj, w, cams, error_model=error_model)
        assert res.valid.all() and res.inliers.all()
        np.testing.assert_allclose(res.points_world, pts, atol=1e-6)
        assert np.all(res.num_views == num_views)
        assert res.reprojection_error_px.max() < 1e-3
    out = triangulate_pixels(cams, px, w.T[None])
    np.testing.assert_allclose(out.points_world[0], pts, atol=1e-6)
    assert out.reprojection_error_px.max() < 1e-3


@pytest.mark.parametrize("num_views", [3, 4, 6])
def test_robust_rejects_an_outlier_view(num_views: int) -> None:
    rng = np.random.default_rng(num_views)
    cams = ring_rig(num_views, rng=rng)
    pts = body_points(17, rng)
    px, _, _ = _observe(cams, pts)
    bad = px.copy()
    bad[0, 1] += np.array([60.0, -45.0])  # view 1 is off by 75 px on every joint
    conf = np.full((1, num_views, 17), 0.9)
    res = triangulate_pixels(cams, bad, conf)
    np.testing.assert_allclose(res.points_world[0], pts, atol=1e-6)
    assert not res.inliers[0, :, 1].any()
    assert res.inliers[0, :, [i for i in range(num_views) if i != 1]].all()
    assert np.all(res.view_error_px[0, :, 1] > 50)
    # Plain DLT is pulled off by the same view.
    norm = np.stack([pixels_to_normalized(c, bad[0, i]) for i, c in enumerate(cams)], axis=1)
    plain, _ = triangulate_dlt(norm, np.stack([c.projection_matrix for c in cams]), np.full((17, num_views), 0.9))
    assert np.linalg.norm(plain - pts, axis=-1).min() > 0.005


def test_robust_rejects_two_outliers_among_six_views() -> None:
    rng = np.random.default_rng(7)
    cams = ring_rig(6, rng=rng)
    pts = body_points(17, rng)
    px, _, _ = _observe(cams, pts)
    px[0, 2] += 80.0
    px[0, 4, :, 1] -= 120.0
    res = triangulate_pixels(cams, px, np.ones((1, 6, 17)))
    np.testing.assert_allclose(res.points_world[0], pts, atol=1e-6)
    assert res.inliers[0, :, [0, 1, 3, 5]].all() and not res.inliers[0, :, [2, 4]].any()


def test_outlier_under_noise_beats_plain_dlt() -> None:
    rng = np.random.default_rng(11)
    cams = ring_rig(4, rng=rng)
    pts = body_points(200, rng)
    px, _, proj = _observe(cams, pts)
    noisy = px + rng.normal(0, 3.0, px.shape)
    wrong = rng.random(noisy.shape[:3]) < 0.1  # 10% of keypoints land 40-150 px away
    noisy[wrong] += rng.choice([-1, 1], (wrong.sum(), 2)) * rng.uniform(40, 150, (wrong.sum(), 2))
    conf = np.full((1, 4, 200), 0.8)
    robust = triangulate_pixels(cams, noisy, conf).points_world[0]
    norm = np.stack([pixels_to_normalized(c, noisy[0, i]) for i, c in enumerate(cams)], axis=1)
    plain, _ = triangulate_dlt(norm, proj, np.full((200, 4), 0.8))
    err_robust = np.linalg.norm(robust - pts, axis=-1)
    err_plain = np.linalg.norm(plain - pts, axis=-1)
    assert err_robust.mean() < 0.5 * err_plain.mean()
    assert np.percentile(err_robust, 90) < 0.25 * np.percentile(err_plain, 90)
    assert np.median(err_robust) < np.median(err_plain)


def test_confidence_threshold_and_missing_views() -> None:
    cams = ring_rig(4)
    pts = body_points(5)
    _, norm, proj = _observe(cams, pts)
    norm[:, 3] += 0.2  # view 3 is garbage but low-confidence: ignored, not voted on
    w = np.array([0.9, 0.9, 0.9, 0.1])
    res = triangulate_robust(norm, proj, np.tile(w, (5, 1)), cams, conf_threshold=0.2)
    np.testing.assert_allclose(res.points_world, pts, atol=1e-6)
    assert not res.inliers[:, 3].any() and np.all(np.isnan(res.view_error_px[:, 3]))
    # One usable view, or none: invalid, NaN, and no inliers.
    norm2 = norm.copy()
    norm2[0, 1:] = np.nan
    w2 = np.tile(w, (5, 1))
    w2[1] = 0.0
    res = triangulate_robust(norm2, proj, w2, cams)
    assert not res.valid[0] and not res.valid[1] and res.valid[2:].all()
    assert np.all(np.isnan(res.points_world[:2])) and not res.inliers[:2].any()
    assert np.all(res.num_views[:2] == 0) and np.all(np.isnan(res.reprojection_error_px[:2]))


def test_two_views_keep_both() -> None:
    cams = ring_rig(2)
    pts = body_points(4)
    _, norm, proj = _observe(cams, pts)
    norm[:, 1] += 0.01  # inconsistent, but nothing can be rejected with two views
    res = triangulate_robust(norm, proj, np.ones((4, 2)), cams)
    assert res.valid.all() and res.inliers.all() and np.all(res.num_views == 2)


def test_pixel_scale_forms_agree_and_per_point_projections() -> None:
    rng = np.random.default_rng(5)
    cams = ring_rig(4, rng=rng)
    pts = body_points(9, rng)
    _, norm, proj = _observe(cams, pts)
    norm = norm + rng.normal(0, 0.003, norm.shape)
    norm[2, 0] += 0.1
    w = rng.uniform(0.5, 1.0, (9, 4))
    focal = np.array([c.K[0, 0] for c in cams])
    ref = triangulate_robust(norm, proj, w, focal, reproj_threshold_px=25.0)
    for scale in (np.tile(focal, (9, 1)),):
        other = triangulate_robust(norm, np.broadcast_to(proj, (9, 4, 3, 4)), w, scale, reproj_threshold_px=25.0)
        np.testing.assert_allclose(other.points_world, ref.points_world, atol=1e-12)
        np.testing.assert_array_equal(other.inliers, ref.inliers)
    assert not ref.inliers[2, 0]
    alias = triangulate_robust_normalized(norm, proj, w, 1000.0)
    assert alias.points_world.shape == (9, 3) and alias.valid.all()


def test_behind_the_cameras_is_invalid() -> None:
    # A stereo pair looking along +x; points behind it still have normalised coordinates.
    R = look_at_rotation(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    cams = [
        Camera(f"s{i}", [[800, 0, 640], [0, 800, 360], [0, 0, 1]], [], (1280, 720), R, -R @ np.array([0.0, y, 1.0]))
        for i, y in enumerate((-0.3, 0.3))
    ]
    behind = np.array([[-3.0, 0.2, 1.1], [-2.0, -0.5, 0.7]])
    cam_pts = np.stack([points_world_to_camera(c, behind) for c in cams], axis=1)  # (2, V, 3)
    norm = cam_pts[..., :2] / cam_pts[..., 2:]
    proj = np.stack([c.projection_matrix for c in cams])
    res = triangulate_robust(norm, proj, np.ones((2, 2)), cams)
    assert not res.valid.any() and np.all(np.isnan(res.points_world))
    _, ok = triangulate_dlt(norm, proj, np.ones((2, 2)))
    assert not ok.any()


def test_input_validation() -> None:
    cams = ring_rig(3)
    norm = np.zeros((5, 3, 2))
    proj = np.stack([c.projection_matrix for c in cams])
    w = np.ones((5, 3))
    with pytest.raises(ValueError, match=r"points_norm: expected \(N, V, 2\)"):
        triangulate_robust(np.zeros((5, 3)), proj, w, cams)
    with pytest.raises(ValueError, match="projections"):
        triangulate_robust(norm, proj[:2], w, cams)
    with pytest.raises(ValueError, match="weights"):
        triangulate_robust(norm, proj, w[:, :2], cams)
    with pytest.raises(ValueError, match="pixel_scale"):
        triangulate_robust(norm, proj, w, cams[:2])
    with pytest.raises(ValueError, match="pixel_scale"):
        triangulate_robust(norm, proj, w, np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="min_views"):
        triangulate_robust(norm, proj, w, cams, min_views=1)
    with pytest.raises(ValueError, match="not both"):
        triangulate_robust(norm, proj, w, cams, reproj_threshold_px=10.0, reproj_threshold_m=0.1)
    with pytest.raises(ValueError, match="reproj_threshold_m must be positive"):
        triangulate_robust(norm, proj, w, cams, reproj_threshold_m=0.0)
    with pytest.raises(ValueError, match="error_model"):
        triangulate_robust(norm, proj, w, cams, error_model="huber")
    with pytest.raises(ValueError, match=r"pixels: expected \(P, V, J, 2\)"):
        triangulate_pixels(cams, np.zeros((3, 17, 2)), np.zeros((3, 17)))
    with pytest.raises(ValueError, match="2 cameras"):
        triangulate_pixels(cams[:2], np.zeros((1, 3, 17, 2)), np.zeros((1, 3, 17)))


def test_empty_batch() -> None:
    cams = ring_rig(3)
    proj = np.stack([c.projection_matrix for c in cams])
    res = triangulate_robust(np.zeros((0, 3, 2)), proj, np.zeros((0, 3)), cams)
    assert res.points_world.shape == (0, 3) and res.inliers.shape == (0, 3)
    out = triangulate_pixels(cams, np.zeros((0, 3, 17, 2)), np.zeros((0, 3, 17)))
    assert out.points_world.shape == (0, 17, 3) and out.view_error_px.shape == (0, 17, 3)
