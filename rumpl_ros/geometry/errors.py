"""Errors raised by the geometry core."""

from __future__ import annotations

__all__ = ["CalibrationError", "CameraError", "GeometryError"]


class GeometryError(ValueError):
    """Base class of geometry errors."""


class CameraError(GeometryError):
    """A camera model is invalid. The message names the camera and the field.

    Attributes:
        camera: camera name (or ``"<unnamed>"``).
        field: offending field, e.g. ``"K"``, ``"D"``, ``"R"``, ``"image_size"``.
        problem: what is wrong, without the camera and field.
    """

    def __init__(self, camera: str, field: str, problem: str) -> None:
        self.camera = camera or "<unnamed>"
        self.field = field
        self.problem = problem
        super().__init__(f"camera {self.camera!r}: field {field!r}: {problem}")


class CalibrationError(GeometryError):
    """A calibration file cannot be read or is inconsistent (message names the file)."""
