"""Seeded ``triangulate_robust`` inputs and options, for the reference-equality test.

``data/triangulation_reference.npz`` holds the results of these calls computed
before the triangulation speed rework (commit 045dd5e);
``test_triangulation_reference.py`` checks the current code still gives them.
Regenerate only for an intended change of results:
``python test/geometry/triangulation_cases.py``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rumpl_ros.geometry import pixels_to_normalized, project_points_world
from rumpl_ros.geometry.triangulation import triangulate_robust

try:
    from .rigs import body_points, ring_rig
except ImportError:  # run as a script
    from rigs import body_points, ring_rig  # type: ignore[no-redef]

REFERENCE_FILE = Path(__file__).parent / "data" / "triangulation_reference.npz"

#: (name, views, keyword options of triangulate_robust, per-point projections)
OPTIONS: tuple[tuple[str, int, dict[str, Any], bool], ...] = (
    ("v2_default", 2, {}, False),
    ("v3_default", 3, {}, False),
    ("v4_default", 4, {}, False),
    ("v5_default", 5, {}, True),
    ("v8_default", 8, {}, False),
    ("v4_pixel_gate", 4, {"reproj_threshold_px": 15.0}, False),
    ("v5_pixel_model", 5, {"error_model": "pixel"}, False),
    ("v6_options", 6, {"conf_threshold": 0.5, "min_views": 3, "weight_power": 2.0, "reproj_threshold_m": 0.05}, True),
    ("v4_unweighted", 4, {"weight_power": 0.0}, False),
    ("v1_single", 1, {}, False),
)


def inputs(views: int, seed: int, per_point: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(points_norm (N, V, 2), projections, weights (N, V), focal (N, V)) with noise, outliers and gaps."""
    rng = np.random.default_rng(seed)
    cams = ring_rig(views, rng=rng)
    pts = np.concatenate([body_points(60, rng), rng.normal(0, 5, (4, 3))])  # some far off / behind cameras
    n = len(pts)
    px = np.stack([project_points_world(c, pts)[0] for c in cams], axis=1) + rng.normal(0, 2, (n, views, 2))
    out = rng.random((n, views)) < 0.15
    px[out] += rng.normal(0, 120, (int(out.sum()), 2))
    px[rng.random((n, views)) < 0.08] = np.nan
    w = rng.uniform(0.0, 1.0, (n, views))
    w[rng.random((n, views)) < 0.05] = np.nan
    norm = np.stack([pixels_to_normalized(c, px[:, i]) for i, c in enumerate(cams)], axis=1)
    proj = np.stack([c.projection_matrix for c in cams])
    focal = np.broadcast_to(np.array([c.K[0, 0] for c in cams]), (n, views)).copy()
    if per_point:
        proj = np.broadcast_to(proj, (n, views, 3, 4)).copy()
    return norm, proj, w, focal


def results() -> dict[str, np.ndarray]:
    """Every ``RobustTriangulation`` field of every case, keyed ``"<case>_<field>"``."""
    out: dict[str, np.ndarray] = {}
    for k, (name, views, opts, per_point) in enumerate(OPTIONS):
        norm, proj, w, focal = inputs(views, 100 + k, per_point)
        res = triangulate_robust(norm, proj, w, focal, **opts)
        for field, value in res._asdict().items():
            out[f"{name}_{field}"] = np.asarray(value)
    return out


def main() -> int:
    """Write ``REFERENCE_FILE`` from the current triangulation."""
    REFERENCE_FILE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(REFERENCE_FILE, **results())
    print(f"wrote {REFERENCE_FILE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
