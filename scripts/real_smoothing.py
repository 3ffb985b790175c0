"""One-Euro smoothing on the real recording, judged against a reference that shares no detection.

For each camera pair of the Pose2Sim demo trials (the single-participant trial and both
participants of the two-participant trial, 60 fps), the pair's lift (shipped model) and its
robust triangulation are smoothed with ``pipeline.smoothing.OneEuroFilter`` and scored (KP*
MPJPE, mm) against the other two cameras' triangulation (no shared detection) and against
the 4-camera triangulation (shares the pair's detections). Prints the mean over the pairs.
Used for docs/multi-person.md ("Does it lower the error?"). Needs the shared data
(RUMPL_SHARED_DATA).

    .venv/bin/python scripts/real_smoothing.py [--model MODEL]
"""

from __future__ import annotations

import argparse
from itertools import combinations
from pathlib import Path

import numpy as np

from rumpl_ros.evaluation.metrics import mpjpe_mm
from rumpl_ros.evaluation.real import EXTRA_TRIALS, TRC_GLOB, TRIAL, load_pose2sim_trial
from rumpl_ros.geometry.triangulation import triangulate_pixels
from rumpl_ros.model.runtime import Lifter, PersonViews
from rumpl_ros.pipeline.smoothing import OneEuroConfig, OneEuroFilter
from rumpl_ros.skeleton import KPSTAR_INDICES

FPS = 60.0
SETTINGS: dict[str, OneEuroConfig | None] = {
    "raw": None,
    "defaults (1 Hz, beta 1.5)": OneEuroConfig(),
    "3 Hz": OneEuroConfig(min_cutoff_hz=3.0),
    "0.5 Hz": OneEuroConfig(min_cutoff_hz=0.5),
    "1 Hz, beta 5": OneEuroConfig(beta=5.0),
}


def smooth(points: np.ndarray, config: OneEuroConfig | None) -> np.ndarray:
    """(F, 17, 3) world metres filtered frame by frame at ``FPS`` (None: unchanged)."""
    if config is None:
        return points
    f = OneEuroFilter((points.shape[1],), 3, config)
    return np.stack([f(round(i * 1e9 / FPS), points[i]) for i in range(len(points))])


def triangulator(cams: list, px: np.ndarray, cf: np.ndarray):
    """A function of camera indices -> (valid (F, 17), points (F, 17, 3) world metres, NaN where not valid):
    the robust triangulation of a trial's frames from those cameras."""

    def triangulate(idx: list[int]) -> tuple[np.ndarray, np.ndarray]:
        t = triangulate_pixels([cams[k] for k in idx], px[:, idx], cf[:, idx])
        return t.valid, np.where(t.valid[..., None], t.points_world, np.nan)

    return triangulate


def trial_table(lifter: Lifter, trial: Path, trc_glob: str) -> dict[str, np.ndarray]:
    """Per setting: mean over pairs of [lifter, triangulation] x [vs other cameras, vs all 4], mm."""
    cams, px, cf = load_pose2sim_trial(None, trial, trc_glob)
    frames, views = px.shape[:2]
    triangulate = triangulator(cams, px, cf)
    all_ok, all_pts = triangulate(list(range(views)))
    scores: dict[str, list[list[float]]] = {k: [] for k in SETTINGS}
    for a, b in combinations(range(views), 2):
        other_ok, other_pts = triangulate([k for k in range(views) if k not in (a, b)])
        pair_ok, pair_pts = triangulate([a, b])
        res = lifter.lift([PersonViews([cams[a], cams[b]], px[i, [a, b]], cf[i, [a, b]]) for i in range(frames)])
        for name, config in SETTINGS.items():
            lift, tri = smooth(res.joints_world_m, config), smooth(pair_pts, config)
            ok = res.valid & pair_ok & other_ok & all_ok & np.isfinite(lift).all(-1) & np.isfinite(tri).all(-1)
            scores[name].append([mpjpe_mm(x, ref, ok, KPSTAR_INDICES)
                                 for ref in (other_pts, all_pts) for x in (lift, tri)])  # fmt: skip
    return {k: np.mean(v, axis=0) for k, v in scores.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="TorchScript lifter (default: the shipped model)")
    args = ap.parse_args()
    lifter = Lifter(args.model)
    for name, (trial, trc_glob) in {"single participant": (TRIAL, TRC_GLOB), **EXTRA_TRIALS}.items():
        print(f"{name}: KP* mm, mean over pairs; lifter / triangulation vs the other cameras | vs all 4")
        for setting, m in trial_table(lifter, trial, trc_glob).items():
            print(f"  {setting:26s} {m[0]:6.1f} / {m[1]:6.1f} | {m[2]:6.1f} / {m[3]:6.1f}")


if __name__ == "__main__":
    main()
