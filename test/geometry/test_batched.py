"""Batched geometry entries give exactly what their per-camera / full counterparts give."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from rumpl_ros.geometry import Camera, pixels_to_normalized
from rumpl_ros.geometry.projection import CameraBatch
from rumpl_ros.geometry.triangulation import triangulate_robust, triangulate_robust_points
from rumpl_ros.model import preprocessing
from rumpl_ros.model.errors import ModelError

from .rigs import ring_rig
from .triangulation_cases import OPTIONS, inputs


def _mixed_rig() -> list[Camera]:
    cams = [
        *ring_rig(3, model="plumb_bob"),
        *ring_rig(2, model="rational_polynomial"),
        *ring_rig(2, model="equidistant"),
    ]
    plain = ring_rig(2, rng=np.random.default_rng(5))
    cams += [Camera(c.name + "_plain", c.K, np.zeros(5), c.image_size, R=c.R, t=c.t) for c in plain]
    strong = ring_rig(1, rng=np.random.default_rng(6))[0]
    cams.append(Camera("strong", strong.K, [-0.45, 0.2, 0.0, 0.0, -0.04], strong.image_size, R=strong.R, t=strong.t))
    return cams


def _normalize(kind: str) -> Callable[..., np.ndarray]:
    """``pixels_to_normalized_many`` itself ("numpy") or the undistortion kernel's wrapper ("native")."""
    try:
        return preprocessing.select(kind).normalize
    except ModelError as exc:
        pytest.skip(str(exc))


@pytest.mark.parametrize("kind", ["numpy", "native"])
def test_pixels_to_normalized_many_equals_per_camera_calls(kind: str) -> None:
    """The reference (numpy / OpenCV) and the kernel's wrapper (test/native: more cases) == per-camera calls."""
    many = _normalize(kind)
    cams = _mixed_rig()
    rng = np.random.default_rng(0)
    # Pixels inside, far outside (beyond the lens models' range) and NaN, in every camera.
    px = np.stack([np.c_[rng.uniform(-3000, 5000, 400), rng.uniform(-3000, 4000, 400)] for _ in cams])
    px[:, ::9] = np.nan
    px[:, 4::13, 1] = np.nan
    want = np.stack([pixels_to_normalized(c, px[i]) for i, c in enumerate(cams)])
    assert np.isnan(want).any() and np.isfinite(want).any()
    for arg in (cams, CameraBatch(cams)):
        got = many(arg, px)
        np.testing.assert_array_equal(got, want)  # bit for bit, NaN where per-camera is NaN
    got = many(cams, px.reshape(len(cams), 20, 20, 2))
    np.testing.assert_array_equal(got.reshape(px.shape), want)


@pytest.mark.parametrize("kind", ["numpy", "native"])
def test_pixels_to_normalized_many_shapes(kind: str) -> None:
    many = _normalize(kind)
    cams = ring_rig(2)
    assert many(cams, np.zeros((2, 0, 2))).shape == (2, 0, 2)
    with pytest.raises(ValueError, match="2 cameras"):
        many(cams, np.zeros((3, 5, 2)))
    with pytest.raises(ValueError, match="pixels"):
        many(cams, np.zeros((2, 5, 3)))
    with pytest.raises(ValueError, match="pixels"):
        many(cams, np.zeros(2))


def test_camera_batch_flags_the_cameras_that_need_opencv() -> None:
    cams = _mixed_rig()
    batch = CameraBatch(cams)
    plain = {i for i, c in enumerate(cams) if c.name.endswith("_plain")}
    assert set(batch.distorted) == set(range(len(cams))) - plain
    assert all(cams[i].distortion_model != "equidistant" for i in batch.polynomial)
    assert batch.coefficients.shape == (len(batch.polynomial), 8, 1)


@pytest.mark.parametrize("case", range(len(OPTIONS)), ids=[o[0] for o in OPTIONS])
def test_points_only_entry_equals_the_full_result(case: int) -> None:
    _, views, opts, per_point = OPTIONS[case]
    norm, proj, w, focal = inputs(views, 100 + case, per_point)
    full = triangulate_robust(norm, proj, w, focal, **opts)
    pts, valid = triangulate_robust_points(norm, proj, w, focal, **opts)
    np.testing.assert_array_equal(valid, full.valid)
    np.testing.assert_array_equal(pts, full.points_world)
