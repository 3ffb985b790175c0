"""``rumpl export``: checkpoint -> TorchScript (+ model card)."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a checkpoint to TorchScript", description=__doc__)
    p.add_argument("checkpoint", help="training checkpoint (best.pt or last.pt)")
    p.add_argument("-o", "--output", default="resource/models/rumpl_default.ts", help="TorchScript file to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.model.export import export_checkpoint

    out = export_checkpoint(args.checkpoint, args.output, card=_provenance())
    print(f"wrote {out} and {out}.md")
    return 0


def _provenance() -> dict:
    return {
        "data": "CMU Graphics Lab Motion Capture Database subset (10 subjects, see docs/motion-data.md): "
        "COCO-17 3D poses seen through random synthetic cameras with a calibrated 2D detector error model.",
        "licences": "CMU mocap: free for research and commercial use, redistribution allowed (not resale). "
        "The data used in this project was obtained from mocap.cs.cmu.edu. The database was created with "
        "funding from NSF EIA-0196217. Model weights: Apache-2.0.",
    }
