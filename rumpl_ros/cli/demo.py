"""``rumpl demo``: the main job for a newcomer.

Until every part exists, it runs the parts that already work and says plainly
what is missing.
"""

from __future__ import annotations

import argparse

import numpy as np

from rumpl_ros import resources
from rumpl_ros.geometry import Camera, look_at_rotation, pixels_to_normalized, project_points_world, triangulate_dlt

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the end-to-end demo", description=__doc__)
    p.add_argument("--seed", type=int, default=0, help="random seed of the synthetic check")
    p.set_defaults(func=run)


def _geometry_check(seed: int) -> float:
    rng = np.random.default_rng(seed)
    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    cams = []
    for i, az in enumerate(np.deg2rad([0, 90, 200])):
        eye = np.array([4 * np.cos(az), 4 * np.sin(az), 2.0])
        R = look_at_rotation(eye, np.array([0, 0, 1.0]))
        cams.append(Camera(f"cam{i}", K, np.zeros(5), (1280, 720), R=R, t=-R @ eye))
    pts = rng.uniform(-0.5, 0.5, size=(17, 3)) + np.array([0, 0, 1.0])
    norm = np.stack([pixels_to_normalized(c, project_points_world(c, pts)[0]) for c in cams], axis=1)
    proj = np.stack([c.projection_matrix for c in cams])
    est, _ = triangulate_dlt(norm, proj, np.ones((17, 3)))
    return float(np.abs(est - pts).max())


def run(args: argparse.Namespace) -> int:
    print("rumpl demo")
    err = _geometry_check(args.seed)
    print(f"  [ok] geometry core: 3-camera noise-free triangulation, max error {err:.2e} m")
    missing = []
    for what, finder in (("default model", resources.default_model_path), ("demo bag", resources.demo_bag_path)):
        try:
            print(f"  [ok] {what}: {finder()}")
        except resources.ResourceNotFoundError:
            missing.append(what)
            print(f"  [missing] {what}: not shipped yet")
    if missing:
        print("The full demo (node + demo bag + evaluation) needs: " + ", ".join(missing) + ".")
    return 0
