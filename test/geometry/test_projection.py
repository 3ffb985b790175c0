"""Projection, undistortion and world rays: round trips over random rigs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rumpl_ros.geometry import (
    Camera,
    distort_normalized,
    normalized_to_pixels,
    pixels_to_normalized,
    pixels_to_rays_world,
    points_world_to_camera,
    project_points_world,
)

from .rigs import DISTORTIONS, body_points, ring_rig

MODELS = sorted(DISTORTIONS)
PROPERTY = settings(max_examples=25, deadline=None)


def _random_distortion(model: str, scale: float) -> list[float]:
    base = np.asarray(DISTORTIONS[model])
    return list(base * scale)


@PROPERTY
@given(model=st.sampled_from(MODELS), seed=st.integers(0, 2**31 - 1), scale=st.floats(0.0, 1.5))
def test_project_then_unproject_round_trip(model: str, seed: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    cams = ring_rig(3, model=model, rng=rng)
    pts = body_points(30, rng)
    for cam in cams:
        cam = Camera(cam.name, cam.K, _random_distortion(model, scale), cam.image_size, cam.R, cam.t, model)
        px, depth = project_points_world(cam, pts)
        assert np.all(depth > 0) and np.all(np.isfinite(px))
        xy = pixels_to_normalized(cam, px)
        cam_pts = points_world_to_camera(cam, pts)
        np.testing.assert_allclose(xy, cam_pts[:, :2] / cam_pts[:, 2:], atol=1e-8)
        np.testing.assert_allclose(normalized_to_pixels(cam, xy), px, atol=1e-3)  # sub-pixel (1e-3 px)


@PROPERTY
@given(model=st.sampled_from(MODELS), seed=st.integers(0, 2**31 - 1))
def test_rays_pass_through_the_points(model: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = body_points(20, rng)
    for cam in ring_rig(3, model=model, rng=rng):
        px, _ = project_points_world(cam, pts)
        origins, dirs = pixels_to_rays_world(cam, px)
        np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, atol=1e-12)
        np.testing.assert_allclose(origins, np.broadcast_to(cam.centre_world, origins.shape), atol=1e-12)
        to_point = pts - origins
        along = np.sum(to_point * dirs, axis=-1)
        assert np.all(along > 0)  # the ray points from the camera towards the scene
        miss = np.linalg.norm(to_point - along[:, None] * dirs, axis=-1)
        assert miss.max() < 1e-6  # metres


@pytest.mark.parametrize("model", MODELS)
def test_pixels_inside_image_round_trip(model: str) -> None:
    """Every image pixel the model can produce undistorts and re-distorts to itself."""
    cam = ring_rig(1, model=model)[0]
    rng = np.random.default_rng(3)
    w, h = cam.image_size
    px = rng.uniform([0, 0], [w, h], (2000, 2))
    if model == "equidistant":  # keep pixels less than ~75 degrees off axis (theta_d < 1.3 rad)
        px = px[np.hypot(*(px - cam.K[:2, 2]).T) < 1.3 * cam.K[0, 0]]
    xy = pixels_to_normalized(cam, px)
    ok = np.all(np.isfinite(xy), axis=-1)
    assert ok.mean() > 0.95
    np.testing.assert_allclose(normalized_to_pixels(cam, xy[ok]), px[ok], atol=2e-3)


def test_unreachable_pixels_are_nan() -> None:
    # Strong barrel distortion folds over: the image corners lie beyond the fold.
    cam = Camera("fold", [[800, 0, 640], [0, 800, 360], [0, 0, 1]], [-0.4, 0.2, 0, 0, -0.05], (1280, 720))
    xy = pixels_to_normalized(cam, np.array([[0.0, 0.0], [640.0, 360.0], [np.nan, 1.0]]))
    assert np.all(np.isnan(xy[0])) and np.all(np.isnan(xy[2]))
    np.testing.assert_allclose(xy[1], 0.0, atol=1e-12)
    # A fisheye pixel 100 degrees off axis has no point on the z = 1 plane.
    fish = Camera(
        "fish", [[300, 0, 640], [0, 300, 360], [0, 0, 1]], [0, 0, 0, 0], (1280, 720), distortion_model="equidistant"
    )
    theta_d = np.deg2rad(100)
    assert np.all(np.isnan(pixels_to_normalized(fish, np.array([640 + 300 * theta_d, 360.0]))))


def test_behind_camera_is_nan_and_shapes_batch() -> None:
    cam = ring_rig(1)[0]
    behind = cam.centre_world - 2.0 * cam.R[2]  # two metres behind the optical centre
    px, depth = project_points_world(cam, np.stack([behind, body_points(1)[0]]))
    assert depth[0] < 0 and np.all(np.isnan(px[0])) and np.all(np.isfinite(px[1]))
    batch = body_points(24).reshape(2, 3, 4, 3)
    px, depth = project_points_world(cam, batch)
    assert px.shape == (2, 3, 4, 2) and depth.shape == (2, 3, 4)
    assert pixels_to_normalized(cam, px).shape == (2, 3, 4, 2)
    origins, dirs = pixels_to_rays_world(cam, px)
    assert origins.shape == dirs.shape == (2, 3, 4, 3)
    with pytest.raises(ValueError, match=r"expected shape \(\.\.\., 3\)"):
        project_points_world(cam, np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"expected shape \(\.\.\., 2\)"):
        pixels_to_normalized(cam, np.zeros(3))


def test_distortion_models_match_opencv() -> None:
    import cv2

    rng = np.random.default_rng(4)
    xy = rng.uniform(-0.6, 0.6, (50, 2))
    obj = np.concatenate([xy, np.ones((50, 1))], axis=1).reshape(-1, 1, 3)
    for model in MODELS:
        cam = ring_rig(1, model=model)[0]
        K = cam.K.copy()
        K[0, 1] = 0.0  # OpenCV's projectPoints ignores the skew
        cam = Camera(cam.name, K, cam.D, cam.image_size, distortion_model=model)
        ours = normalized_to_pixels(cam, xy)
        if model == "equidistant":
            ref, _ = cv2.fisheye.projectPoints(obj, np.zeros(3), np.zeros(3), cam.K, cam.D)
        else:
            ref, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), cam.K, cam.D)
        np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-6, err_msg=model)
        np.testing.assert_allclose(distort_normalized(cam, np.zeros((1, 2))), 0.0, atol=1e-15)
