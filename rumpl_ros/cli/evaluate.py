"""``rumpl eval-model``: score a lifter against robust triangulation.

Synthetic: the held-out *test* subjects (never used in training or model
selection), seeded rigs, 1-5 views, on exactly the same 2D inputs.
Real (``--real``): the Pose2Sim demo recording; each 2-camera subset's lift and
triangulation against the 4-camera triangulation as the reference.

With a model that predicts each joint's covariance (an uncertainty head), the
synthetic results add, per view count, its calibration: the share of the
lifter's joints whose error lies inside the predicted 1-sigma and 2-sigma
ellipsoids against the Gaussian 19.9 % and 73.9 %, per principal axis against
68.3 % and 95.4 % (``calibration`` in results.json, a table in results.md, the
reliability plot calibration.png; docs/model.md, Uncertainty).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval-model", help="evaluate a lifter on synthetic test subjects / real data",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=None, help="TorchScript lifter (default: the shipped model)")
    p.add_argument("--views", default="1,2,3,4,5", help="comma-separated view counts")
    p.add_argument("--samples", type=int, default=2000, help="samples per view count")
    p.add_argument("--seed", type=int, default=0, help="seed of rigs and 2D errors")
    p.add_argument("--noise-model", choices=("handmade", "bank"), default="handmade",
                   help="2D error model of the synthetic test data: the hand-made model or the shipped MHP "
                        "error bank (docs/mhp.md)")
    p.add_argument("--view-shift", type=float, default=None,
                   help="with --noise-model bank: per-view common shift, fraction of person height "
                        "(0.0109 = the hand-made model's calibrated value; default: the sampler's, 0)")
    p.add_argument("--real", action="store_true",
                   help="also evaluate on the Pose2Sim demo recordings (the single-participant trial, and each "
                        "participant of the two-participant trial as a second check)")
    p.add_argument("--out", default="runs/eval", help="folder for the table, JSON and plots")
    p.add_argument("--json", action="store_true", help="print the JSON summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from rumpl_ros.evaluation.synthetic import (
        evaluate_synthetic,
        format_calibration_table,
        format_table,
        plot_calibration,
        plot_results,
    )
    from rumpl_ros.model.runtime import Lifter
    from rumpl_ros.synth import motion

    noise_cfg = _noise_model(args)  # option errors before the slow loading
    lifter = Lifter(args.model, threads=2)
    motions = motion.load_cmu_corpus(None, target_fps=30, cache_dir=".cache/motion")
    test_subjects = set(motion.split_subjects().test)
    poses = np.concatenate([m.joints_world_m for m in motions if m.subject in test_subjects])
    views = [int(v) for v in args.views.split(",")]
    results = evaluate_synthetic(lifter, poses, views=views, samples=args.samples, seed=args.seed,
                                 noise_cfg=noise_cfg)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = format_table(results)
    calibration = format_calibration_table(results)
    if calibration:
        table += ("\n\nCalibration of the predicted per-joint covariance (% of the lifter's joints inside the "
                  "predicted region; docs/model.md, Uncertainty):\n\n" + calibration)
    summary: dict = {"model": str(lifter.path), "noise_model": args.noise_model, "view_shift": args.view_shift,
                     "synthetic": results}
    if args.real:
        from rumpl_ros.evaluation.real import evaluate_pose2sim, evaluate_pose2sim_extra, format_real_table

        real = evaluate_pose2sim(lifter)
        summary["real"] = real
        table += "\n\nPose2Sim demo (2-camera subsets vs 4-camera triangulation, mm):\n\n" + format_real_table(real)
        extra = evaluate_pose2sim_extra(lifter)
        summary["real_extra"] = extra
        for name, result in extra.items():
            table += f"\n\nPose2Sim demo, {name} (second check):\n\n" + format_real_table(result)
    (out / "results.md").write_text(table + "\n", encoding="utf-8")
    (out / "results.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    plot_results(results, str(out / "mpjpe_vs_views.png"))
    written = [out / "results.md", out / "results.json", out / "mpjpe_vs_views.png"]
    if plot_calibration(results, str(out / "calibration.png")):
        written.append(out / "calibration.png")
    print(json.dumps(summary, indent=1) if args.json else table)
    print(f"\nwritten: {', '.join(map(str, written))}")
    return 0


def _noise_model(args: argparse.Namespace) -> Any:
    """The synthetic test data's 2D error model (``None``: the hand-made default)."""
    if args.noise_model == "handmade":
        if args.view_shift is not None:
            raise SystemExit("rumpl eval-model: --view-shift needs --noise-model bank")
        return None
    from rumpl_ros.synth.error_bank import BankErrorModel, BankSamplerConfig, default_bank_path

    options = BankSamplerConfig() if args.view_shift is None else BankSamplerConfig(view_shift=args.view_shift)
    return BankErrorModel(default_bank_path(), options)
