"""ctypes wrapper of the C kernel ``lift_prep.c`` (the lifter's per-call preprocessing).

The kernel computes ``rumpl_ros.model.features.build_inputs`` on its default path
(robust triangulation of every (person, joint) with the default settings, recentring,
single-ray guesses, the 14 ray features, the state flags and the other
``LifterInputs`` fields) in one call, with the numpy code's arithmetic. It is built by
``setup.py`` as the extension ``rumpl_ros.native._lift_prep`` (optional: the install
goes on without a compiler) and loaded here with ``ctypes``; nothing of it is imported
as a Python module. ``rumpl_ros.model.preprocessing`` decides where it runs; the numpy
``build_inputs`` is the reference it is tested against.

Frames and units: world frame (REP-103, z up), metres; normalised image coordinates
are undistorted ``[x, y]`` with ``[x, y, 1]`` along the optical ray; projections are
world-to-optical ``[R | t]``.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ._loader import address as _addr
from ._loader import open_kernel

__all__ = ["LiftPrep", "available", "lift_prep", "unavailable_reason"]

#: Module name of the built kernel (a setuptools extension, loaded with ctypes).
EXTENSION = "rumpl_ros.native._lift_prep"
#: Signature version the wrapper expects (``RUMPL_LIFT_PREP_ABI`` in ``lift_prep.c``).
ABI = 2

_ERRORS = {-1: "bad arguments", -2: "non-finite projection matrix", -3: "out of memory"}

_i64, _f64, _ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p


class LiftPrep(NamedTuple):
    """The kernel's outputs for B persons, V views, J joints (the ``LifterInputs`` fields it computes).

    Attributes:
        ray_features: (B, V, J, 14) float32, recentred and scaled (``features`` module docstring).
        confidence: (B, V, J) float32, 0 where not observed.
        init_joints: (B, J, 3) float32 starting estimate, recentred, divided by the position scale.
        init_state: (B, J, 2) float32 flags [triangulated, single-ray guess].
        centre_world: (B, 3) float64 recentring shift, world metres.
        triangulated_world: (B, J, 3) float64 robust triangulation, world metres (NaN where invalid).
        observed: (B, J) bool, seen by at least one view.
        needs_centre: (B,) bool, persons without recentring weight (no triangulated joint), whose
            centre came from ``centre_fallback``.
        joint_mask: (B, V, J) bool, the mask the kernel read (C-contiguous).
    """

    ray_features: np.ndarray
    confidence: np.ndarray
    init_joints: np.ndarray
    init_state: np.ndarray
    centre_world: np.ndarray
    triangulated_world: np.ndarray
    observed: np.ndarray
    needs_centre: np.ndarray
    joint_mask: np.ndarray


def _load() -> tuple[ctypes.CDLL | None, str]:
    """The loaded kernel, or None and why not."""
    lib, why = open_kernel(EXTENSION, "rumpl_lift_prep_abi", ABI)
    if lib is None:
        return None, why
    try:
        prep = lib.rumpl_lift_prep
        feats = lib.rumpl_lift_features
        layout = lib.rumpl_lift_prep_layout
        asinh = lib.rumpl_lift_prep_asinh
    except AttributeError as exc:
        return None, f"cannot load {EXTENSION}: {exc}"
    prep.restype = _i64
    prep.argtypes = [_i64] * 3 + [_ptr] * 6 + [_f64, _f64, _i64, _f64, _f64, _ptr]
    feats.restype = _i64
    feats.argtypes = [_i64] * 3 + [_ptr] * 4 + [_f64, _f64, _ptr]
    layout.restype = _i64
    layout.argtypes = [_i64] * 3 + [_ptr]
    asinh.restype = None
    asinh.argtypes = [_ptr, _i64]
    return lib, ""


_LIB, _REASON = _load()
_PREP = _LIB.rumpl_lift_prep if _LIB is not None else None
_FEATURES = _LIB.rumpl_lift_features if _LIB is not None else None
_LAYOUT = _LIB.rumpl_lift_prep_layout if _LIB is not None else None


def available() -> bool:
    """Whether the compiled kernel is built and loaded."""
    return _LIB is not None


def unavailable_reason() -> str:
    """Why the kernel is not available ("" when it is)."""
    return _REASON


class _Layout(NamedTuple):
    """The output buffer of one (B, V, J): ``LiftPrep`` fields as (shape, dtype, byte offset) and the input shapes."""

    fields: tuple[tuple[tuple[int, ...], np.dtype, int], ...]
    nbytes: int
    input_shapes: tuple[tuple[int, ...], ...]  # ray_dirs, cam_centres, confidence, points_norm, projections
    no_fallback: np.ndarray  # (B,) all False, read-only: ``needs_centre`` when no person needed a centre


_LAYOUTS: dict[tuple[int, int, int], _Layout] = {}


def _layout(b: int, v: int, j: int) -> _Layout:
    """The kernel's output layout (``rumpl_lift_prep_layout``) for B persons, V views, J joints (cached)."""
    offsets = np.zeros(8, dtype=np.int64)
    nbytes = _LAYOUT(b, v, j, offsets.ctypes.data)
    f32, f64, flag = np.dtype(np.float32), np.dtype(np.float64), np.dtype(bool)
    shapes = ((b, v, j, 14), (b, v, j), (b, j, 3), (b, j, 2), (b, 3), (b, j, 3), (b, j), (b,))
    dtypes = (f32, f32, f32, f32, f64, f64, flag, flag)
    fields = tuple((s, d, int(o)) for s, d, o in zip(shapes, dtypes, offsets, strict=True))
    no_fallback = np.zeros(b, dtype=bool)
    no_fallback.setflags(write=False)
    inputs = ((b, v, j, 3), (b, v, 3), (b, v, j), (b, v, j, 2), (b, v, 3, 4))
    out = _Layout(fields, int(nbytes), inputs, no_fallback)
    if len(_LAYOUTS) >= 256:
        _LAYOUTS.clear()
    _LAYOUTS[(b, v, j)] = out
    return out


def kernel_asinh(values: np.ndarray) -> np.ndarray:
    """The kernel's ``asinh`` (of the ray-offset features) of float64 values, a new array (for tests)."""
    if _LIB is None:
        raise RuntimeError(f"native kernel unavailable: {_REASON}")
    out = np.array(values, dtype=np.float64, order="C", copy=True)
    _LIB.rumpl_lift_prep_asinh(_addr(out), out.size)
    return out


def lift_prep(
    ray_dirs: np.ndarray,
    cam_centres: np.ndarray,
    confidence: np.ndarray,
    joint_mask: np.ndarray,
    points_norm: np.ndarray,
    projections: np.ndarray,
    *,
    conf_threshold: float,
    reproj_threshold_m: float,
    min_views: int,
    position_scale_m: float,
    offset_scale_m: float,
    centre_fallback: Callable[[np.ndarray], np.ndarray],
) -> LiftPrep | None:
    """Run the kernel on one batch of B persons, V views (padded), J joints.

    Args:
        ray_dirs: (B, V, J, 3) unit world directions camera -> point (anything where masked).
        cam_centres: (B, V, 3) camera centres, world metres.
        confidence: (B, V, J) keypoint confidences (read where masked).
        joint_mask: (B, V, J) bool, True where observed.
        points_norm: (B, V, J, 2) undistorted normalised image points (NaN = missing).
        projections: (B, V, 3, 4) world-to-optical ``[R | t]`` (metres).
        conf_threshold: views below this confidence are not used by the triangulation (> 0).
        reproj_threshold_m: depth-scaled inlier gate, metres (> 0).
        min_views: least inlier views of a triangulated joint (>= 2).
        position_scale_m: positions are divided by this (metres).
        offset_scale_m: unit of the ray-offset features before ``asinh`` (metres).
        centre_fallback: ``(K,) person indices -> (K, 3)`` world-metre centres of the persons
            without recentring weight (no triangulated joint); called only when there are
            some. Non-finite values are replaced as by ``np.nan_to_num``.

    Returns:
        ``LiftPrep``, or None where the kernel declines the batch (a non-finite projection
        matrix): the caller then runs the numpy code.

    Raises:
        ValueError: shapes that are not the ones above, or B, V or J zero.
        RuntimeError: the kernel is not available, or failed (out of memory).
    """
    if _PREP is None or _FEATURES is None:
        raise RuntimeError(f"native kernel unavailable: {_REASON}")
    dirs = np.ascontiguousarray(ray_dirs, dtype=np.float64)
    origins = np.ascontiguousarray(cam_centres, dtype=np.float64)
    conf = np.ascontiguousarray(confidence, dtype=np.float64)
    mask = np.ascontiguousarray(joint_mask, dtype=bool)
    pn = np.ascontiguousarray(points_norm, dtype=np.float64)
    proj = np.ascontiguousarray(projections, dtype=np.float64)
    if mask.ndim != 3 or 0 in mask.shape:
        raise ValueError(f"native kernel: joint_mask must be (B, V, J) with B, V, J > 0, got {mask.shape}")
    b, v, j = mask.shape
    lay = _LAYOUTS.get((b, v, j)) or _layout(b, v, j)
    if (dirs.shape, origins.shape, conf.shape, pn.shape, proj.shape) != lay.input_shapes:
        raise ValueError(
            f"native kernel: shapes {dirs.shape} {origins.shape} {conf.shape} {mask.shape} {pn.shape} "
            f"{proj.shape} are not (B, V, J, 3) (B, V, 3) (B, V, J) (B, V, J) (B, V, J, 2) (B, V, 3, 4)"
        )
    buf = np.empty(lay.nbytes, dtype=np.uint8)  # every output in one allocation (the arrays are views of it)
    out = _addr(buf)
    feats, conf32, init, state, centre, tri, observed = [
        np.ndarray(shape, dtype, buf, offset) for shape, dtype, offset in lay.fields[:7]
    ]
    a_dirs, a_origins, a_conf, a_mask = _addr(dirs), _addr(origins), _addr(conf), _addr(mask)
    ray_scale = position_scale_m / offset_scale_m
    rc = _PREP(
        b, v, j, a_dirs, a_origins, a_conf, a_mask, _addr(pn), _addr(proj),
        conf_threshold, reproj_threshold_m, min_views, position_scale_m, ray_scale, out,
    )  # fmt: skip
    if rc == -2:
        return None
    if rc < 0:
        raise RuntimeError(f"native lift_prep failed: {_ERRORS.get(rc, rc)}")
    need = lay.no_fallback
    if rc > 0:
        shape, dtype, offset = lay.fields[7]
        need = np.ndarray(shape, dtype, buf, offset)
        persons = np.flatnonzero(need)
        fallback = np.asarray(centre_fallback(persons), dtype=np.float64).reshape(len(persons), 3)
        centre[persons] = np.nan_to_num(fallback)
        rc = _FEATURES(b, v, j, a_dirs, a_origins, a_conf, a_mask, position_scale_m, ray_scale, out)
        if rc < 0:
            raise RuntimeError(f"native lift_features failed: {_ERRORS.get(rc, rc)}")
    return LiftPrep(feats, conf32, init, state, centre, tri, observed, need, mask)
