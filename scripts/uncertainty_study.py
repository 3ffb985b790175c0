"""Measure fitted uncertainty heads on validation subjects: accuracy of the fusion and calibration.

For each checkpoint (``rumpl train-uncertainty`` output) and view count, on seeded
validation persons (validation subjects, never test subjects): KP* error of the
triangulation, of the learned estimate before fusion and of the fused output, on the
triangulated joints; error of the joints one view sees; and the fraction of joints whose
error lies inside the predicted 1-sigma and 2-sigma ellipsoids (3D Gaussian: 19.9 % and
73.9 %) for the fused output, the learned estimate and the triangulated start.

    python scripts/uncertainty_study.py runs/unc/learned/best.pt runs/unc/geometry/best.pt --samples 2000
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from rumpl_ros.model.features import POSITION_SCALE_M
from rumpl_ros.model.network import NETWORK_TO_COVARIANCE_UNITS
from rumpl_ros.skeleton import KPSTAR_INDICES
from rumpl_ros.training.export import load_checkpoint_model
from rumpl_ros.training.prior import _train_config
from rumpl_ros.training.train import _make_data, batch_to_inputs, to_tensors

GAUSS_3D = (0.1987, 0.7385)


def _mahalanobis(residual: torch.Tensor, information: torch.Tensor) -> torch.Tensor:
    return torch.sqrt((residual.unsqueeze(-2) @ information @ residual.unsqueeze(-1)).squeeze(-1).squeeze(-1))


def _inside(m: torch.Tensor, mask: torch.Tensor) -> list[float]:
    sel = m[mask.bool()]
    return [float((sel <= k).float().mean() * 100) for k in (1.0, 2.0)]


def study(model, batch) -> dict[str, float]:
    inp = batch_to_inputs(batch)
    t = to_tensors(inp)
    head = model.uncertainty
    with torch.no_grad():
        learned, tokens = model.estimate(*t)
        hin = head.inputs(tokens, *t[:3], t[3], learned, t[4])
        log_sig = head.log_sigmas(hin.features)
        fused_x, fused, fused_information = head.fuse(hin, log_sig)
        info_t, info_n = head.information(hin, log_sig)
        g2 = torch.exp(2 * log_sig[..., 3])[..., None, None]
    target = torch.from_numpy(((batch.joints_world - inp.centre_world[:, None]) / POSITION_SCALE_M).astype(np.float32))
    obs = torch.from_numpy(inp.observed)
    tri = hin.triangulated.bool() & obs
    single = obs & ~tri
    kp = torch.zeros_like(obs)
    kp[:, list(KPSTAR_INDICES)] = True
    to_mm = POSITION_SCALE_M * 1000

    def err(x: torch.Tensor, mask: torch.Tensor) -> float:
        e = torch.linalg.vector_norm(x - target, dim=-1)[mask]
        return float(e.mean() * to_mm) if e.numel() else float("nan")

    to_cm = NETWORK_TO_COVARIANCE_UNITS
    m_f = _mahalanobis((fused_x - target) * to_cm, fused_information / g2)
    m_n = _mahalanobis((learned - target) * to_cm, info_n)
    eye = torch.eye(3)
    m_t = _mahalanobis((hin.start - target) * to_cm, info_t + (~tri).float()[..., None, None] * eye)
    sigma_mm = torch.sqrt(torch.linalg.eigvalsh(fused * g2)[..., -1]) * 10
    return {
        "tri_kp_mm": err(hin.start, tri & kp), "learned_kp_mm": err(learned, tri & kp),
        "fused_kp_mm": err(fused_x, tri & kp), "single_view_mm": err(fused_x, single),
        "fused_in_1s": _inside(m_f, obs)[0], "fused_in_2s": _inside(m_f, obs)[1],
        "fused_tri_in_1s": _inside(m_f, tri)[0], "fused_tri_in_2s": _inside(m_f, tri)[1],
        "learned_in_1s": _inside(m_n, obs)[0], "learned_in_2s": _inside(m_n, obs)[1],
        "tri_in_1s": _inside(m_t, tri)[0], "tri_in_2s": _inside(m_t, tri)[1],
        "median_sigma_mm": float(sigma_mm[obs].median()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--views", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)
    results = {}
    for path in args.checkpoints:
        model, ckpt = load_checkpoint_model(path)
        model.eval()
        _, val_gen, _, _ = _make_data(_train_config(ckpt, None))
        results[path] = {}
        for v in args.views:
            batch = val_gen.sample(np.random.default_rng(20_000 + v), args.samples, num_views=v)
            r = study(model, batch)
            results[path][v] = r
            print(f"{path} v{v}: " + ", ".join(f"{k} {x:.1f}" for k, x in r.items()), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
