"""Finding and opening a built kernel (a setuptools extension file, loaded with ``ctypes``)."""

from __future__ import annotations

import ctypes
import importlib.util
import os

import numpy as np

__all__ = ["address", "open_kernel"]


def open_kernel(extension: str, abi_function: str, abi: int) -> tuple[ctypes.CDLL | None, str]:
    """The kernel library of ``extension`` whose ``abi_function()`` (int64) returns ``abi``, or None and why not.

    Args:
        extension: module name of the built extension, e.g. ``rumpl_ros.native._lift_prep``.
        abi_function: name of the kernel's ABI-version function.
        abi: the version the Python wrapper was written for.
    """
    try:
        spec = importlib.util.find_spec(extension)
    except (ImportError, ValueError) as exc:
        return None, f"cannot look up {extension}: {exc}"
    if spec is None or not spec.origin or not os.path.isfile(spec.origin):
        return None, f"{extension} is not built (pip install -e . builds it; it needs a C compiler)"
    try:
        lib = ctypes.CDLL(spec.origin)
        version = getattr(lib, abi_function)
    except (OSError, AttributeError) as exc:
        return None, f"cannot load {spec.origin}: {exc}"
    version.restype, version.argtypes = ctypes.c_int64, []
    if version() != abi:
        return None, f"{spec.origin} has kernel ABI {version()}, expected {abi} (rebuild: pip install -e .)"
    return lib, ""


_from_buffer = ctypes.c_char.from_buffer
_addressof = ctypes.addressof


def address(a: np.ndarray) -> int:
    """Data address of a C-contiguous array (``ctypes.c_char.from_buffer``: cheaper than ``a.ctypes``).

    Raises:
        ValueError: the array is not C-contiguous.
    """
    try:
        return _addressof(_from_buffer(a))
    except (TypeError, ValueError):  # read-only or empty (or not contiguous: refused below)
        if not a.flags.c_contiguous:
            raise ValueError("native kernel: arrays must be C-contiguous") from None
        return a.ctypes.data
