#!/usr/bin/env python3
"""How far the estimated world up is from the true one, against the number of frames seen.

Synthetic recordings of the held-out CMU test subjects (``rumpl make-bag``'s generator: random
rigs, the calibrated 2D detector error model) go through ``LiftingPipeline`` with ``world_up``
estimated (``auto``); after each frame the estimate's angle to the true up (+z of the
generator's world) is recorded. Prints, per camera count, the median and 90th percentile of
the error over the recordings at a few frame counts, and the rig's image-up estimate (what is
used before ``min_samples`` torso directions), and writes a PNG.

    python scripts/world_up_accuracy.py [--recordings 12] [--frames 300] [--cameras 2,3,4]
        [--out runs/world_up] [--write-docs docs/geometry.md]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

CHECKPOINTS = (1, 30, 60, 90, 150, 300)


def _errors_deg(lifter, cameras: int, frames: int, seed: int) -> tuple[np.ndarray, float]:
    """Per frame the angle (degrees) of the estimate to +z, and the rig estimate's angle."""
    from rumpl_ros.bag.synthetic import SyntheticBagConfig, synthesize_scene
    from rumpl_ros.geometry.world_up import rig_image_up
    from rumpl_ros.pipeline.lifting import LiftingPipeline, PipelineConfig
    from rumpl_ros.types import Detections2D

    scene = synthesize_scene(SyntheticBagConfig(frames=frames, cameras=cameras, seed=seed))
    pipe = LiftingPipeline(lifter, {c.name: c for c in scene.cameras}, PipelineConfig())
    z = np.array([0.0, 0.0, 1.0])
    out = []
    for f in range(frames):
        views = {c.name: Detections2D(int(scene.frame_stamps_ns[f]), c.frame_id, scene.pixels[f, v][None],
                                      scene.confidence[f, v][None]) for v, c in enumerate(scene.cameras)}
        pipe.process(int(scene.frame_stamps_ns[f]), views)
        out.append(math.degrees(math.acos(float(np.clip(pipe.world_up.up @ z, -1, 1)))))
    rig = rig_image_up(scene.cameras)
    return np.asarray(out), math.degrees(math.acos(float(np.clip(rig @ z, -1, 1))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recordings", type=int, default=12, help="synthetic recordings per camera count (seeds 0..)")
    ap.add_argument("--frames", type=int, default=300, help="frames per recording (30 Hz)")
    ap.add_argument("--cameras", default="2,3,4", help="comma-separated camera counts")
    ap.add_argument("--out", default="runs/world_up", help="folder for the PNG")
    ap.add_argument("--write-docs", nargs="+", default=[], metavar="FILE",
                    help="fill the <!-- world_up:begin --> ... <!-- world_up:end --> block of these files")
    args = ap.parse_args()
    from tqdm import tqdm

    from rumpl_ros.model.runtime import Lifter

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from docs_block import Report, stamp, write_block

    report = Report()
    report(stamp("python scripts/world_up_accuracy.py " + " ".join(sys.argv[1:])))
    report()

    lifter = Lifter()
    counts = [int(c) for c in args.cameras.split(",")]
    marks = [c for c in CHECKPOINTS if c <= args.frames]
    curves: dict[int, np.ndarray] = {}
    report("| cameras | rig image-up: median / p90 deg | " + " | ".join(f"after {m} frames" for m in marks) + " |")
    report("|---|---|" + "---|" * len(marks))
    for v in counts:
        runs, rigs = [], []
        for seed in tqdm(range(args.recordings), desc=f"{v} cameras", leave=False):
            err, rig = _errors_deg(lifter, v, args.frames, seed)
            runs.append(err)
            rigs.append(rig)
        curves[v] = np.asarray(runs)
        cells = [f"{np.median(curves[v][:, m - 1]):.1f} / {np.percentile(curves[v][:, m - 1], 90):.1f}" for m in marks]
        report(f"| {v} | {np.median(rigs):.1f} / {np.percentile(rigs, 90):.1f} | " + " | ".join(cells) + " |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for v, c in curves.items():
        x = np.arange(1, c.shape[1] + 1)
        ax.plot(x, np.median(c, axis=0), label=f"{v} cameras, median")
        ax.fill_between(x, np.percentile(c, 10, axis=0), np.percentile(c, 90, axis=0), alpha=0.2)
    ax.set_xlabel("frames seen (30 Hz, one person)")
    ax.set_ylabel("error of the up estimate, degrees")
    ax.set_title("world_up: auto (rig image-up until 60 torso directions, then the people)")
    ax.legend()
    ax.grid(alpha=0.3)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out / "world_up_error.png", dpi=110)
    print(f"\nwrote {out / 'world_up_error.png'}")
    if args.write_docs:
        write_block(args.write_docs, "world_up", report.lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
