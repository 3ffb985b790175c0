"""ctypes wrapper of the C kernel ``undistort.c`` (``pixels_to_normalized_many`` in one call).

The kernel undistorts the raw pixels of pinhole (no distortion), plumb_bob and
rational_polynomial cameras to normalised optical coordinates with the arithmetic of
``rumpl_ros.geometry.projection``: the intrinsics (skew included), OpenCV's iterative
undistortion (the same fixed-point iteration and stop tests as ``cv2.undistortPoints``),
the re-distortion check against ``UNDISTORT_TOL_PX`` and the damped Newton polish of the
points that fail it (NaN where there is no solution). ``equidistant`` (fisheye) cameras
are left to the caller (OpenCV). It is built by ``setup.py`` as the extension
``rumpl_ros.native._undistort`` (optional: the install goes on without a compiler) and
loaded here with ``ctypes``. ``rumpl_ros.model.preprocessing`` decides where it runs;
``projection.pixels_to_normalized_many`` is the numpy / OpenCV reference it is tested against.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from typing import Any

import numpy as np

from ._loader import address, open_kernel

__all__ = [
    "KIND_PINHOLE",
    "KIND_PLUMB_BOB",
    "KIND_RATIONAL",
    "KIND_SKIP",
    "PARAMS",
    "address",
    "available",
    "camera_params",
    "opencv_fixed_point",
    "unavailable_reason",
    "undistort_many",
]

#: Module name of the built kernel (a setuptools extension, loaded with ctypes).
EXTENSION = "rumpl_ros.native._undistort"
#: Signature version the wrapper expects (``RUMPL_UNDISTORT_ABI`` in ``undistort.c``).
ABI = 1
#: Doubles per camera in the parameter array (``RUMPL_UNDISTORT_PARAMS``).
PARAMS = 16
#: Camera kinds (parameter 0): no distortion, plumb_bob, rational_polynomial, left to the caller.
KIND_PINHOLE, KIND_PLUMB_BOB, KIND_RATIONAL, KIND_SKIP = 0.0, 1.0, 2.0, -1.0

_i64, _ptr = ctypes.c_int64, ctypes.c_void_p


def _load() -> tuple[ctypes.CDLL | None, str]:
    """The loaded kernel, or None and why not."""
    lib, why = open_kernel(EXTENSION, "rumpl_undistort_abi", ABI)
    if lib is None:
        return None, why
    try:
        params, many, fixed = lib.rumpl_undistort_params, lib.rumpl_undistort_many, lib.rumpl_undistort_opencv
    except AttributeError as exc:
        return None, f"cannot load {EXTENSION}: {exc}"
    params.restype, params.argtypes = _i64, []
    if params() != PARAMS:
        return None, f"{EXTENSION} has {params()} parameters per camera, expected {PARAMS} (rebuild: pip install -e .)"
    many.restype, many.argtypes = _i64, [_i64, _i64, _ptr, _ptr, _ptr]
    fixed.restype, fixed.argtypes = None, [_i64, _ptr, _ptr, _ptr]
    return lib, ""


_LIB, _REASON = _load()
#: ``rumpl_undistort_many(C, M, params, pixels, out) -> polished count`` (None without the kernel).
MANY = _LIB.rumpl_undistort_many if _LIB is not None else None


def available() -> bool:
    """Whether the compiled kernel is built and loaded."""
    return _LIB is not None


def unavailable_reason() -> str:
    """Why the kernel is not available ("" when it is)."""
    return _REASON


def camera_params(cameras: Sequence[Any], tolerance_px: float) -> np.ndarray:
    """The kernel's (C, PARAMS) per-camera constants of C cameras (``undistort.c``: ``RUMPL_UNDISTORT_PARAMS``).

    Per camera: kind (``KIND_*``: equidistant cameras are ``KIND_SKIP``, left to the caller;
    cameras with all-zero or no coefficients ``KIND_PINHOLE``), ``fx fy cx cy skew``, the
    re-distortion tolerance ``tolerance_px / max(fx, fy)`` in normalised units, and
    ``k1 k2 p1 p2 k3 k4 k5 k6`` (zero-padded). ``cameras`` are ``geometry.Camera``-like
    (``K``, ``D``, ``distortion_model``). The array is read-only.
    """
    params = np.zeros((len(cameras), PARAMS))
    for i, cam in enumerate(cameras):
        K = np.asarray(cam.K, dtype=np.float64)
        D = np.asarray(cam.D, dtype=np.float64).reshape(-1)
        params[i, 1:6] = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
        params[i, 6] = tolerance_px / float(max(K[0, 0], K[1, 1]))
        if cam.distortion_model == "equidistant":
            params[i, 0] = KIND_SKIP
        elif np.any(D):
            params[i, 0] = KIND_RATIONAL if cam.distortion_model == "rational_polynomial" else KIND_PLUMB_BOB
            params[i, 7 : 7 + D.size] = D
    params.setflags(write=False)
    return params


def _require() -> ctypes.CDLL:
    if _LIB is None:
        raise RuntimeError(f"native undistortion kernel unavailable: {_REASON}")
    return _LIB


def undistort_many(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, int]:
    """Run the kernel: ``params`` (C, PARAMS), ``pixels`` (C, M, 2) -> ((C, M, 2) normalised, polished count).

    Rows of ``KIND_SKIP`` cameras come back NaN. For tests and tools; ``model.preprocessing``
    calls ``MANY`` directly (no copies, no checks beyond its own).
    """
    lib = _require()
    par = np.ascontiguousarray(params, dtype=np.float64)
    px = np.ascontiguousarray(pixels, dtype=np.float64)
    c = par.shape[0] if par.ndim == 2 else -1
    if par.shape != (c, PARAMS) or px.ndim != 3 or px.shape[0] != c or px.shape[2] != 2:
        raise ValueError(f"undistort_many: expected (C, {PARAMS}) and (C, M, 2), got {par.shape} {px.shape}")
    out = np.full(px.shape, np.nan)
    rc = lib.rumpl_undistort_many(c, px.shape[1], par.ctypes.data, px.ctypes.data, out.ctypes.data)
    if rc < 0:
        raise RuntimeError(f"native undistortion failed ({rc})")
    return out, int(rc)


def opencv_fixed_point(coefficients: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """The kernel's copy of OpenCV's iteration alone: (N, 2) distorted normalised points -> (N, 2).

    ``coefficients``: ``k1 k2 p1 p2 k3 [k4 k5 k6]`` (zero-padded to 8). For tests against
    ``cv2.undistortPoints`` (identity camera matrix, criteria COUNT | EPS, 50, 1e-12).
    """
    lib = _require()
    k = np.zeros(8)
    coeffs = np.asarray(coefficients, dtype=np.float64).reshape(-1)
    k[: coeffs.size] = coeffs
    t = np.ascontiguousarray(targets, dtype=np.float64).reshape(-1, 2)
    out = np.empty_like(t)
    lib.rumpl_undistort_opencv(len(t), k.ctypes.data, t.ctypes.data, out.ctypes.data)
    return out
