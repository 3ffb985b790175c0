"""Geometry core: cameras, distortion, world rays and triangulation (numpy, OpenCV)."""

from .calibration import (
    camera_from_camera_info,
    load_calibration_toml,
    load_cameras,
    load_cameras_yaml,
    load_opencv_yaml,
    pose_from_tf,
    quaternion_xyzw_to_rotation,
    rotation_to_quaternion_xyzw,
    save_cameras_yaml,
)
from .camera import DISTORTION_LENGTHS, Camera, DistortionModel, look_at_rotation
from .errors import CalibrationError, CameraError, GeometryError
from .projection import (
    distort_normalized,
    normalized_to_directions_world,
    normalized_to_pixels,
    pixels_to_normalized,
    pixels_to_rays_world,
    points_world_to_camera,
    project_points_world,
)
from .triangulation import (
    DEFAULT_CONF_THRESHOLD,
    DEFAULT_REPROJ_THRESHOLD_M,
    DEFAULT_WEIGHT_POWER,
    PixelTriangulation,
    RobustTriangulation,
    triangulate_dlt,
    triangulate_pixels,
    triangulate_robust,
)

__all__ = [
    "DEFAULT_CONF_THRESHOLD",
    "DEFAULT_REPROJ_THRESHOLD_M",
    "DEFAULT_WEIGHT_POWER",
    "DISTORTION_LENGTHS",
    "CalibrationError",
    "Camera",
    "CameraError",
    "DistortionModel",
    "GeometryError",
    "PixelTriangulation",
    "RobustTriangulation",
    "camera_from_camera_info",
    "distort_normalized",
    "load_calibration_toml",
    "load_cameras",
    "load_cameras_yaml",
    "load_opencv_yaml",
    "look_at_rotation",
    "normalized_to_directions_world",
    "normalized_to_pixels",
    "pixels_to_normalized",
    "pixels_to_rays_world",
    "points_world_to_camera",
    "pose_from_tf",
    "project_points_world",
    "quaternion_xyzw_to_rotation",
    "rotation_to_quaternion_xyzw",
    "save_cameras_yaml",
    "triangulate_dlt",
    "triangulate_pixels",
    "triangulate_robust",
]
