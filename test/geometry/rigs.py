"""Synthetic camera rigs shared by the geometry tests."""

from __future__ import annotations

import numpy as np

from rumpl_ros.geometry import Camera, look_at_rotation

DISTORTIONS: dict[str, list[float]] = {
    "plumb_bob": [-0.12, 0.03, 0.001, -0.0015, -0.002],
    "rational_polynomial": [0.3, -0.05, 0.0008, -0.0004, 0.001, 0.45, 0.0, 0.0],
    "equidistant": [0.03, -0.01, 0.004, -0.001],
}


def ring_rig(
    num_views: int = 4,
    radius_m: float = 3.5,
    model: str = "plumb_bob",
    rng: np.random.Generator | None = None,
    target: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> list[Camera]:
    """``num_views`` cameras on a ring around ``target``, looking at it (heights 1.2-2.6 m)."""
    rng = rng or np.random.default_rng(0)
    cams = []
    for i in range(num_views):
        a = 2 * np.pi * i / num_views + rng.uniform(-0.3, 0.3)
        r = radius_m * rng.uniform(0.8, 1.2)
        eye = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(1.2, 2.6)])
        R = look_at_rotation(eye, np.asarray(target) + rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.2, 0.2))
        f = rng.uniform(700, 1500) if model != "equidistant" else rng.uniform(300, 500)
        w, h = (1280, 720) if i % 2 else (1920, 1080)
        K = [
            [f, rng.uniform(-0.5, 0.5), w / 2 + rng.uniform(-20, 20)],
            [0, f * rng.uniform(0.98, 1.02), h / 2],
            [0, 0, 1],
        ]
        cams.append(
            Camera(f"cam{i}", K=K, D=DISTORTIONS[model], distortion_model=model, image_size=(w, h), R=R, t=-R @ eye)
        )
    return cams


def body_points(num: int = 17, rng: np.random.Generator | None = None) -> np.ndarray:
    """(num, 3) points in a person-sized box around (0, 0, 1) m."""
    rng = rng or np.random.default_rng(1)
    return rng.uniform([-0.3, -0.3, -0.85], [0.3, 0.3, 0.85], (num, 3)) + np.array([0.0, 0.0, 1.0])
