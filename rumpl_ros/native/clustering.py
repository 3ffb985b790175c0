"""ctypes wrapper of the C kernel ``clustering.c`` (the association's cluster merges in one call).

The kernel runs ``rumpl_ros.pipeline.multi_association._merge_clusters``: the greedy
average-linkage merges of the association's clustering (the first smallest finite link in
row-major order, cluster j merged into i < j, the summed costs, counts and vetoes of the
merged cluster and its new links), then each detection's label. The arithmetic is the numpy
code's element by element, so the labels and the updated ``state`` and ``link`` are the
reference's bit for bit. It is built by ``setup.py`` as the extension
``rumpl_ros.native._clustering`` (optional: the install goes on without a compiler) and loaded
here with ``ctypes``. ``rumpl_ros.model.preprocessing`` decides where it runs;
``_merge_clusters`` is the numpy reference it is tested against.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ._loader import address, open_kernel

__all__ = ["available", "merge_clusters", "unavailable_reason"]

#: Module name of the built kernel (a setuptools extension, loaded with ctypes).
EXTENSION = "rumpl_ros.native._clustering"
#: Signature version the wrapper expects (``RUMPL_CLUSTERING_ABI`` in ``clustering.c``).
ABI = 1
#: Return codes of ``rumpl_merge_clusters``; ``DECLINED``: inputs the kernel leaves to the reference.
DECLINED = -2
_ERRORS = {-1: "bad arguments", DECLINED: "NaN link", -3: "out of memory"}

_i64, _ptr = ctypes.c_int64, ctypes.c_void_p


def _load() -> tuple[ctypes.CDLL | None, str]:
    """The loaded kernel, or None and why not."""
    lib, why = open_kernel(EXTENSION, "rumpl_clustering_abi", ABI)
    if lib is None:
        return None, why
    try:
        run = lib.rumpl_merge_clusters
    except AttributeError as exc:
        return None, f"cannot load {EXTENSION}: {exc}"
    run.restype, run.argtypes = _i64, [_i64, _ptr, _ptr, _ptr]
    return lib, ""


_LIB, _REASON = _load()
_RUN = _LIB.rumpl_merge_clusters if _LIB is not None else None


def available() -> bool:
    """Whether the compiled kernel is built and loaded."""
    return _LIB is not None


def unavailable_reason() -> str:
    """Why the kernel is not available ("" when it is)."""
    return _REASON


def merge_clusters(state: np.ndarray, link: np.ndarray) -> np.ndarray | None:
    """Run the kernel: ``_merge_clusters``' arguments and result, or None where it declines the inputs.

    Args:
        state: (N, N, 3) float64 C-contiguous per pair of clusters: summed rank cost of their
            known pairs (metres), number of known pairs, veto (``inf`` or 0); updated in place.
        link: (N, N) float64 C-contiguous mean rank cost of each pair of clusters, ``inf``
            where they may not merge; updated in place.

    Returns:
        (N,) int64 cluster label of each detection (the smallest detection index of its
        cluster); None where the kernel declines (a NaN in ``link``, N = 0, arrays of another
        dtype, shape or layout, which it could not update in place): the caller runs the
        reference on the untouched arrays.

    Raises:
        RuntimeError: the kernel is not available, or failed (out of memory).
    """
    if _RUN is None:
        raise RuntimeError(f"native clustering kernel unavailable: {_REASON}")
    if not (isinstance(state, np.ndarray) and isinstance(link, np.ndarray)):
        return None
    n = link.shape[0] if link.ndim == 2 else 0
    if (n == 0 or link.shape != (n, n) or state.shape != (n, n, 3) or link.dtype != np.float64
            or state.dtype != np.float64 or not link.flags.c_contiguous or not state.flags.c_contiguous
            or not link.flags.writeable or not state.flags.writeable):
        return None
    label = np.empty(n, dtype=np.int64)
    rc = _RUN(n, address(state), address(link), address(label))
    if rc == DECLINED:
        return None
    if rc < 0:
        raise RuntimeError(f"native cluster merges failed: {_ERRORS.get(int(rc), rc)}")
    return label
