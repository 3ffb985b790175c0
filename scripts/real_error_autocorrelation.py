"""Temporal autocorrelation of real 2D detector residuals (Pose2Sim demo, 60 fps).

Residual = OpenPose keypoint (pixels) minus the projection of the robust 4-camera
triangulation (world metres -> pixels), per camera, joint and image axis, for keypoints
with confidence >= 0.3. Prints the mean autocorrelation at several lags for the full
residual, its per-view common part (median over joints) and the rest. Used for
docs/synthetic-data.md ("Errors over time"). Needs the shared data (RUMPL_SHARED_DATA).

    .venv/bin/python scripts/real_error_autocorrelation.py
"""

from __future__ import annotations

import numpy as np

from rumpl_ros.evaluation.real import load_pose2sim_trial
from rumpl_ros.geometry.projection import project_points_world
from rumpl_ros.geometry.triangulation import triangulate_pixels

FPS = 60.0
LAGS = (1, 5, 15, 30)


def residuals() -> np.ndarray:
    """(F, V, 17, 2) detection minus reprojected reference, pixels; NaN where not usable."""
    cams, px, cf = load_pose2sim_trial()
    ref = triangulate_pixels(cams, px, cf)
    pts = np.where(ref.valid[..., None], ref.points_world, np.nan)
    out = []
    for v, cam in enumerate(cams):
        r = px[:, v] - project_points_world(cam, np.nan_to_num(pts))[0]
        r[~ref.valid | (cf[:, v] < 0.3)] = np.nan
        out.append(r)
    return np.stack(out, axis=1)


def autocorrelation(x: np.ndarray, lag: int) -> float:
    """Pearson correlation of a series with itself ``lag`` samples later (NaN-aware)."""
    a, b = x[:-lag], x[lag:]
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    return float((a * b).mean() / np.sqrt((a * a).mean() * (b * b).mean()))


def main() -> None:
    res = residuals()
    common = np.nanmedian(res, axis=2, keepdims=True)
    parts = {"per-joint residual": res, "per-view common shift": common, "residual minus common": res - common}
    for name, x in parts.items():
        series = x.reshape(x.shape[0], -1)
        usable = [k for k in range(series.shape[1]) if np.isfinite(series[:, k]).sum() > 40]
        for lag in LAGS:
            acf = np.mean([autocorrelation(series[:, k], lag) for k in usable])
            print(f"{name:24s} lag {lag:2d} ({lag / FPS * 1000:3.0f} ms): mean autocorrelation {acf:+.2f}")


if __name__ == "__main__":
    main()
