"""Camera builders and calibration file loaders.

Every loader returns ``dict[str, Camera]`` keyed by camera name, in file order.
Poses are world-to-camera-optical (``x_cam = R @ X_world + t``, metres), the
convention of :class:`~rumpl_ros.geometry.camera.Camera`.

File problems (missing file, bad syntax, missing or malformed field, invalid
camera) raise :class:`CalibrationError` whose message names the file (and the
camera and field where known); low-level errors are wrapped ``from None``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .camera import Camera
from .errors import CalibrationError, CameraError

__all__ = ["load_calibration_toml"]


def _fail(path: Path, problem: str) -> CalibrationError:
    return CalibrationError(f"{path}: {problem}")


def _rodrigues(path: Path, camera: str, field: str, value: object) -> np.ndarray:
    try:
        rvec = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise _fail(path, f"camera {camera!r}: field {field!r}: not numeric: {value!r}") from None
    if rvec.size != 3 or not np.all(np.isfinite(rvec)):
        raise _fail(path, f"camera {camera!r}: field {field!r}: expected 3 finite values, got {value!r}")
    return cv2.Rodrigues(rvec)[0]


def _distortion_for(path: Path, camera: str, D: object, fisheye: bool) -> tuple[np.ndarray, str]:
    try:
        d = np.asarray(D if D is not None else [], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise _fail(path, f"camera {camera!r}: field 'distortions': not numeric: {D!r}") from None
    if fisheye:
        return d, "equidistant"
    if d.size == 8:
        return d, "rational_polynomial"
    if d.size < 5:  # anipose/Pose2Sim may write 1..4 coefficients: k1 [k2 [p1 [p2]]]
        d = np.concatenate([d, np.zeros(5 - d.size)])
    elif d.size > 5 and not np.any(d[5:]):
        d = d[:5]
    return d, "plumb_bob"


def _make_camera(path: Path, **kwargs: Any) -> Camera:
    try:
        return Camera(**kwargs)
    except CameraError as exc:
        raise _fail(path, str(exc)) from None


def load_calibration_toml(path: str | Path) -> dict[str, Camera]:
    """Load a Pose2Sim / anipose calibration TOML.

    One table per camera (tables without ``matrix``, e.g. ``[metadata]``, are
    skipped) with keys ``name`` (optional, defaults to the table name),
    ``size = [width, height]`` (pixels), ``matrix`` (3 x 3 K), ``distortions``
    (OpenCV order: ``[k1, k2, p1, p2]`` plumb_bob, 8 values rational_polynomial,
    or ``[k1, k2, k3, k4]`` equidistant when ``fisheye = true``), ``rotation``
    (Rodrigues vector, world to camera) and ``translation`` (metres, world to
    camera), so ``x_cam = R @ X_world + t``.

    Args:
        path: the ``.toml`` file.

    Returns:
        Cameras keyed by name, in file order.

    Raises:
        CalibrationError: unreadable file, bad TOML, missing field or invalid camera;
            the message names the file.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise _fail(path, f"cannot read calibration file: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, f"not valid TOML: {exc}") from None
    cameras: dict[str, Camera] = {}
    for key, section in data.items():
        if not isinstance(section, Mapping) or "matrix" not in section:
            continue
        name = str(section.get("name", key))
        for field in ("size", "rotation", "translation"):
            if field not in section:
                raise _fail(path, f"camera {name!r}: missing field {field!r}")
        size = section["size"]
        try:
            width, height = (round(float(v)) for v in size)
        except (TypeError, ValueError):
            raise _fail(path, f"camera {name!r}: field 'size': expected [width, height], got {size!r}") from None
        D, model = _distortion_for(path, name, section.get("distortions"), bool(section.get("fisheye", False)))
        if name in cameras:
            raise _fail(path, f"camera {name!r} defined twice")
        cameras[name] = _make_camera(
            path,
            name=name,
            K=section["matrix"],
            D=D,
            distortion_model=model,
            image_size=(width, height),
            R=_rodrigues(path, name, "rotation", section["rotation"]),
            t=section["translation"],
        )
    if not cameras:
        raise _fail(path, "no camera tables (a table with a 'matrix' key) found")
    return cameras
