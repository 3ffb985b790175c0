"""World <-> pixel mappings: distortion, projection and world rays.

Pure, batched functions over any leading shape ``(...)``. Shapes are checked on
entry. Pixels are raw (distorted) image coordinates; normalised coordinates are
undistorted points on the optical z = 1 plane.
"""

from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera

__all__ = [
    "distort_normalized",
    "normalized_to_pixels",
    "pixels_to_normalized",
    "pixels_to_rays_world",
    "points_world_to_camera",
    "project_points_world",
]


def _check_last(name: str, arr: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise ValueError(f"{name}: expected shape (..., {n}), got {arr.shape}")
    return arr


def points_world_to_camera(camera: Camera, points_world: np.ndarray) -> np.ndarray:
    """(..., 3) world points (metres) -> (..., 3) points in the camera optical frame."""
    pts = _check_last("points_world", points_world, 3)
    return pts @ camera.R.T + camera.t


def distort_normalized(camera: Camera, xy: np.ndarray) -> np.ndarray:
    """Apply the camera's lens distortion to (..., 2) undistorted normalised points."""
    xy = _check_last("xy", xy, 2)
    x, y = xy[..., 0], xy[..., 1]
    D = camera.D
    if camera.distortion_model == "equidistant":
        r = np.hypot(x, y)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1 + t2 * (D[0] + t2 * (D[1] + t2 * (D[2] + t2 * D[3]))))
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0)
        return np.stack([x * scale, y * scale], axis=-1)
    if D.size == 0:
        return xy.copy()
    k1, k2, p1, p2, k3 = D[:5]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if camera.distortion_model == "rational_polynomial":
        k4, k5, k6 = D[5:8]
        radial = radial / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def normalized_to_pixels(camera: Camera, xy: np.ndarray) -> np.ndarray:
    """(..., 2) undistorted normalised points -> (..., 2) raw pixels (distortion applied)."""
    d = distort_normalized(camera, xy)
    K = camera.K
    u = K[0, 0] * d[..., 0] + K[0, 1] * d[..., 1] + K[0, 2]
    v = K[1, 1] * d[..., 1] + K[1, 2]
    return np.stack([u, v], axis=-1)


def project_points_world(camera: Camera, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into the raw image.

    Args:
        camera: the camera.
        points_world: (..., 3) world points, metres.

    Returns:
        pixels: (..., 2) raw pixel coordinates (NaN for points not in front of the camera).
        depth: (...,) optical z of each point, metres (<= 0 means behind the camera).
    """
    cam = points_world_to_camera(camera, points_world)
    depth = cam[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = cam[..., :2] / depth[..., None]
    pixels = normalized_to_pixels(camera, xy)
    pixels[depth <= 1e-9] = np.nan
    return pixels, depth


def pixels_to_normalized(camera: Camera, pixels: np.ndarray) -> np.ndarray:
    """Undistort (..., 2) raw pixels to (..., 2) normalised optical coordinates.

    Uses OpenCV's iterative undistortion for the camera's model
    (``cv2.fisheye.undistortPoints`` for ``equidistant``). NaN pixels stay NaN.
    """
    px = _check_last("pixels", pixels, 2)
    lead = px.shape[:-1]
    flat = px.reshape(-1, 2)
    out = np.full_like(flat, np.nan)
    ok = np.all(np.isfinite(flat), axis=1)
    if ok.any():
        src = np.ascontiguousarray(flat[ok].reshape(-1, 1, 2))
        if camera.distortion_model == "equidistant":
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
            und = cv2.fisheye.undistortPoints(src, camera.K, camera.D, criteria=criteria)
        elif not np.any(camera.D):
            K = camera.K
            y = (flat[ok, 1] - K[1, 2]) / K[1, 1]
            x = (flat[ok, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
            und = np.stack([x, y], axis=-1)
        else:
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
            und = cv2.undistortPointsIter(src, camera.K, camera.D, None, None, criteria)
        out[ok] = np.asarray(und, dtype=np.float64).reshape(-1, 2)
    return out.reshape(*lead, 2)


def pixels_to_rays_world(camera: Camera, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn raw pixels into world rays.

    The ray starts at the camera centre and points from the camera towards the
    scene point (unit length). Keypoints are undistorted by the camera's model first.

    Args:
        camera: the camera.
        pixels: (..., 2) raw pixel coordinates; NaN marks a missing keypoint.

    Returns:
        origins_world: (..., 3) camera centre, world metres (broadcast to the input shape).
        directions_world: (..., 3) unit directions in the world frame (NaN where input is NaN).
    """
    xy = pixels_to_normalized(camera, pixels)
    p = np.concatenate([xy, np.ones_like(xy[..., :1])], axis=-1)
    d = p @ camera.R  # == (R.T @ p.T).T
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    origins = np.broadcast_to(camera.centre_world, d.shape).copy()
    return origins, d
