"""Scenario of the live-node tests: a distorted camera rig, a known 3D motion (world metres), camera_info."""

from __future__ import annotations

from typing import Any

import numpy as np

from rumpl_ros.geometry import Camera, look_at_rotation

#: A standing person, COCO-17, world metres (x forward, y left, z up), facing +x.
STANDING_POSE_M = np.array([
    [0.10, 0.00, 1.62], [0.08, 0.03, 1.66], [0.08, -0.03, 1.66], [0.02, 0.07, 1.64], [0.02, -0.07, 1.64],
    [0.00, 0.19, 1.42], [0.00, -0.19, 1.42], [0.02, 0.24, 1.14], [0.02, -0.24, 1.14], [0.08, 0.25, 0.88],
    [0.08, -0.25, 0.88], [0.00, 0.11, 0.95], [0.00, -0.11, 0.95], [0.03, 0.12, 0.52], [0.03, -0.12, 0.52],
    [0.00, 0.12, 0.09], [0.00, -0.12, 0.09],
])


def known_motion(frames: int, fps: float = 30.0) -> np.ndarray:
    """(F, 17, 3) the standing pose walking a slow circle of radius 0.8 m, arms swinging."""
    t = np.arange(frames) / fps
    out = np.repeat(STANDING_POSE_M[None], frames, axis=0)
    swing = 0.25 * np.sin(2 * np.pi * 0.8 * t)
    out[:, [9, 10], 0] += np.stack([swing, -swing], axis=1)
    out[:, [7, 8], 0] += 0.5 * np.stack([swing, -swing], axis=1)
    yaw = 0.3 * t
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.stack([np.stack([c, -s, 0 * c], -1), np.stack([s, c, 0 * c], -1),
                    np.stack([0 * c, 0 * c, 1 + 0 * c], -1)], axis=1)  # (F, 3, 3)
    centre = np.stack([0.8 * np.cos(yaw), 0.8 * np.sin(yaw), 0 * yaw], axis=-1)
    return np.einsum("fij,fkj->fki", rot, out) + centre[:, None, :]


def rig(n: int = 3) -> list[Camera]:
    """``n`` cameras 4-5 m around the origin with real distortion, 1280x720."""
    cams = []
    for i in range(n):
        az = 2 * np.pi * i / n + 0.4
        eye = np.array([4.5 * np.cos(az), 4.5 * np.sin(az), 2.0 + 0.4 * i])
        R = look_at_rotation(eye, np.array([0.0, 0.0, 1.0]))
        K = np.array([[1000.0 + 50 * i, 0, 640], [0, 1000.0 + 50 * i, 360], [0, 0, 1]])
        cams.append(Camera(f"cam{i}", K, np.array([-0.12, 0.05, 0.001, -0.001, 0.0]), (1280, 720), R=R,
                           t=-R @ eye, frame_id=f"cam{i}_optical_frame"))
    return cams


def camera_info_msg(factory: Any, cam: Camera, stamp_ns: int) -> Any:
    """``sensor_msgs/CameraInfo`` of ``cam`` (raw image: K, D, identity R, P = [K | 0]) from a message factory."""
    msg = factory.new("sensor_msgs/msg/CameraInfo")
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 10**9)
    msg.header.frame_id = cam.frame_id
    msg.width, msg.height = (int(v) for v in cam.image_size)
    msg.distortion_model = cam.distortion_model
    msg.d = [float(v) for v in cam.D]
    msg.k = [float(v) for v in cam.K.reshape(-1)]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [float(v) for v in np.hstack([cam.K, np.zeros((3, 1))]).reshape(-1)]
    return msg
