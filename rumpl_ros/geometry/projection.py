"""World <-> pixel mappings: distortion, projection and world rays.

Pure, batched functions over any leading shape ``(...)``. Shapes are checked on
entry. Pixels are raw (distorted) image coordinates; normalised coordinates are
undistorted points on the optical z = 1 plane.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from .camera import Camera

__all__ = [
    "UNDISTORT_TOL_PX",
    "CameraBatch",
    "distort_normalized",
    "normalized_to_directions_world",
    "normalized_to_pixels",
    "pixels_to_normalized",
    "pixels_to_normalized_many",
    "pixels_to_rays_world",
    "points_world_to_camera",
    "project_points_world",
]


def _undistort_iter(src: np.ndarray, K: np.ndarray, D: np.ndarray, criteria: tuple) -> np.ndarray:
    """OpenCV iterative undistortion to normalised coordinates (OpenCV 4: ``undistortPointsIter``; 5: ``criteria``)."""
    legacy = getattr(cv2, "undistortPointsIter", None)
    if legacy is not None:
        return legacy(src, K, D, None, None, criteria)
    return cv2.undistortPoints(src, K, D, criteria=criteria)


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


_EYE3 = np.eye(3)
_EYE3.setflags(write=False)

#: Undistortion is accepted when re-distorting reproduces the pixel within this many pixels.
UNDISTORT_TOL_PX = 1e-3


def _refine_undistorted(camera: Camera, xy: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Check ``distort(xy) == target`` and fix failures by damped Newton steps; NaN where no solution.

    ``xy`` (M, 2): OpenCV's undistorted estimate; ``target`` (M, 2): distorted normalised coordinates.
    """
    tol = UNDISTORT_TOL_PX / float(max(camera.K[0, 0], camera.K[1, 1]))
    with np.errstate(invalid="ignore", over="ignore"):
        res = distort_normalized(camera, xy) - target
        bad = ~(np.max(np.abs(res), axis=-1) < tol)
    if not bad.any():
        return xy
    z = xy[bad]
    t = target[bad]
    z = np.where(np.isfinite(z), z, t)
    eye = np.eye(2)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for _ in range(30):
            f0 = distort_normalized(camera, z) - t
            h = 1e-7 * np.maximum(1.0, np.abs(z))  # (M, 2) central-difference steps
            cols = [
                (
                    distort_normalized(camera, z + h[:, k : k + 1] * eye[k])
                    - distort_normalized(camera, z - h[:, k : k + 1] * eye[k])
                )
                / (2 * h[:, k : k + 1])
                for k in range(2)
            ]
            a, c = cols[0][:, 0], cols[0][:, 1]
            b, d = cols[1][:, 0], cols[1][:, 1]
            det = a * d - b * c
            step = np.stack([d * f0[:, 0] - b * f0[:, 1], a * f0[:, 1] - c * f0[:, 0]], axis=-1) / det[:, None]
            norm = np.linalg.norm(step, axis=-1, keepdims=True)
            limit = 0.25 * (1.0 + np.linalg.norm(z, axis=-1, keepdims=True))
            z = z - step * np.minimum(1.0, limit / np.where(norm > 0, norm, 1.0))
        ok = np.max(np.abs(distort_normalized(camera, z) - t), axis=-1) < tol
    out = xy.copy()
    out[bad] = np.where(ok[:, None], z, np.nan)
    return out


def pixels_to_normalized(camera: Camera, pixels: np.ndarray) -> np.ndarray:
    """Undistort (..., 2) raw pixels to (..., 2) normalised optical coordinates.

    Uses OpenCV's iterative undistortion for the camera's model
    (``cv2.fisheye.undistortPoints`` for ``equidistant``), then checks that
    re-distorting gives the pixel back (within ``UNDISTORT_TOL_PX``) and polishes
    points where it does not with Newton steps. Pixels the model cannot produce
    (beyond the fold of a strong barrel distortion, or 90 degrees or more off
    axis for ``equidistant``) come back NaN, as do NaN pixels.
    """
    px = _check_last("pixels", pixels, 2)
    lead = px.shape[:-1]
    flat = px.reshape(-1, 2)
    out = np.full_like(flat, np.nan)
    ok = np.all(np.isfinite(flat), axis=1)
    if ok.any():
        K = camera.K
        y = (flat[ok, 1] - K[1, 2]) / K[1, 1]
        x = (flat[ok, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        target = np.stack([x, y], axis=-1)  # distorted normalised coordinates
        if camera.distortion_model != "equidistant" and not np.any(camera.D):
            out[ok] = target
        else:
            # OpenCV ignores the skew K[0, 1]: hand it distorted normalised points and an identity K.
            out[ok] = _refine_undistorted(camera, _opencv_undistort(camera, target), target)
    return out.reshape(*lead, 2)


class CameraBatch:
    """Stacked per-camera constants of C cameras for ``pixels_to_normalized_many`` (built once, reused).

    Attributes:
        cameras: the C cameras.
        intrinsics: (C, 5, 1) ``fx, fy, cx, cy, skew`` in pixels.
        distorted: indices of the cameras that need OpenCV (non-zero distortion or ``equidistant``).
        polynomial: indices of the distorted plumb_bob / rational_polynomial cameras.
        coefficients: (len(polynomial), 8, 1) their ``k1 k2 p1 p2 k3 k4 k5 k6`` (plumb_bob zero-padded).
        tolerance: (len(polynomial), 1) re-distortion tolerance, normalised units (``UNDISTORT_TOL_PX / f``).
        equidistant: indices of the ``equidistant`` cameras.
    """

    def __init__(self, cameras: Sequence[Camera]) -> None:
        self.cameras = tuple(cameras)
        K = np.array([cam.K for cam in self.cameras]).reshape(-1, 3, 3)
        self.intrinsics = np.stack([K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 0, 1]], axis=1)[..., None]
        self.distorted = tuple(
            i for i, cam in enumerate(self.cameras) if cam.distortion_model == "equidistant" or np.any(cam.D)
        )
        self.polynomial = tuple(i for i in self.distorted if self.cameras[i].distortion_model != "equidistant")
        coeffs = np.zeros((len(self.polynomial), 8))
        for row, i in enumerate(self.polynomial):
            coeffs[row, : self.cameras[i].D.size] = self.cameras[i].D
        self.coefficients = coeffs[..., None]
        self.tolerance = np.array(
            [UNDISTORT_TOL_PX / float(max(self.cameras[i].K[0, 0], self.cameras[i].K[1, 1])) for i in self.polynomial]
        ).reshape(-1, 1)
        self._poly_index = np.array(self.polynomial, dtype=np.intp)
        self._all_polynomial = self.polynomial == tuple(range(len(self.cameras)))  # (no gather of their rows)
        self._intrinsics = tuple(self.intrinsics[:, k] for k in range(5))  # each (C, 1)
        self._coefficients = tuple(self.coefficients[:, k] for k in range(8))  # each (len(polynomial), 1)
        self._rational = bool(np.any(coeffs[:, 5:8]))
        self._tangential = bool(np.any(coeffs[:, 2:4]))
        self.equidistant = tuple(i for i in self.distorted if i not in self.polynomial)


def _distort_polynomial_xy(xy: np.ndarray, batch: CameraBatch) -> tuple[np.ndarray, np.ndarray]:
    """``distort_normalized`` for the batch's plumb_bob / rational_polynomial cameras.

    ``xy`` (len(polynomial), M, 2) undistorted normalised points -> distorted ``(x, y)``, each
    (len(polynomial), M). The rational denominator and the tangential terms are left out where
    every camera's coefficients for them are zero (they would add and divide by exact zeros and ones).
    """
    x, y = xy[..., 0], xy[..., 1]
    k1, k2, p1, p2, k3, k4, k5, k6 = batch._coefficients
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if batch._rational:
        radial = radial / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd, yd = x * radial, y * radial
    if batch._tangential:
        xd = xd + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = yd + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def _opencv_undistort(camera: Camera, target: np.ndarray) -> np.ndarray:
    """OpenCV's iterative undistortion of (M, 2) distorted normalised points (identity K; no check)."""
    src = np.ascontiguousarray(target.reshape(-1, 1, 2))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    if camera.distortion_model == "equidistant":
        und = cv2.fisheye.undistortPoints(src, _EYE3, camera.D, criteria=criteria)
    else:
        und = _undistort_iter(src, _EYE3, camera.D, criteria)
    return np.asarray(und, dtype=np.float64).reshape(-1, 2)


def pixels_to_normalized_many(cameras: Sequence[Camera] | CameraBatch, pixels: np.ndarray) -> np.ndarray:
    """``pixels_to_normalized`` for C cameras at once: (C, ..., 2) raw pixels -> (C, ..., 2) normalised.

    ``pixels[c]`` are raw pixels of camera ``c``. Gives the same values as calling
    ``pixels_to_normalized`` per camera (same OpenCV iteration, re-distortion check and
    Newton polish), with the intrinsics and the check vectorised over all cameras;
    cameras without distortion skip OpenCV. Pass a ``CameraBatch`` to reuse the
    stacked constants across calls.

    This is the reference implementation (numpy and OpenCV only). The C kernel
    ``rumpl_ros.native.undistort`` computes the same values; ``model.preprocessing.select``
    chooses between the two.
    """
    batch = cameras if isinstance(cameras, CameraBatch) else CameraBatch(cameras)
    px = _check_last("pixels", pixels, 2)
    c = len(batch.cameras)
    if px.ndim < 2 or px.shape[0] != c:
        raise ValueError(f"pixels: expected ({c}, ..., 2) for {c} cameras, got {px.shape}")
    if px.size == 0:
        return np.full(px.shape, np.nan)
    flat = px.reshape(c, -1, 2)
    fx, fy, cx, cy, skew = batch._intrinsics
    target = np.empty(flat.shape)  # (C, M, 2) distorted normalised coordinates
    with np.errstate(invalid="ignore"):
        y = (flat[..., 1] - cy) / fy
        target[..., 1] = y
        target[..., 0] = (flat[..., 0] - cx - skew * y) / fx
    out = target.copy()
    ok = np.isfinite(flat).all(axis=-1)
    all_ok = ok.all(axis=1)
    for i in batch.distorted:
        cam = batch.cameras[i]
        sel: slice | np.ndarray = slice(None) if all_ok[i] else np.flatnonzero(ok[i])
        t = target[i, sel]
        if len(t) == 0:
            continue
        und = _opencv_undistort(cam, t)
        out[i, sel] = _refine_undistorted(cam, und, t) if cam.distortion_model == "equidistant" else und
    if batch.polynomial:
        idx = batch._poly_index
        with np.errstate(invalid="ignore", over="ignore"):
            whole = batch._all_polynomial
            xd, yd = _distort_polynomial_xy(out if whole else out[idx], batch)
            t = target if whole else target[idx]
            tol = batch.tolerance
            bad = ~((np.abs(xd - t[..., 0]) < tol) & (np.abs(yd - t[..., 1]) < tol)) & (ok if whole else ok[idx])
        for row in np.flatnonzero(bad.any(axis=1)):
            i, cols = batch.polynomial[row], np.flatnonzero(bad[row])
            out[i, cols] = _refine_undistorted(batch.cameras[i], out[i, cols], target[i, cols])
    out[~ok] = np.nan
    return out.reshape(px.shape)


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
    d = normalized_to_directions_world(camera, pixels_to_normalized(camera, pixels))
    origins = np.broadcast_to(camera.centre_world, d.shape).copy()
    return origins, d


def normalized_to_directions_world(camera: Camera, xy: np.ndarray) -> np.ndarray:
    """(..., 2) undistorted normalised points -> (..., 3) unit world ray directions (camera -> point)."""
    xy = _check_last("xy", xy, 2)
    p = np.concatenate([xy, np.ones_like(xy[..., :1])], axis=-1)
    d = p @ camera.R  # == (R.T @ p.T).T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)
