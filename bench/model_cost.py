"""Cost per ``Lifter.lift`` call of a model file against a baseline model file, in one run.

Both models lift the same persons (2 / 4 / 8 views x 1 / 8 persons per call, the rigs of
``lifter_speed.py``) in interleaved rounds; the table gives each one's median ms per call and
the ratio model / baseline (a model change is held to a cost ratio, e.g. 1.3x). Each value is
the fastest of the rounds (the least disturbed on a shared machine).

    git show HEAD~1:resource/models/rumpl_default.ts > /tmp/old.ts   # and its .onnx beside it
    python bench/model_cost.py --baseline /tmp/old.ts [--model resource/models/rumpl_default.ts]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_block import stamp
from lifter_speed import _persons

from rumpl_ros.model.runtime import Lifter

SHAPES = ((2, 1), (4, 1), (4, 8), (8, 8))


def _fastest_ms(fns: dict[str, Callable[[], object]], calls: int, repeats: int) -> dict[str, float]:
    """Fastest round's ms per call of each function, in interleaved rounds of ``calls`` calls."""
    best = dict.fromkeys(fns, float("inf"))
    for fn in fns.values():
        fn()
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls * 1e3)
    return best


def cost_table(model: Path | None, baseline: Path, threads: int, calls: int, repeats: int) -> list[str]:
    """Markdown lines: median ms per call of both models and their ratio."""
    lifters = {"baseline": Lifter(baseline, threads=threads), "model": Lifter(model, threads=threads)}
    rng = np.random.default_rng(0)
    lines = ["| views x persons | baseline ms | model ms | model / baseline |", "|---|---|---|---|"]
    for v, p in SHAPES:
        persons = _persons(v, p, rng)
        fns = {k: (lambda lf=lf, ps=persons: lf.lift(ps)) for k, lf in lifters.items()}
        ms = _fastest_ms(fns, calls, repeats)
        lines.append(f"| {v} x {p} | {ms['baseline']:.3f} | {ms['model']:.3f} | {ms['model'] / ms['baseline']:.2f}x |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, required=True, help="model file to compare against")
    ap.add_argument("--model", type=Path, default=None, help="model file to time (default: the shipped model)")
    ap.add_argument("--threads", type=int, default=1, help="ONNX Runtime / torch threads (default 1)")
    ap.add_argument("--calls", type=int, default=50, help="calls per round")
    ap.add_argument("--repeats", type=int, default=20, help="interleaved rounds")
    args = ap.parse_args()
    print(stamp(f"python bench/model_cost.py --baseline {args.baseline}"))
    print()
    print("\n".join(cost_table(args.model, args.baseline, args.threads, args.calls, args.repeats)))


if __name__ == "__main__":
    main()
