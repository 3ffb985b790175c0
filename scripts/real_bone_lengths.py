"""Per-pair bone lengths imposed on the real recording's 2-camera lifts: does a track's bone-length prior help?

For each camera pair of the Pose2Sim demo trials (the single-participant trial and both
participants of the two-participant trial), the pair's lift (shipped model) and its robust
triangulation get their bone lengths estimated over the whole trial (median of each body
bone's length over the frames that have it) and every frame's body joints are moved the
least, in each joint's two-view information metric, to have those lengths
(``known_shape_floor.fit_bone_lengths``). Scored, KP* MPJPE in mm, mean over the 6 pairs,
against the other two cameras' triangulation (no shared detection) and against the
4-camera triangulation. Every ``--stride``-th frame (the fit takes about 0.1 s per frame).
Used for docs/experiments/2026-12-13-two-view-floor.md. Needs the
shared data (RUMPL_SHARED_DATA).

    .venv/bin/python scripts/real_bone_lengths.py [--model MODEL] [--stride 2]
"""

from __future__ import annotations

import argparse
from itertools import combinations
from pathlib import Path

import numpy as np
from known_shape_floor import BODY_BONES, fit_bone_lengths  # scripts/ is on sys.path
from real_smoothing import triangulator
from tqdm import tqdm

from rumpl_ros.evaluation.metrics import mpjpe_mm
from rumpl_ros.evaluation.real import EXTRA_TRIALS, TRC_GLOB, TRIAL, load_pose2sim_trial
from rumpl_ros.model.runtime import Lifter, PersonViews
from rumpl_ros.skeleton import KPSTAR_INDICES


def median_lengths(points: np.ndarray) -> np.ndarray:
    """(F, 17, 3) world metres -> median length of each of ``BODY_BONES`` over the frames that have it (m)."""
    return np.array([np.nanmedian(np.linalg.norm(points[:, a] - points[:, b], axis=-1)) for a, b in BODY_BONES])


def information(points: np.ndarray, centres: list[np.ndarray], conf: np.ndarray) -> np.ndarray:
    """(17, 3, 3) each joint's information matrix ``sum_v c (I - d d^T)`` from the views' centres to ``points``."""
    out = np.zeros((points.shape[0], 3, 3))
    for centre, c in zip(centres, conf, strict=True):
        d = np.nan_to_num(points) - centre
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        out += np.nan_to_num(c)[:, None, None] * (np.eye(3) - d[:, :, None] * d[:, None, :])
    return out


def trial_scores(lifter: Lifter, trial: Path, trc_glob: str, stride: int) -> tuple[np.ndarray, int]:
    """Mean over pairs of [lift, lift + bones, tri, tri + bones] x [vs other cameras, vs all 4] (mm),
    and how many frames the fit moved."""
    cams, px, cf = load_pose2sim_trial(None, trial, trc_glob)
    frames, views = px.shape[:2]
    triangulate = triangulator(cams, px, cf)
    all_ok, all_pts = triangulate(list(range(views)))
    sel = np.arange(0, frames, stride)
    rows, moved = [], 0
    for a, b in tqdm(list(combinations(range(views), 2)), desc=trial.name, unit="pair"):
        other_ok, other_pts = triangulate([k for k in range(views) if k not in (a, b)])
        pair_ok, pair_pts = triangulate([a, b])
        res = lifter.lift([PersonViews([cams[a], cams[b]], px[i, [a, b]], cf[i, [a, b]]) for i in range(frames)])
        lift = np.where(res.valid[..., None], res.joints_world_m, np.nan)
        centres = [cams[a].centre_world, cams[b].centre_world]
        fitted = {}
        for name, pts, keep in (("lift", lift, pair_ok), ("tri", pair_pts, pair_ok)):
            # only the joints both views triangulate are moved (the lift's single-view joints stay)
            start = np.where(keep[..., None], pts, np.nan)
            lengths = median_lengths(start)
            out = pts[sel].copy()
            for n, i in enumerate(sel):
                fit = fit_bone_lengths(start[i], information(pts[i], centres, cf[i, [a, b]]), lengths)
                out[n] = np.where(keep[i][:, None], fit, pts[i])
                moved += int(not np.allclose(np.nan_to_num(out[n]), np.nan_to_num(pts[i])))
            fitted[name] = out
        ok = (res.valid & pair_ok & other_ok & all_ok)[sel]
        preds = (lift[sel], fitted["lift"], pair_pts[sel], fitted["tri"])
        rows.append([mpjpe_mm(x, ref[sel], ok, KPSTAR_INDICES) for ref in (other_pts, all_pts) for x in preds])
    return np.mean(rows, axis=0), moved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="TorchScript lifter (default: the shipped model)")
    ap.add_argument("--stride", type=int, default=2, help="score every N-th frame (default 2)")
    args = ap.parse_args()
    lifter = Lifter(args.model)
    print("KP* mm, mean over pairs: lift / lift + bones / triangulation / triangulation + bones")
    for name, (trial, trc_glob) in {"single participant": (TRIAL, TRC_GLOB), **EXTRA_TRIALS}.items():
        m, moved = trial_scores(lifter, trial, trc_glob, args.stride)
        print(f"{name}: vs the other cameras {m[0]:.1f} / {m[1]:.1f} / {m[2]:.1f} / {m[3]:.1f};"
              f" vs all 4 {m[4]:.1f} / {m[5]:.1f} / {m[6]:.1f} / {m[7]:.1f} ({moved} frame fits moved joints)")


if __name__ == "__main__":
    main()
