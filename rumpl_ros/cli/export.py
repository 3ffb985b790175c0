"""``rumpl export``: a training checkpoint (or a model file) -> model file: TorchScript ``.ts``, ONNX ``.onnx``, card.

From a checkpoint (``.pt``) it writes ``OUTPUT`` (TorchScript with the metadata inside),
``OUTPUT`` with ``.onnx`` (the same network for ONNX Runtime, checked against the
TorchScript file) and ``OUTPUT.md`` (the model card). From a model file (``.ts``) it writes
the same files again with the current network code and the same weights and metadata
(``--evaluation`` / ``--notes`` replace those sections).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a checkpoint to a model file (.ts + .onnx + card)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", help="training checkpoint (best.pt or last.pt), or a model file (.ts) to re-export")
    p.add_argument("-o", "--output", default="resource/models/rumpl_default.ts", help="TorchScript file to write")
    p.add_argument("--evaluation", default=None,
                   help="results.json of `rumpl eval-model` to embed in the metadata and the model card")
    p.add_argument("--notes", default=None, help="a text/markdown file of notes to add to the model card")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.training.export import export_checkpoint, reexport_model_file

    card = {} if args.checkpoint.endswith(".ts") else _provenance()
    if args.evaluation:
        from rumpl_ros.evaluation.synthetic import format_calibration_table, format_table

        results = json.loads(Path(args.evaluation).read_text(encoding="utf-8"))
        synthetic = {int(k): v for k, v in results["synthetic"].items()}
        text = "Held-out synthetic test subjects (MPJPE etc. in mm):\n\n" + format_table(synthetic)
        calibration = format_calibration_table(synthetic)
        if calibration:
            text += ("\n\nCalibration of the predicted per-joint covariance on the same data (% of the lifter's "
                     "joints inside the predicted region):\n\n" + calibration)
        if "real" in results:
            from rumpl_ros.evaluation.real import format_real_table

            text += ("\n\nPose2Sim demo, 2-camera subsets against the 4-camera robust triangulation (mm), on the "
                     "joints both methods return:\n\n" + format_real_table(results["real"]))
            for name, result in results.get("real_extra", {}).items():
                text += f"\n\nThe same, {name} (a second check, never used to choose the model):\n\n"
                text += format_real_table(result)
        card["evaluation"] = text
    if args.notes:
        card["notes"] = Path(args.notes).read_text(encoding="utf-8")
    if args.checkpoint.endswith(".ts"):
        out = reexport_model_file(args.checkpoint, args.output, card)
    else:
        out = export_checkpoint(args.checkpoint, args.output, card=card)
    graph = out.with_suffix(".onnx")
    print(f"wrote {out}, {out}.md" + (f" and {graph}" if graph.is_file() else " (no ONNX graph: onnx is missing)"))
    return 0


def _provenance() -> dict:
    return {
        "data": "CMU Graphics Lab Motion Capture Database subset (10 subjects, see docs/motion-data.md): "
        "COCO-17 3D poses seen through random synthetic cameras with a calibrated 2D detector error model.",
        "licences": "CMU mocap: free for research and commercial use, redistribution allowed (not resale). "
        "The data used in this project was obtained from mocap.cs.cmu.edu. The database was created with "
        "funding from NSF EIA-0196217. Model weights: Apache-2.0.",
    }
