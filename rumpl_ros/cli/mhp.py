"""``rumpl mhp``: rendered-mesh 2D-3D pairs (the paper's MHP) and the error bank fitted from them.

``rumpl mhp generate`` renders posed anny bodies from sampled cameras and runs
MediaPipe on them (needs the optional ``mhp`` extra: ``make venv-mhp``);
``rumpl mhp bank`` fits the error bank the lifter's generator samples from
(numpy only, runs in the main venv). See docs/mhp.md.
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["add_parser", "run_bank", "run_generate"]

DEFAULT_SHARDS_DIR = "runs/mhp/shards"
DEFAULT_BANK = "resource/error_bank/mhp_bank.npz"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "mhp",
        help="rendered-mesh detector pairs (MHP) and the error bank",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    msub = p.add_subparsers(dest="mhp_command", metavar="ACTION")
    g = msub.add_parser(
        "generate",
        help="render posed bodies and detect them with MediaPipe (needs the mhp extra)",
        description="Render posed anny bodies from cameras of the lifter's scene sampler, run MediaPipe "
        "on a person crop and store the 2D-3D pairs as .npz shards. Seeded; resumable (shards "
        "already in OUT are skipped, so rerunning the same command continues).",
    )
    g.add_argument("--out", default=DEFAULT_SHARDS_DIR, help=f"shard folder (default {DEFAULT_SHARDS_DIR})")
    g.add_argument("--shards", type=int, default=30, help="total shards wanted (default 30)")
    g.add_argument("--poses-per-shard", type=int, default=25, help="posed bodies per shard (default 25)")
    g.add_argument("--views-per-pose", type=int, default=4, help="cameras per posed body (default 4)")
    g.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    g.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    g.add_argument("--subjects", nargs="*", default=None, help="CMU subjects (default: the training split)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.set_defaults(func=run_generate)
    b = msub.add_parser(
        "bank",
        help="fit the error bank from shards (main venv is enough)",
        description="Fit the detector error bank (residuals / person height, confidence, swaps; by view "
        "angle and self-occlusion) from MHP shards and print its statistics.",
    )
    b.add_argument("--shards", default=DEFAULT_SHARDS_DIR, help=f"shard folder (default {DEFAULT_SHARDS_DIR})")
    b.add_argument("--out", default=DEFAULT_BANK, help=f"bank file (default {DEFAULT_BANK})")
    b.add_argument("--seed", type=int, default=0, help="seed of the bank's subsampling (default 0)")
    b.add_argument("--max-views", type=int, default=20000, help="views kept in the bank at most (default 20000)")
    b.add_argument("--json", action="store_true", help="also print every statistic of the bank as JSON")
    b.set_defaults(func=run_bank)
    p.set_defaults(func=lambda _args: (p.print_help(), 2)[1])


def run_generate(args: argparse.Namespace) -> int:
    from rumpl_ros.mhp.extra import MhpExtraMissingError, require_mhp_extra

    try:
        require_mhp_extra()
    except MhpExtraMissingError as exc:
        print(f"rumpl mhp generate: {exc}", file=sys.stderr)
        return 2
    from rumpl_ros.mhp.generate import GeneratorConfig, generate

    cfg = GeneratorConfig(
        seed=args.seed,
        poses_per_shard=args.poses_per_shard,
        views_per_pose=args.views_per_pose,
        subjects=tuple(args.subjects) if args.subjects else None,
    )
    totals = generate(cfg, args.out, args.shards, workers=args.workers, progress=not args.no_progress)
    if totals["views"]:
        rate = totals["views"] / max(totals["seconds"], 1e-9)
        print(
            f"rendered {int(totals['views'])} views in {totals['seconds']:.0f} s ({rate:.1f} views/s, "
            f"{args.workers} worker(s)); person in image {int(totals['in_image'])}, detected "
            f"{int(totals['detected'])} ({totals['detected'] / max(totals['in_image'], 1):.1%}); per view "
            f"{1000 * totals['render_s'] / totals['views']:.0f} ms render, "
            f"{1000 * totals['detect_s'] / max(totals['in_image'], 1):.0f} ms MediaPipe"
        )
    print(f"shards in {args.out}")
    return 0


def _row(name: str, bank: dict, hand: dict, key: str, pct: bool = True) -> str:
    def fmt(d: dict) -> str:
        v = d[key]
        return f"{100 * v:.2f} %" if pct else f"{v:.3f}"

    return f"| {name} | {fmt(bank)} | {fmt(hand)} |"


def comparison_table(bank: dict, hand: dict) -> str:
    """Markdown table: bank statistics next to the hand-made model's on the same views."""
    lines = [
        "| statistic (errors: % of person height, vs ground truth) | MHP bank (MediaPipe) "
        "| hand-made model, same views |",
        "|---|---|---|",
        _row("person detected (in-image views)", bank, hand, "detection_rate"),
        _row("in-image keypoints reported", bank, hand, "reported_rate"),
        _row("all keypoints: median", bank, hand, "all_median"),
        _row("all keypoints: p90", bank, hand, "all_p90"),
        _row("all keypoints: > 10 %", bank, hand, "all_gt10"),
        _row("body: median", bank, hand, "body_median"),
        _row("body: p90", bank, hand, "body_p90"),
        _row("body: p99", bank, hand, "body_p99"),
        _row("body: > 10 %", bank, hand, "body_gt10"),
        _row("body occluded: median", bank, hand, "occluded_median"),
        _row("body visible: median", bank, hand, "visible_median"),
        _row("views with a limb pair swapped", bank, hand, "limb_swap_view_rate"),
        _row("views with any pair swapped", bank, hand, "any_swap_view_rate"),
        _row("Spearman(confidence, error), body", bank, hand, "spearman_conf_error", pct=False),
    ]
    for name in ("left_wrist", "left_elbow", "left_hip", "left_knee", "left_ankle", "left_ear", "nose"):
        b, h = 100 * bank["joint_median"][name], 100 * hand["joint_median"][name]
        lines.append(f"| median {name} | {b:.2f} % | {h:.2f} % |")
    q = " / ".join
    lines.append(
        "| body confidence q01 q05 q10 q25 q50 q75 q90 q99 | "
        f"{q(f'{x:.2f}' for x in bank['confidence_quantiles'])} | "
        f"{q(f'{x:.2f}' for x in hand['confidence_quantiles'])} |"
    )
    lines.append(
        "| body median by azimuth (front, front-left, left, ..., front-right) | "
        f"{q(f'{100 * x:.2f}' for x in bank['median_by_azimuth_bin'])} | "
        f"{q(f'{100 * x:.2f}' for x in hand['median_by_azimuth_bin'])} |"
    )
    return "\n".join(lines)


def run_bank(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rumpl_ros.mhp.shards import SHARD_GLOB
    from rumpl_ros.synth.error_bank import fit_error_bank, handmade_statistics, save_error_bank

    paths = sorted(Path(args.shards).glob(SHARD_GLOB))
    if not paths:
        print(f"rumpl mhp bank: no {SHARD_GLOB} in {args.shards} (run `rumpl mhp generate` first)", file=sys.stderr)
        return 2
    bank = fit_error_bank(paths, seed=args.seed, max_views=args.max_views)
    out = save_error_bank(bank, args.out)
    if args.json:
        print(json.dumps(bank.stats, indent=1, sort_keys=True))
    print(comparison_table(bank.stats, handmade_statistics(paths, seed=args.seed)))
    print(f"bank: {out} ({out.stat().st_size / 1e6:.2f} MB, {bank.num_views} views from {len(paths)} shards)")
    return 0
