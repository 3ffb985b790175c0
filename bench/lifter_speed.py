#!/usr/bin/env python3
"""Lifter throughput: lifts per second of the shipped model on each backend, against triangulation.

Measures, in one run, at 2 / 4 / 8 views and 1 / 8 persons per call (a "lift" is one
person; with 8 persons per call, one call gives 8 lifts):
  * ``triangulation``: the robust triangulation baseline alone (undistortion, rays,
    triangulation and features, on the C kernels where built): the same-run baseline;
  * ``lifter``: the full ``Lifter.lift`` as the node runs it (``backend="auto"``: ONNX
    Runtime; ``preprocessing="auto"``: the C kernels where built);
  * ``lifter, torchscript``: the same with the network on TorchScript;
  * ``lifter, numpy prep``: the same with the numpy preprocessing (no C kernels).
Ratios are against triangulation measured in the same run (these machines are noisy).
A second table splits the lifter's call into its stages (ms per call, medians of
interleaved rounds): undistortion + world rays (``views_to_arrays``), robust triangulation +
features (``prep.build_inputs``), the network on ONNX Runtime and on TorchScript, the whole
``lift``, and the two preprocessing steps in numpy.

``--write-docs FILE ...`` replaces the ``speed`` block of each file (``docs_block``) with
the tables, the machine and the date.

    python bench/lifter_speed.py [--model resource/models/rumpl_default.ts] [--threads 1] [--seconds 1]
        [--write-docs docs/model.md README.md]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_block import stamp, write_block

from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world
from rumpl_ros.model import preprocessing
from rumpl_ros.model.runtime import Lifter, PersonViews, views_to_arrays

SHAPES = ((2, 1), (2, 8), (4, 1), (4, 8), (8, 1), (8, 8))
#: The issue's targets on one thread, lifts/s: (views, persons) -> rate.
TARGETS = {(4, 1): 1000, (4, 8): 2500}


def _rig(v: int) -> list[Camera]:
    K = np.array([[1000.0, 0, 960], [0, 1000.0, 540], [0, 0, 1]])
    cams = []
    for i in range(v):
        az = 2 * np.pi * i / v
        eye = np.array([5 * np.cos(az), 5 * np.sin(az), 2.5])
        R = look_at_rotation(eye, np.array([0, 0, 1.0]))
        cams.append(Camera(f"c{i}", K, np.array([-0.1, 0.01, 0, 0, 0]), (1920, 1080), R=R, t=-R @ eye))
    return cams


def _persons(v: int, p: int, rng: np.random.Generator) -> list[PersonViews]:
    cams = _rig(v)
    out = []
    for _ in range(p):
        joints = rng.normal(0, 0.3, (17, 3)) + np.array([0, 0, 1.0])
        px = np.stack([project_points_world(c, joints)[0] for c in cams]) + rng.normal(0, 2, (v, 17, 2))
        out.append(PersonViews(cams, px, rng.uniform(0.5, 1.0, (v, 17))))
    return out


def _rates(fns: dict[str, Callable[[], object]], lifts_per_call: int, seconds: float) -> dict[str, float]:
    """Lifts per second of each function, in interleaved rounds (best round: the least disturbed)."""
    best = dict.fromkeys(fns, 0.0)
    for fn in fns.values():
        fn()
    for _ in range(5):
        for name, fn in fns.items():
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds / 5:
                fn()
                n += 1
            best[name] = max(best[name], n * lifts_per_call / (time.perf_counter() - t0))
    return best


def _median_ms(fns: dict[str, Callable[[], object]], calls: int, repeats: int) -> dict[str, float]:
    """Median ms per call of each function, timed in interleaved rounds of ``calls`` calls."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            times[name].append((time.perf_counter() - t0) / calls * 1e3)
    return {k: float(np.median(v)) for k, v in times.items()}


def rate_table(model: Path | None, threads: int, seconds: float) -> list[str]:
    """Markdown lines: lifts/s of each variant and its ratio to triangulation."""
    lifters = {
        "lifter": Lifter(model, threads=threads),
        "lifter, torchscript": Lifter(model, threads=threads, backend="torchscript"),
        "lifter, numpy prep": Lifter(model, threads=threads, preprocessing="numpy"),
    }
    prep = lifters["lifter"].prep
    rng = np.random.default_rng(0)
    names = ["triangulation", *lifters]
    lines = ["| views x persons | " + " | ".join(names) + " | target |", "|---" * (len(names) + 2) + "|"]
    for v, p in SHAPES:
        persons = _persons(v, p, rng)
        fns: dict[str, Callable[[], object]] = {
            "triangulation": lambda persons=persons: prep.build_inputs(*views_to_arrays(persons, prep))
        }
        for name, lifter in lifters.items():
            fns[name] = lambda lifter=lifter, persons=persons: lifter.lift(persons)
        r = _rates(fns, p, seconds)
        cells = [f"{r['triangulation']:.0f}"] + [f"{r[n]:.0f} ({r[n] / r['triangulation']:.2f}x)" for n in lifters]
        target = TARGETS.get((v, p))
        met = "" if target is None else f"{target} ({'met' if r['lifter'] >= target else 'NOT met'})"
        lines.append(f"| {v} x {p} | " + " | ".join(cells) + f" | {met} |")
    lifter = lifters["lifter"]
    lines.insert(0, f"lifts/s, {threads} thread(s), best of 5 interleaved rounds; `lifter`: network on "
                    f"{lifter.backend}, preprocessing {lifter.prep.name}; ratio to triangulation in the same run")
    lines.insert(1, "")
    return lines


def stage_table(model: Path | None, threads: int, seconds: float) -> list[str]:
    """Markdown lines: ms per call of each stage of the lifter's call."""
    onnx, ts = Lifter(model, threads=threads), Lifter(model, threads=threads, backend="torchscript")
    prep, ref = onnx.prep, preprocessing.select("numpy")
    rng = np.random.default_rng(1)
    lines = [f"ms per call (medians of interleaved rounds); preprocessing {prep.name} and numpy", "",
             "| views x persons | rays | triangulation + features | network, onnxruntime | network, torchscript "
             "| lift | rays, numpy | triangulation + features, numpy |", "|---" * 8 + "|"]
    for v, p in SHAPES:
        persons = _persons(v, p, rng)
        arrays = views_to_arrays(persons, prep)
        inp = prep.build_inputs(*arrays)
        fns = {
            "rays": lambda persons=persons: views_to_arrays(persons, prep),
            "inputs": lambda arrays=arrays: prep.build_inputs(*arrays),
            "onnx": lambda inp=inp: onnx.lift_inputs(inp),
            "ts": lambda inp=inp: ts.lift_inputs(inp),
            "lift": lambda persons=persons: onnx.lift(persons),
            "rays_np": lambda persons=persons: views_to_arrays(persons, ref),
            "inputs_np": lambda arrays=arrays: ref.build_inputs(*arrays),
        }
        ms = _median_ms(fns, max(1, int(seconds * 40 / p)), repeats=9)
        lines.append(f"| {v} x {p} | " + " | ".join(f"{ms[k]:.2f}" for k in fns) + " |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="model file to time (default: the shipped model)")
    ap.add_argument("--threads", type=int, default=1, help="ONNX Runtime / torch threads (default 1)")
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement, s")
    ap.add_argument("--no-stages", action="store_true", help="skip the per-stage table")
    ap.add_argument("--write-docs", nargs="+", default=[], metavar="FILE",
                    help="fill the <!-- speed:begin --> ... <!-- speed:end --> block of these files")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = Path(args.model) if args.model else None
    lines = [stamp(f"python bench/lifter_speed.py --seconds {args.seconds:g}"), ""]
    lines += rate_table(model, args.threads, args.seconds)
    if not args.no_stages:
        lines += ["", *stage_table(model, args.threads, args.seconds)]
    print("\n".join(lines))
    if args.write_docs:
        write_block(args.write_docs, "speed", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
