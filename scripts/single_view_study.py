"""People one camera sees: coverage, id continuity and error of single-view persons on synthetic 2-camera bags.

Writes ``rumpl make-bag`` bags (CMU test subjects, 2 cameras, 300 frames at 30 fps) of three scenarios
and replays each with ``rumpl eval --multi-person on`` (association, tracking, id-switch scores) with the
single-view lift on and off:

* ``leave``: one person; camera 1 loses it for 2 s (``--out-of-view cam1:90-149``);
* ``walk``: two people walking crossing paths; person 0 leaves camera 1 (frames 90-149), person 1
  leaves camera 0 (frames 180-239);
* ``solo``: one person that camera 1 never sees (``--out-of-view cam1:0-299``): no multi-view track.

    python scripts/single_view_study.py --seeds 0 1 2 --out runs/single_view [--model other.ts]

Prints a Markdown table per scenario and the single-view error by distance to the camera, and writes
``results.json`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

SCENARIOS: dict[str, list[str]] = {
    "leave": ["--people", "1", "--out-of-view", "cam1:90-149"],
    "walk": ["--people", "2", "--out-of-view", "cam1:90-149@0", "--out-of-view", "cam0:180-239@1"],
    "solo": ["--people", "1", "--out-of-view", "cam1:0-299"],
}


def _run(bag: Path, out: Path, lifter: Any, single_view: str) -> dict[str, Any]:
    from rumpl_ros.cli.eval_bag import evaluate_bag

    return evaluate_bag(bag, lifter, out_dir=out, plots=False, multi_person="on", single_view=single_view)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    p.add_argument("--out", default="runs/single_view")
    p.add_argument("--model", default=None, help="model file (.ts) to lift with (default: the shipped model)")
    args = p.parse_args()

    from rumpl_ros.cli.main import main as rumpl
    from rumpl_ros.model.runtime import Lifter

    lifter = Lifter(args.model, threads=1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    for name in args.scenarios:
        for seed in args.seeds:
            bag = out / f"{name}_s{seed}.mcap"
            if not bag.exists():
                assert rumpl(["make-bag", "-o", str(bag), "--cameras", "2", "--frames", "300", "--seed", str(seed),
                              *SCENARIOS[name]]) == 0
            for mode in ("on", "off"):
                s = _run(bag, out / f"{name}_s{seed}_{mode}", lifter, mode)
                mp, bv = s["multi_person"]["lifter"], s["by_views"]
                results[f"{name}/{seed}/{mode}"] = {
                    "coverage_all": bv["coverage"]["all_true_joints"],
                    "coverage_detected": bv["coverage"]["true_joints_detected"],
                    "true_joints": bv["coverage"]["true_joints"],
                    "id_switches": mp["id_switches"], "tracked_person_frames": mp["tracked_person_frames"],
                    "births": s["counters"].get("tracks_born", 0),
                    "by_person_views": bv["by_person_views"], "by_joint_views": bv["by_joint_views"],
                    "single_view": bv["single_view"], "by_true_joint_views": bv["by_true_joint_views"],
                }
                print(name, seed, mode, json.dumps({k: v for k, v in results[f"{name}/{seed}/{mode}"].items()
                                                   if k in ("coverage_all", "coverage_detected", "id_switches",
                                                            "births")}), flush=True)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    print(summarize(results, args.scenarios, args.seeds))


def summarize(results: dict[str, Any], scenarios: list[str], seeds: list[int]) -> str:
    """Markdown tables of ``results`` (the keys ``scenario/seed/mode``)."""
    import numpy as np

    def f(v: Any, d: int = 1) -> str:
        return "-" if v is None or not np.isfinite(float(v)) else f"{float(v):.{d}f}"

    lines = ["| scenario | single view | coverage, all true joints % | of detected joints % | id switches "
             "| tracks born | single-view person-frames | their MPJPE mm | two-view MPJPE mm |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    bins: dict[tuple[str, str], list[tuple[int, float]]] = {}
    for name in scenarios:
        for mode in ("off", "on"):
            rows = [results[f"{name}/{s}/{mode}"] for s in seeds if f"{name}/{s}/{mode}" in results]
            if not rows:
                continue
            tj = sum(r["true_joints"] for r in rows)
            cov = sum(r["coverage_all"] * r["true_joints"] for r in rows) / tj

            def pooled(key: str, rows: list = rows) -> tuple[int, float]:
                got = [r["by_person_views"][key] for r in rows if key in r["by_person_views"]]
                n = sum(g["person_frames"] for g in got)
                return n, (sum(g["mpjpe_mm"] * g["person_frames"] for g in got) / n if n else float("nan"))

            det = np.mean([r["coverage_detected"] for r in rows])
            n1, e1 = pooled("1")
            _n2, e2 = pooled("2")
            lines.append(f"| {name} | {mode} | {f(cov)} | {f(det)} | {sum(r['id_switches'] for r in rows)} | "
                         f"{sum(r['births'] for r in rows)} | {n1} | {f(e1)} | {f(e2)} |")
            if mode == "on":
                for r in rows:
                    for kind in ("with_track", "without_track"):
                        for b, v in r["single_view"][kind]["by_distance"].items():
                            bins.setdefault((kind, b), []).append((v["person_frames"], v["mpjpe_mm"]))
    lines += ["", "| single-view persons | distance to the camera | person-frames | MPJPE mm |",
              "| --- | --- | --- | --- |"]
    for (kind, b), vals in sorted(bins.items()):
        n = sum(v[0] for v in vals)
        lines.append(f"| {kind.replace('_', ' ')} | {b} | {n} | {f(sum(v[0] * v[1] for v in vals) / n)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
