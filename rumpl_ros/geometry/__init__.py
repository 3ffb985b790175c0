"""Geometry core: cameras, distortion, world rays and triangulation (numpy, OpenCV)."""

from .calibration import load_calibration_toml
from .camera import DISTORTION_LENGTHS, Camera, DistortionModel, look_at_rotation
from .errors import CalibrationError, CameraError, GeometryError
from .projection import (
    distort_normalized,
    normalized_to_pixels,
    pixels_to_normalized,
    pixels_to_rays_world,
    points_world_to_camera,
    project_points_world,
)
from .triangulation import triangulate_dlt

__all__ = [
    "DISTORTION_LENGTHS",
    "CalibrationError",
    "Camera",
    "CameraError",
    "DistortionModel",
    "GeometryError",
    "distort_normalized",
    "load_calibration_toml",
    "look_at_rotation",
    "normalized_to_pixels",
    "pixels_to_normalized",
    "pixels_to_rays_world",
    "points_world_to_camera",
    "project_points_world",
    "triangulate_dlt",
]
