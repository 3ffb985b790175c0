#!/usr/bin/env python3
"""Calibrate the synthetic 2D error model (``rumpl_ros.synth.noise``) on real OpenPose detections.

Data: the Pose2Sim demo (``shared/data/pose2sim_demo``), single-participant
balancing trial, 4 calibrated cameras, 100 frames of OpenPose BODY_25B
detections (the first 17 keypoints are COCO-17).

Procedure (the numbers go to ``docs/synthetic-data.md``):

1. Pick the subject in every image (the detection nearest to the reprojected
   TRC reference), undistort the keypoints.
2. Reference 3D: confidence-weighted DLT of the 4 views with rejection of the
   worst view while its residual exceeds 5% of the person height (>= 3 views).
3. *Measurement*: residuals of every detection against the reprojection of the
   confidence-weighted 4-view DLT of the detections (no rejection), divided by
   the person height in that image; confidence statistics alongside.
4. The same measurement on the error model: the model corrupts the exact
   projections of the reference 3D into the same 4 cameras (many repeats), and
   the corrupted keypoints go through the identical measurement. Because the
   triangulation absorbs part of every error, the model is fitted so that the
   *measured* statistics agree, not the raw model spread.

Usage::

    .venv/bin/python scripts/calibrate_error_model.py [--fit] [--repeats 20]

Without ``--fit`` it evaluates the defaults of ``ErrorModelConfig``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from scipy.stats import spearmanr

from rumpl_ros.datasets import (
    load_pose2sim_openpose,
    load_trc,
    pose2sim_demo_dir,
    pose2sim_select_person,
    trc_to_coco17,
)
from rumpl_ros.geometry import (
    Camera,
    load_calibration_toml,
    pixels_to_normalized,
    project_points_world,
    triangulate_dlt,
)
from rumpl_ros.skeleton import COCO17_FLIP, KPSTAR_INDICES
from rumpl_ros.synth.noise import (
    ErrorModelConfig,
    corrupt_keypoints,
    face_visibility_cos,
    person_height_m,
    person_height_px,
    self_occlusion,
)
from rumpl_ros.synth.scene import Rig, project_batch

TRIAL = Path("S00_P00_SingleParticipant") / "S00_P00_T01_BalancingTrial"
TRC_FILE = "S00_P00_T01_BalancingTrial_0-100.trc"
BODY = np.arange(5, 17)
FACE = np.arange(5)
GROUPS = {
    "shoulders": [5, 6],
    "elbows": [7, 8],
    "wrists": [9, 10],
    "hips": [11, 12],
    "knees": [13, 14],
    "ankles": [15, 16],
}


def demo_dir() -> Path:
    session = pose2sim_demo_dir()
    if session is None:
        raise SystemExit("pose2sim demo data not found (set RUMPL_SHARED_DATA to the shared data folder)")
    return session


def load_real(session: Path) -> tuple[list[Camera], np.ndarray, np.ndarray]:
    """Cameras, subject detections (F, V, 17, 2) raw pixels (NaN missing) and confidences (F, V, 17).

    The subject is the person nearest to the reprojected TRC reference in each image.
    """
    cams = list(load_calibration_toml(session / "S00_Calibration" / "Calib_qualisys.toml").values())
    trial = session / TRIAL
    ref = trc_to_coco17(load_trc(trial / "pose-3d" / TRC_FILE))
    openpose = load_pose2sim_openpose(trial)
    if len(openpose) != len(cams):
        raise SystemExit(f"{trial}: {len(openpose)} cameras of detections for {len(cams)} calibrated cameras")
    det, conf = [], []
    for cam, key in zip(cams, sorted(openpose), strict=True):
        expected, _ = project_points_world(cam, ref)
        person = pose2sim_select_person(openpose[key][:, :, :17], expected)
        det.append(person[..., :2])
        conf.append(person[..., 2])
    det, conf = np.stack(det, axis=1), np.stack(conf, axis=1)
    conf = np.where(np.isfinite(det[..., 0]), conf, 0.0)
    return cams, det, conf


def dlt(xn: np.ndarray, P: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(F, V, J, 2) normalised points, (V, 3, 4), (F, V, J) weights -> (F, J, 3)."""
    f, v, j, _ = xn.shape
    pts = np.transpose(xn, (0, 2, 1, 3)).reshape(f * j, v, 2)
    ww = np.transpose(w, (0, 2, 1)).reshape(f * j, v)
    X, _ = triangulate_dlt(pts, P, ww)
    return X.reshape(f, j, 3)


def reproject_norm(X: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(F, J, 3) -> (F, V, J, 2) normalised projections."""
    cam = np.einsum("vik,fjk->fvji", P[:, :, :3], X) + P[None, :, None, :, 3]
    return cam[..., :2] / cam[..., 2:3]


def robust_reference(xn: np.ndarray, conf: np.ndarray, P: np.ndarray, fpx: np.ndarray) -> np.ndarray:
    """Weighted DLT, rejecting the worst view while it is off by > 5% of the person height."""
    w = conf.copy()
    for _ in range(3):
        X = dlt(xn, P, w)
        h = person_height_px_static(X, P, fpx)
        r = np.linalg.norm(xn - reproject_norm(X, P), axis=-1) * fpx[None, :, None] / h[..., None]
        r = np.where((w > 0) & np.isfinite(r), r, -1.0)
        worst = np.argmax(r, axis=1)  # (F, J)
        worst_r = np.take_along_axis(r, worst[:, None], axis=1)[:, 0]
        n_views = (w > 0).sum(axis=1)
        reject = (worst_r > 0.05) & (n_views >= 3)
        fi, ji = np.nonzero(reject)
        if not len(fi):
            break
        w[fi, worst[fi, ji], ji] = 0.0
    return dlt(xn, P, w)


def person_height_px_static(X: np.ndarray, P: np.ndarray, fpx: np.ndarray) -> np.ndarray:
    """(F, V) person height in pixels for a fixed rig (f * H / z of the body centre)."""
    height = np.nanmedian(person_height_m(X))
    centre = np.nanmean(X, axis=1)
    z = centre @ P[:, 2, :3].T + P[:, 2, 3]
    return fpx[None, :] * height / z


def measure(xn: np.ndarray, conf: np.ndarray, P: np.ndarray, fpx: np.ndarray, h: np.ndarray) -> dict[str, np.ndarray]:
    """Residuals (fraction of person height) against the confidence-weighted all-view DLT."""
    X = dlt(xn, P, conf)
    r = np.linalg.norm(xn - reproject_norm(X, P), axis=-1) * fpx[None, :, None] / h[..., None]
    r_swap = np.linalg.norm(xn - reproject_norm(X, P)[:, :, COCO17_FLIP], axis=-1) * fpx[None, :, None] / h[..., None]
    observed = (conf > 0) & np.isfinite(r)
    res = (xn - reproject_norm(X, P)) * fpx[None, :, None, None] / h[..., None, None]
    return {"r": np.where(observed, r, np.nan), "r_swap": r_swap, "conf": conf, "observed": observed, "res": res}


def summarise(m: dict[str, np.ndarray], occluded: np.ndarray, hidden: np.ndarray) -> dict[str, float]:
    """The statistics compared between real and model."""
    r, conf, obs = m["r"], m["conf"], m["observed"]
    out: dict[str, float] = {}
    body = np.zeros(17, bool)
    body[BODY] = True
    groups = {
        "all": obs,
        "body": obs & body,
        "face_vis": obs & ~body & (hidden <= 0),
        "face_hid": obs & ~body & (hidden > 0),
    }
    for name, sel in groups.items():
        rr = r[sel]
        if rr.size == 0:
            continue
        out[f"{name}.median"] = float(np.median(rr))
        out[f"{name}.p90"] = float(np.quantile(rr, 0.9))
        if name in ("all", "body"):
            out[f"{name}.p25"] = float(np.quantile(rr, 0.25))
            out[f"{name}.p75"] = float(np.quantile(rr, 0.75))
            out[f"{name}.p99"] = float(np.quantile(rr, 0.99))
            out[f"{name}.gt5"] = float(np.mean(rr > 0.05))
            out[f"{name}.gt10"] = float(np.mean(rr > 0.10))
            for q in (0.01, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99):
                out[f"{name}.conf_q{round(q * 100):02d}"] = float(np.quantile(conf[sel], q))
            out[f"{name}.spearman"] = float(spearmanr(conf[sel], rr).statistic)
            low = sel & (conf < 0.3)
            out[f"{name}.conf_lt03"] = float(low.sum() / max(sel.sum(), 1))
            out[f"{name}.median_r_conf_lt03"] = float(np.median(r[low])) if low.any() else float("nan")
            out[f"{name}.median_r_conf_ge03"] = float(np.median(r[sel & (conf >= 0.3)]))
        out[f"{name}.conf_median"] = float(np.median(conf[sel]))
    face = ~body
    out["face_vis.det_rate"] = float(obs[:, :, face][hidden[:, :, face] <= 0].mean())
    out["face_hid.det_rate"] = float(obs[:, :, face][hidden[:, :, face] > 0].mean())
    out["body.det_rate"] = float(obs[:, :, body].mean())
    occ_b = occluded[:, :, body]
    rb = r[:, :, body]
    out["body.occ_ratio"] = float(np.nanmedian(rb[occ_b]) / np.nanmedian(rb[~occ_b]))
    out["body.occ_conf_median"] = float(np.median(conf[:, :, body][occ_b & obs[:, :, body]]))
    per_view = np.nanmedian(np.where(obs[:, :, body], rb, np.nan), axis=2)
    out["body.view_log_std"] = float(np.nanstd(np.log(per_view)))
    res = m["res"][:, :, BODY]
    common = np.nanmean(res, axis=2, keepdims=True)
    out["body.common_frac"] = float(np.nanmean(np.sum(common**2, -1)) / np.nanmean(np.sum(res**2, -1)))
    for group, idx in GROUPS.items():
        out[f"median.{group}"] = float(np.nanmedian(np.where(obs[:, :, idx], r[:, :, idx], np.nan)))
    swap = obs & (m["r_swap"] < 0.5 * r) & (r > 0.05)
    out["body.swap_like"] = float(swap[:, :, body].sum() / max(obs[:, :, body].sum(), 1))
    return out


class Setup:
    """The real rig and reference pose, ready to simulate the measurement on."""

    def __init__(self, session: Path) -> None:
        self.cams, det, self.conf = load_real(session)
        self.V = len(self.cams)
        self.P = np.stack([c.projection_matrix for c in self.cams])
        self.fpx = np.array([0.5 * (c.K[0, 0] + c.K[1, 1]) for c in self.cams])
        self.xn = np.stack([pixels_to_normalized(c, det[:, v]) for v, c in enumerate(self.cams)], axis=1)
        self.X = robust_reference(self.xn, self.conf, self.P, self.fpx)
        # Frames where every joint has a reference (face joints need 2 views).
        self.frames = np.flatnonzero(np.all(np.isfinite(self.X), axis=(1, 2)))
        self.h = person_height_px_static(self.X, self.P, self.fpx)
        n = self.X.shape[0]
        self.rig = Rig(
            K=np.broadcast_to(np.stack([c.K for c in self.cams]), (n, self.V, 3, 3)).copy(),
            R=np.broadcast_to(np.stack([c.R for c in self.cams]), (n, self.V, 3, 3)).copy(),
            t=np.broadcast_to(np.stack([c.t for c in self.cams]), (n, self.V, 3)).copy(),
            image_wh=np.broadcast_to(np.array([c.image_size for c in self.cams], float), (n, self.V, 2)).copy(),
            view_mask=np.ones((n, self.V), bool),
        )
        Xs = np.nan_to_num(self.X)
        px, depth = project_batch(self.rig, Xs)
        self.occluded = self_occlusion(self.rig, Xs, px, depth)
        self.hidden = np.zeros_like(self.conf)
        thr = np.asarray(ErrorModelConfig().face_hidden_cos)
        self.hidden[..., :5] = np.clip((thr - face_visibility_cos(self.rig, Xs)) / (thr + 1.0), 0.0, 1.0)
        self.real = measure(self.xn, self.conf, self.P, self.fpx, self.h)
        self.real_h_model = person_height_px(self.rig, Xs, person_height_m(Xs))

    def real_stats(self, pairs: bool = False) -> dict[str, float]:
        sel = self.frames
        m = {k: v[sel] for k, v in self.real.items()}
        out = summarise(m, self.occluded[sel], self.hidden[sel])
        if pairs:
            out["pairs.mpjpe_kpstar_mm"] = pair_mpjpe_mm(self.xn[sel], self.conf[sel], self.P, self.fpx)
        return out

    def simulate(self, cfg: ErrorModelConfig, repeats: int, seed: int = 0, pairs: bool = False) -> dict[str, float]:
        rng = np.random.default_rng(seed)
        sel = np.tile(self.frames, repeats)
        rig = Rig(*(a[sel] for a in self.rig))
        X = self.X[sel]
        px, depth = project_batch(rig, X)
        noisy, conf = corrupt_keypoints(rng, px, depth, rig.image_wh, rig.view_mask, X, rig, cfg)
        K = rig.K
        xn = np.stack(
            [
                (noisy[..., 0] - K[:, :, None, 0, 2]) / K[:, :, None, 0, 0],
                (noisy[..., 1] - K[:, :, None, 1, 2]) / K[:, :, None, 1, 1],
            ],
            axis=-1,
        )
        m = measure(xn, conf, self.P, self.fpx, self.h[sel])
        out = summarise(m, self.occluded[sel], self.hidden[sel])
        if pairs:
            out["pairs.mpjpe_kpstar_mm"] = pair_mpjpe_mm(xn, conf, self.P, self.fpx)
        return out


#: Fit stages: (parameters, statistics matched with their weights). Parameters are
#: (name, lower, upper); ``conf_face`` / ``conf_body`` set ``conf_logit_mean`` of the
#: face / body joints.
ERROR_STAGE = (
    (
        ("spread_scale", 0.002, 0.2),
        ("view_shift", 0.0, 0.1),
        ("sigma_exponent", 0.0, 1.5),
        ("view_log_std", 0.0, 1.5),
        ("joint_log_std", 0.0, 1.5),
        ("outlier_prob", 0.0, 0.05),
        ("occluded_scale", 1.0, 4.0),
        ("face_hidden_scale", 0.0, 20.0),
        ("face_hidden_drop_prob", 0.0, 1.0),
    ),
    {
        "all.median": 2.0,
        "all.p90": 2.0,
        "pairs.mpjpe_kpstar_mm": 3.0,
        "body.p25": 1.0,
        "body.median": 5.0,
        "body.p75": 1.0,
        "body.p90": 3.0,
        "body.p99": 0.3,
        "body.gt5": 0.3,
        "body.gt10": 1.0,
        "body.view_log_std": 1.0,
        "body.occ_ratio": 0.5,
        "body.common_frac": 2.0,
        "face_vis.median": 1.0,
        "face_hid.median": 1.0,
        "face_hid.det_rate": 1.0,
        "median.shoulders": 1.0,
        "median.elbows": 1.0,
        "median.wrists": 1.0,
        "median.hips": 1.0,
        "median.knees": 1.0,
        "median.ankles": 1.0,
    },
)
CONF_STAGE = (
    (
        ("conf_face", -1.0, 3.0),
        ("conf_body", -1.0, 3.0),
        ("conf_difficulty_slope", -1.0, 3.0),
        ("conf_logit_std", 0.01, 1.5),
        ("conf_logit_tail", 0.0, 2.0),
        ("conf_occluded_logit", -2.0, 1.0),
        ("face_hidden_logit", -6.0, 0.0),
    ),
    {
        "body.conf_q05": 1.0,
        "body.conf_q10": 1.0,
        "body.conf_q25": 1.0,
        "body.conf_q50": 2.0,
        "body.conf_q75": 1.0,
        "body.conf_q90": 1.0,
        "body.conf_q99": 0.5,
        "body.conf_lt03": 1.0,
        "face_vis.conf_median": 1.0,
        "face_hid.conf_median": 1.0,
        "body.occ_conf_median": 0.5,
        "body.spearman": 1.0,
    },
)


def logit(p: float) -> float:
    p = min(max(p, 1e-4), 1 - 1e-4)
    return float(np.log(p / (1 - p)))


def transform(name: str, value: float) -> float:
    """Statistic -> comparison scale (log for spreads, logit for probabilities and confidences)."""
    if "conf" in name or name.endswith(("det_rate", "gt5", "gt10")):
        return logit(value)
    if name.endswith(("view_log_std", "spearman", "common_frac")):
        return value
    return float(np.log(max(value, 1e-6)))


def with_params(base: ErrorModelConfig, params: tuple, x: np.ndarray) -> ErrorModelConfig:
    kw: dict[str, object] = {}
    mean = list(base.conf_logit_mean)
    for (name, lo, hi), val in zip(params, x, strict=True):
        val = float(np.clip(val, lo, hi))
        if name == "conf_face":
            mean[:5] = [val] * 5
        elif name == "conf_body":
            mean[5:] = [val] * 12
        else:
            kw[name] = val
    return dataclasses.replace(base, conf_logit_mean=tuple(mean), **kw)


def params_of(cfg: ErrorModelConfig, params: tuple) -> np.ndarray:
    special = {"conf_face": cfg.conf_logit_mean[0], "conf_body": cfg.conf_logit_mean[5]}
    return np.asarray([special.get(name, getattr(cfg, name, None)) for name, _lo, _hi in params], dtype=np.float64)


def loss(real: dict[str, float], sim: dict[str, float], targets: dict[str, float]) -> float:
    return sum(w * (transform(k, sim[k]) - transform(k, real[k])) ** 2 for k, w in targets.items())


def fit(setup: Setup, base: ErrorModelConfig, repeats: int, iters: int, rounds: int = 1) -> ErrorModelConfig:
    """Nelder-Mead in stages (error spread, then confidence), with common random numbers."""
    real = setup.real_stats(pairs=True)
    cfg = base
    for rnd in range(rounds):
        for params, targets in (ERROR_STAGE, CONF_STAGE):
            pairs = any(k.startswith("pairs.") for k in targets)

            def objective(
                x: np.ndarray,
                params: tuple = params,
                targets: dict = targets,
                cfg: ErrorModelConfig = cfg,
                pairs: bool = pairs,
            ) -> float:
                sim = setup.simulate(with_params(cfg, params, x), repeats, seed=1, pairs=pairs)
                return loss(real, sim, targets)

            x0 = params_of(cfg, params)
            res = minimize(
                objective,
                x0,
                method="Nelder-Mead",
                options={"maxfev": iters, "xatol": 1e-4, "fatol": 1e-5, "adaptive": True},
            )
            print(
                f"round {rnd} stage {params[0][0]}..: loss {objective(x0):.4f} -> {res.fun:.4f} "
                f"({res.nfev} evaluations)",
                file=sys.stderr,
            )
            cfg = with_params(cfg, params, res.x)
    return cfg


def pair_mpjpe_mm(xn: np.ndarray, conf: np.ndarray, P: np.ndarray, fpx: np.ndarray) -> float:
    """Mean KP* error (mm) of every 2-camera DLT against the robust all-view reference of the same keypoints."""
    ref = robust_reference(xn, conf, P, fpx)
    errors = []
    for a in range(len(P)):
        for b in range(a + 1, len(P)):
            X = dlt(xn[:, [a, b]], P[[a, b]], conf[:, [a, b]])[:, list(KPSTAR_INDICES)]
            e = np.linalg.norm(X - ref[:, list(KPSTAR_INDICES)], axis=-1)
            errors.append(e[np.isfinite(e)])
    return 1000.0 * float(np.mean(np.concatenate(errors)))


def random_rig_report(cfg: ErrorModelConfig, n: int = 4000, seed: int = 0) -> str:
    """Statistics of the model on the training distribution (random rigs, CMU test-subject poses)."""
    from rumpl_ros.synth import motion
    from rumpl_ros.synth.dataset import SyntheticBatchGenerator
    from rumpl_ros.synth.scene import SceneConfig, place_person, sample_placement, sample_rig

    motions = motion.load_cmu_corpus(subjects=motion.split_subjects().test, target_fps=30.0)
    poses = np.concatenate([m.joints_world_m for m in motions])
    rng = np.random.default_rng(seed)
    scene = SceneConfig()
    lines = [
        "| views | model error median | p90 | > 10 % | DLT residual median | p90 | > 10 % |"
        " 2-view DLT MPJPE KP* (mm) | observed | swapped views |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for views in (2, 4):
        batch_poses = poses[rng.integers(0, len(poses), n)]
        yaw, offset = sample_placement(rng, scene, n)
        joints = place_person(batch_poses, yaw, offset)
        rig = sample_rig(rng, scene, np.full(n, views), joints.mean(axis=1))
        px, depth = project_batch(rig, joints)
        noisy, conf, det = corrupt_keypoints(
            rng, px, depth, rig.image_wh, rig.view_mask, joints, rig, cfg, return_details=True
        )
        true = np.linalg.norm(noisy - px, axis=-1) / det.height_px[..., None]
        t = true[np.isfinite(true)]
        K = rig.K
        xn = np.stack(
            [
                (noisy[..., 0] - K[..., None, 0, 2]) / K[..., None, 0, 0],
                (noisy[..., 1] - K[..., None, 1, 2]) / K[..., None, 1, 1],
            ],
            axis=-1,
        )
        P = np.concatenate([rig.R, rig.t[..., None]], axis=-1)
        pts = np.swapaxes(xn, 1, 2).reshape(n * 17, views, 2)
        Pn = np.broadcast_to(P[:, None], (n, 17, views, 3, 4)).reshape(n * 17, views, 3, 4)
        X, _ = triangulate_dlt(pts, Pn, np.swapaxes(conf, 1, 2).reshape(n * 17, views))
        X = X.reshape(n, 17, 3)
        reproj, _ = project_batch(rig, np.nan_to_num(X))
        resid = np.linalg.norm(noisy - reproj, axis=-1) / det.height_px[..., None]
        resid = resid[np.isfinite(resid) & np.isfinite(X[:, None, :, 0])]
        e = np.linalg.norm(X - joints, axis=-1)[:, list(KPSTAR_INDICES)]
        mpjpe = 1000 * np.nanmean(e) if views == 2 else float("nan")
        swapped = np.mean(np.any(det.source != np.arange(17), axis=-1))
        lines.append(
            f"| {views} | {np.median(t):.4f} | {np.quantile(t, 0.9):.4f} | {np.mean(t > 0.1):.4f} "
            f"| {np.median(resid):.4f} | {np.quantile(resid, 0.9):.4f} | {np.mean(resid > 0.1):.4f} "
            f"| {mpjpe:.1f} | {np.mean(conf > 0):.3f} | {swapped:.4f} |"
        )
    gen = SyntheticBatchGenerator(poses, noise_cfg=cfg)
    batch = gen.sample(rng, n, num_views=4)
    c = batch.confidence[batch.joint_mask]
    qs = ", ".join(f"q{round(q * 100):02d} {np.quantile(c, q):.3f}" for q in (0.05, 0.1, 0.25, 0.5, 0.75, 0.9))
    lines.append("")
    lines.append(f"confidence of observed keypoints (4 views, all joints): {qs}")
    lines.append(f"observed per joint: {np.round(batch.joint_mask.mean(axis=(0, 1)), 3).tolist()}")
    return "\n".join(lines)


def report(real: dict[str, float], sim: dict[str, float]) -> str:
    lines = ["| statistic | real | model |", "|---|---|---|"]
    for name in sorted(set(real) | set(sim)):
        a, b = real.get(name, float("nan")), sim.get(name, float("nan"))
        lines.append(f"| {name} | {a:.4f} | {b:.4f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fit", action="store_true", help="fit the parameters (Nelder-Mead), print the result")
    parser.add_argument("--repeats", type=int, default=20, help="simulated repeats of the 100-frame trial")
    parser.add_argument("--random-rigs", action="store_true", help="also report the model on random training rigs")
    parser.add_argument("--rounds", type=int, default=1, help="rounds over the two fit stages")
    parser.add_argument("--iters", type=int, default=300, help="objective evaluations per fit stage and round")
    args = parser.parse_args(argv)
    setup = Setup(demo_dir())
    cfg = ErrorModelConfig()
    if args.fit:
        cfg = fit(setup, cfg, max(2, args.repeats // 4), args.iters, args.rounds)
        for params, _targets in (ERROR_STAGE, CONF_STAGE):
            values = params_of(cfg, params)
            print("fitted:", ", ".join(f"{name}={v:.4g}" for (name, _lo, _hi), v in zip(params, values, strict=True)))
    real = setup.real_stats(pairs=True)
    sim = setup.simulate(cfg, args.repeats, seed=123, pairs=True)
    print(
        f"frames used: {len(setup.frames)}; person height (model) {np.nanmedian(setup.real_h_model):.0f} px, "
        f"H = {np.nanmedian(person_height_m(setup.X)):.3f} m"
    )
    print(report(real, sim))
    if args.random_rigs:
        print()
        print(random_rig_report(cfg))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
