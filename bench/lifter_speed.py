#!/usr/bin/env python3
"""Lifter throughput: lifts per second for the default, small and paper configs and for triangulation.

Measures, in one run, at 2 / 4 / 8 views and 1 / 8 persons per call:
  * ``triangulation``: the robust triangulation baseline alone (undistort + rays + triangulate);
  * ``<preset>``: the full runtime ``Lifter.lift`` (undistort, rays, triangulation,
    recentring, TorchScript network) of that preset.
Ratios are against triangulation measured in the same run (these machines are noisy).
A "lift" is one person; with 8 persons per call, one call gives 8 lifts.

The lifters run on their default backend (``Lifter(backend="auto")``: the C kernel where
it is built, see docs/model.md "Network backends"); ``default (onnxruntime)`` and
``default (torchscript)`` are the default model with its network on ONNX Runtime and on
TorchScript, in the same run; ``default (float32 weights)`` (where the kernel runs the
refiner from binary16 weights) is the same kernel with every weight in float32
(``Lifter(native_half=False)``).

A second table splits the default lifter's call into its stages (ms per call, medians
of interleaved repeats): undistortion + world rays (``views_to_arrays``), robust
triangulation + features (``build_inputs``), the network (``lift_inputs``), and the
whole ``lift``; beside it the same fast network on ONNX Runtime and on TorchScript, the exported TorchScript
module's network time (``Lifter(fast=False)``) and the ``small`` preset's network time,
measured in the same run. ``network 2 thr`` is the default network with 2 torch threads, timed in
rounds alternating with the 1-thread ``network`` rounds (``--threads`` sets the
others); ``collapsed`` where a 2-thread round took over 10x the 1-thread one (OpenMP
workers waiting on a core that another process holds) and the rest were skipped.

    python bench/lifter_speed.py [--model resource/models/rumpl_default.ts] [--threads 1] [--seconds 1]
        [--presets default,small,paper] [--extra NAME=MODEL ...] [--no-stages]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world
from rumpl_ros.model.config import preset
from rumpl_ros.model.export import export_model
from rumpl_ros.model.features import build_inputs
from rumpl_ros.model.network import RumplLifter
from rumpl_ros.model.runtime import Lifter, PersonViews, views_to_arrays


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


def _rate(fn, lifts_per_call: int, seconds: float) -> float:
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n * lifts_per_call / (time.perf_counter() - t0)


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


def _threads_ms(fn: Callable[[], object], calls: int, repeats: int, threads: int) -> tuple[float, float]:
    """Median ms per call of ``fn`` with ``threads`` and with 2 torch threads, in alternating rounds.

    NaN for the 2-thread time where one of its rounds took over 10x the other's (then stops).
    """
    times: dict[int, list[float]] = {threads: [], 2: []}
    collapsed = False
    for _ in range(repeats):
        for n in (threads, 2):
            torch.set_num_threads(n)
            fn()
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            times[n].append((time.perf_counter() - t0) / calls * 1e3)
        torch.set_num_threads(threads)
        if times[2][-1] > 10 * times[threads][-1]:
            collapsed = True
            break
    one = float(np.median(times[threads]))
    return (one, float("nan")) if collapsed else (one, float(np.median(times[2])))


def _stage_table(model: Path, small: Path | None, threads: int, seconds: float, rng: np.random.Generator) -> None:
    """Print the default lifter's per-stage ms per call (see the module docstring)."""
    fast, export = Lifter(model, threads=threads), Lifter(model, threads=threads, fast=False)
    torchscript = Lifter(model, threads=threads, backend="torchscript")
    onnx = Lifter(model, threads=threads, backend="onnxruntime")
    small_lifter = Lifter(small, threads=threads) if small is not None else None
    print(
        f"\ndefault lifter stages, ms per call (medians; network of the export itself in the same run), "
        f"network on: {fast.backend}"
    )
    print(
        "| views | persons | rays | triangulation + features | network | lift | onnxruntime network "
        "| torchscript network | export network | network speed-up | small network | network 2 thr |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for v in (2, 4, 8):
        for p in (1, 8):
            persons = _persons(v, p, rng)
            arrays = views_to_arrays(persons)
            inp = build_inputs(*arrays)
            fns = {
                "rays": lambda persons=persons: views_to_arrays(persons),
                "inputs": lambda arrays=arrays: build_inputs(*arrays),
                "network": lambda inp=inp: fast.lift_inputs(inp),
                "lift": lambda persons=persons: fast.lift(persons),
                "export": lambda inp=inp: export.lift_inputs(inp),
                "torchscript": lambda inp=inp: torchscript.lift_inputs(inp),
                "onnx": lambda inp=inp: onnx.lift_inputs(inp),
            }
            if small_lifter is not None:
                fns["small"] = lambda inp=inp: small_lifter.lift_inputs(inp)
            calls = max(1, int(seconds * 40 / p))
            ms = _median_ms(fns, calls, repeats=9)
            _, two = _threads_ms(lambda inp=inp: fast.lift_inputs(inp), calls, 5, threads)
            small_ms = f"{ms['small']:.2f}" if "small" in ms else "-"
            two_ms = "collapsed" if math.isnan(two) else f"{two:.2f}"
            print(
                f"| {v} | {p} | {ms['rays']:.2f} | {ms['inputs']:.2f} | {ms['network']:.2f} | {ms['lift']:.2f} "
                f"| {ms['onnx']:.2f} | {ms['torchscript']:.2f} | {ms['export']:.2f} "
                f"| {ms['export'] / ms['network']:.2f}x | {small_ms} "
                f"| {two_ms} |"
            )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="TorchScript model to time as 'default' (else a fresh export)")
    ap.add_argument(
        "--threads", type=int, default=1, help="torch threads (2 collapses when another process holds a core)"
    )
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    ap.add_argument("--presets", default="default,small,paper", help="presets to time")
    ap.add_argument("--no-stages", action="store_true", help="skip the per-stage table")
    ap.add_argument(
        "--extra", action="append", default=[], metavar="NAME=MODEL",
        help="also time this TorchScript model as column NAME (repeatable; e.g. trained sizes)",
    )  # fmt: skip
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    tmp = Path(tempfile.mkdtemp())
    lifters = {}
    paths = {}
    for name in args.presets.split(","):
        path = Path(args.model) if (name == "default" and args.model) else tmp / f"{name}.ts"
        if not path.exists():
            export_model(RumplLifter(preset(name)), path)
        lifters[name] = Lifter(path, threads=args.threads)
        paths[name] = path
        if name == "default":
            if lifters[name].backend == "native" and lifters[name]._net.half_refiner:
                lifters["default (float32 weights)"] = Lifter(path, threads=args.threads, native_half=False)
            for backend in ("onnxruntime", "torchscript"):
                lifters[f"default ({backend})"] = Lifter(path, threads=args.threads, backend=backend)
    for item in args.extra:
        name, sep, model = item.partition("=")
        if not sep or not name or not Path(model).is_file():
            ap.error(f"--extra {item!r}: expected NAME=MODEL with an existing model file")
        lifters[name] = Lifter(model, threads=args.threads)
    rows = []
    for v in (2, 4, 8):
        for p in (1, 8):
            persons = _persons(v, p, rng)

            def tri(persons=persons):
                build_inputs(*views_to_arrays(persons))

            base = _rate(tri, p, args.seconds)
            row = {"views": v, "persons": p, "triangulation": base}
            for name, lifter in lifters.items():
                row[name] = _rate(lambda lifter=lifter, persons=persons: lifter.lift(persons), p, args.seconds)
            rows.append(row)
    names = list(lifters)
    print(f"threads={args.threads}; lifts/s (ratio to triangulation in the same run)")
    print("| views | persons | triangulation | " + " | ".join(names) + " |")
    print("|---|---|---|" + "---|" * len(names))
    for r in rows:
        cells = " | ".join(f"{r[n]:.0f} ({r[n] / r['triangulation']:.2f}x)" for n in names)
        print(f"| {r['views']} | {r['persons']} | {r['triangulation']:.0f} | {cells} |")
    if not args.no_stages and "default" in paths:
        _stage_table(paths["default"], paths.get("small"), args.threads, args.seconds, rng)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
