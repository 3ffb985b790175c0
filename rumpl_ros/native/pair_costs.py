"""ctypes wrapper of the C kernel ``pair_costs.c`` (the association's pair costs in one call).

The kernel computes ``rumpl_ros.pipeline.multi_association._pair_list_costs``: for every
pair of detections in different cameras, the closest-approach distance of the two rays
of each joint (half-lines from the camera centres, the parallel case and the boundary
cases as there), the lower confidence-weighted median over the joints both detections
have, the ``min_common`` test and, with a mirror permutation, the smaller of the direct
and the mirrored match and which one gave it. The arithmetic is the numpy code's
operation by operation, so the costs are bit for bit the reference's where numpy's
products round as the kernel's do (``pair_costs.c``: its einsum order and a BLAS with
FMA, as on x86-64 CPUs with FMA), else equal to rounding. It is built by ``setup.py`` as
the extension ``rumpl_ros.native._pair_costs`` (optional: the install goes on without a
compiler) and loaded here with ``ctypes``. ``rumpl_ros.model.preprocessing`` decides
where it runs; ``_pair_list_costs`` is the numpy reference it is tested against.

Frames and units: world frame (REP-103, z up), metres; ray directions are unit vectors
from the camera centre towards the keypoint.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ._loader import address, open_kernel

__all__ = ["MAX_JOINTS", "available", "hardware_fma", "pair_list_costs", "unavailable_reason"]

#: Module name of the built kernel (a setuptools extension, loaded with ctypes).
EXTENSION = "rumpl_ros.native._pair_costs"
#: Signature version the wrapper expects (``RUMPL_PAIR_COSTS_ABI`` in ``pair_costs.c``).
ABI = 1
#: Most joints per detection the kernel takes (``RUMPL_PAIR_COSTS_MAX_JOINTS``).
MAX_JOINTS = 64
#: Return codes of ``rumpl_pair_costs``; ``DECLINED``: inputs the kernel leaves to the reference.
DECLINED = -2
_ERRORS = {-1: "bad arguments", DECLINED: "non-finite or negative input", -3: "out of memory"}

_i64, _ptr = ctypes.c_int64, ctypes.c_void_p


def _load() -> tuple[ctypes.CDLL | None, str]:
    """The loaded kernel, or None and why not."""
    lib, why = open_kernel(EXTENSION, "rumpl_pair_costs_abi", ABI)
    if lib is None:
        return None, why
    try:
        run, most, fma = lib.rumpl_pair_costs, lib.rumpl_pair_costs_max_joints, lib.rumpl_pair_costs_hardware_fma
    except AttributeError as exc:
        return None, f"cannot load {EXTENSION}: {exc}"
    most.restype, most.argtypes = _i64, []
    if most() != MAX_JOINTS:
        return None, f"{EXTENSION} takes {most()} joints, expected {MAX_JOINTS} (rebuild: pip install -e .)"
    fma.restype, fma.argtypes = _i64, []
    run.restype, run.argtypes = _i64, [_i64] * 5 + [_ptr] * 7 + [_i64, _ptr, _ptr]
    return lib, ""


_LIB, _REASON = _load()
_RUN = _LIB.rumpl_pair_costs if _LIB is not None else None
#: Joint orders (F, J) of the variants, per (J, flip) seen: the identity, then the mirror.
_ORDERS: dict[tuple[int, bytes | None], np.ndarray] = {}


def available() -> bool:
    """Whether the compiled kernel is built and loaded."""
    return _LIB is not None


def unavailable_reason() -> str:
    """Why the kernel is not available ("" when it is)."""
    return _REASON


def hardware_fma() -> bool:
    """Whether the kernel's pair loop runs with the CPU's FMA instruction (else libm's ``fma``: the same values)."""
    return _LIB is not None and bool(_LIB.rumpl_pair_costs_hardware_fma())


def _orders(j: int, flip: np.ndarray | None) -> np.ndarray:
    """(F, J) int64 joint orders: ``[arange(J)]`` without ``flip``, ``[arange(J), flip]`` with it (cached)."""
    key = (j, None if flip is None else np.asarray(flip, dtype=np.int64).tobytes())
    hit = _ORDERS.get(key)
    if hit is None:
        rows = [np.arange(j)] if flip is None else [np.arange(j), np.asarray(flip, dtype=np.int64)]
        hit = np.ascontiguousarray(np.stack(rows), dtype=np.int64)
        if len(_ORDERS) >= 16:
            _ORDERS.clear()
        _ORDERS[key] = hit
    return hit


def pair_list_costs(
    centres: np.ndarray,
    cam_of: np.ndarray,
    dirs: np.ndarray,
    weights: np.ndarray,
    ia: np.ndarray,
    ib: np.ndarray,
    min_common: int,
    flip: np.ndarray | None,
    with_variant: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray] | None:
    """Run the kernel: ``_pair_list_costs``' arguments and results, or None where it declines the inputs.

    Args:
        centres: (K, 3) camera centres, world metres.
        cam_of: (N,) camera index of each detection.
        dirs: (N, J, 3) unit ray directions, world frame (anything where the weight is 0).
        weights: (N, J) keypoint weights, 0 where missing.
        ia, ib: (M,) detection indices of each pair (different cameras).
        min_common: joints both detections must have, else the cost is NaN.
        flip: (J,) left/right joint permutation, or None (no mirrored match).
        with_variant: also return (M,) bool, True where the mirrored match gave the cost.

    Returns:
        (M,) costs, metres (NaN where unknown), and with ``with_variant`` the (M,) flags; None
        where the kernel declines (a negative or non-finite weight, a non-finite direction
        component of a weighted joint or one beyond 1e3, a camera centre coordinate beyond
        1e6 m or not finite, more than ``MAX_JOINTS`` joints, shapes other than these): the
        caller runs the reference.

    Raises:
        RuntimeError: the kernel is not available, or failed (bad indices, out of memory).
    """
    if _RUN is None:
        raise RuntimeError(f"native pair-cost kernel unavailable: {_REASON}")
    d, w, c = (np.ascontiguousarray(x, dtype=np.float64) for x in (dirs, weights, centres))  # (no copy if already so)
    if d.ndim != 3 or d.shape[2] != 3 or w.shape != d.shape[:2] or c.ndim != 2 or c.shape[1] != 3:
        return None
    n, j = w.shape
    a, b, cams = (np.ascontiguousarray(x, dtype=np.int64) for x in (ia, ib, cam_of))
    m = a.shape[0] if a.ndim == 1 else -1
    if j > MAX_JOINTS or j == 0 or b.shape != (m,) or cams.shape != (n,) or (flip is not None and len(flip) != j):
        return None
    orders = _orders(j, flip)
    cost = np.empty(m)
    mirrored = np.zeros(m, dtype=bool)
    if m:
        rc = _RUN(n, len(c), j, len(orders), m, address(c), address(cams), address(d), address(w), address(a),
                  address(b), address(orders), int(min_common), address(cost), address(mirrored))
        if rc == DECLINED:
            return None
        if rc < 0:
            raise RuntimeError(f"native pair costs failed: {_ERRORS.get(int(rc), rc)}")
    return (cost, mirrored) if with_variant else cost
