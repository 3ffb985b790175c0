"""Duck-typed field access shared by the adapters (private).

Every helper takes the *path* of the value inside the message (e.g.
``"DetectionArray.detections[2].keypoints.data[0].id"``) and raises
:class:`AdapterError` with that path, never ``AttributeError`` / ``TypeError``.
"""

from __future__ import annotations

import array
import math
import operator
from collections.abc import Sequence
from typing import Any

import numpy as np

from .errors import AdapterError

#: Upper bound on persons per message; anything larger is treated as a corrupt message.
MAX_PERSONS = 10_000

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
UINT32_MAX = 2**32 - 1
NS_PER_S = 1_000_000_000


def get(obj: Any, name: str, path: str) -> Any:
    """``obj.name``, or an :class:`AdapterError` naming ``path.name``."""
    try:
        return getattr(obj, name)
    except AttributeError:
        raise AdapterError(f"{path}: no field {name!r} (got a {type(obj).__name__})") from None


def as_int(value: Any, path: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """An integer field (int, numpy integer or bool; never a float) within ``[lo, hi]``."""
    try:
        out = operator.index(value)
    except TypeError:
        raise AdapterError(f"{path}: expected an integer, got {value!r}") from None
    if (lo is not None and out < lo) or (hi is not None and out > hi):
        raise AdapterError(f"{path}: {out} is outside [{lo}, {hi}]")
    return out


def as_float(value: Any, path: str) -> float:
    """A float field; NaN and inf pass through (callers decide what they mean)."""
    if isinstance(value, str | bytes):
        raise AdapterError(f"{path}: expected a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise AdapterError(f"{path}: expected a number, got {value!r}") from None


def as_str(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise AdapterError(f"{path}: expected a string, got {value!r}")
    return value


def as_bool(value: Any, path: str) -> bool:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer) and int(value) in (0, 1):
        return bool(value)
    raise AdapterError(f"{path}: expected a bool, got {value!r}")


def as_sequence(value: Any, path: str, *, max_len: int | None = None) -> Sequence[Any]:
    """A list-like field (list, tuple, numpy array, array.array); strings are rejected."""
    if isinstance(value, str | bytes | bytearray) or not hasattr(value, "__len__") or not hasattr(value, "__getitem__"):
        raise AdapterError(f"{path}: expected a sequence, got a {type(value).__name__}")
    if max_len is not None and len(value) > max_len:
        raise AdapterError(f"{path}: {len(value)} entries, more than the {max_len} allowed")
    return value


def as_uint8_buffer(value: Any, path: str) -> np.ndarray:
    """A ``uint8[]`` field (bytes, numpy, array.array or list of ints) as a read-only (N,) uint8 array."""
    if isinstance(value, bytes | bytearray | memoryview):
        return np.frombuffer(value, dtype=np.uint8)
    if isinstance(value, array.array) and value.typecode == "B":
        return np.frombuffer(value, dtype=np.uint8)
    if isinstance(value, np.ndarray) and value.dtype == np.uint8:
        return value.reshape(-1)
    if isinstance(value, str) or not hasattr(value, "__len__"):
        raise AdapterError(f"{path}: expected a uint8 buffer, got a {type(value).__name__}")
    try:
        ints = np.asarray(value, dtype=np.int64).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise AdapterError(f"{path}: expected a uint8 buffer of integers 0..255") from None
    if ints.size and (ints.min() < 0 or ints.max() > 255):
        raise AdapterError(f"{path}: byte values outside 0..255")
    return ints.astype(np.uint8)


def header_stamp_frame(msg: Any, path: str) -> tuple[int, str]:
    """``(stamp_ns, frame_id)`` of ``msg.header``; stamp as integer nanoseconds."""
    header = get(msg, "header", path)
    stamp = get(header, "stamp", f"{path}.header")
    sec = as_int(get(stamp, "sec", f"{path}.header.stamp"), f"{path}.header.stamp.sec", lo=INT32_MIN, hi=INT32_MAX)
    nanosec = as_int(get(stamp, "nanosec", f"{path}.header.stamp"), f"{path}.header.stamp.nanosec", lo=0, hi=UINT32_MAX)
    frame_id = as_str(get(header, "frame_id", f"{path}.header"), f"{path}.header.frame_id")
    return sec * NS_PER_S + nanosec, frame_id


def split_stamp(stamp_ns: int, path: str = "stamp_ns") -> tuple[int, int]:
    """Integer nanoseconds -> ``(sec, nanosec)`` of ``builtin_interfaces/Time`` (``nanosec`` in [0, 1e9))."""
    try:
        ns = operator.index(stamp_ns)
    except TypeError:
        raise AdapterError(f"{path}: expected integer nanoseconds, got {stamp_ns!r}") from None
    sec, nanosec = divmod(ns, NS_PER_S)
    if not INT32_MIN <= sec <= INT32_MAX:
        raise AdapterError(f"{path}: {ns} ns does not fit builtin_interfaces/Time (int32 seconds)")
    return sec, nanosec


def check_image_size(image_size: Any, path: str = "image_size") -> tuple[float, float]:
    """``(width, height)`` in pixels, both finite and > 0."""
    try:
        width, height = (float(v) for v in image_size)
    except (TypeError, ValueError, OverflowError):
        raise AdapterError(f"{path}: expected (width, height) in pixels, got {image_size!r}") from None
    if not (math.isfinite(width) and math.isfinite(height) and width > 0 and height > 0):
        raise AdapterError(f"{path}: expected positive finite (width, height), got {image_size!r}")
    return width, height
