"""``rumpl convert``: OpenPose JSON folders + a Pose2Sim/anipose calibration -> a bag for ``rumpl eval``.

Each camera's OpenPose JSON folder (BODY_25B by default; BODY_25, COCO-18 and
COCO-17 too, mapped to COCO-17) becomes /<cam>/keypoints (structured keypoint
clouds with every detected person), the calibration becomes /<cam>/camera_info
and /tf_static, and optional TRC files (--trc, one per person, Pose2Sim's Y-up
convention) become /ground_truth/skeletons. Folders pair with the calibration's
cameras in the order given.

    rumpl convert --calibration Calib.toml --openpose-dirs pose/cam01_json,pose/cam02_json,... \\
        --trc pose-3d/trial.trc -o trial.mcap --fps 60
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("convert", help="import OpenPose JSON + calibration (+ TRC) as a bag",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--calibration", required=True, help="Pose2Sim/anipose .toml (or native YAML / OpenCV file)")
    p.add_argument("--openpose-dirs", required=True,
                   help="comma-separated <camera>_json folders, in the calibration's camera order")
    p.add_argument("-o", "--output", required=True, help="output .mcap file (or bag folder)")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate of the recording (default 60)")
    p.add_argument("--skeleton", default="body25b", help="JSON keypoint layout: body25b (default), body25, coco18")
    p.add_argument("--trc", action="append", default=[], help="TRC ground truth, one person per file (repeatable)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.bag.errors import BagError
    from rumpl_ros.bag.openpose import openpose_to_bag
    from rumpl_ros.geometry import CalibrationError, load_cameras

    out = Path(args.output)
    folders = [f.strip() for f in args.openpose_dirs.split(",") if f.strip()]
    try:
        if out.exists() and not args.force:
            raise BagError(f"{out}: exists already (use --force to overwrite)")
        rig = load_cameras(args.calibration)
        rec = openpose_to_bag(rig, folders, out, fps=args.fps, skeleton=args.skeleton, trc=args.trc,
                              overwrite=args.force)
    except (BagError, CalibrationError) as exc:
        print(f"rumpl convert: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
    for name, folder in rec.cameras.items():
        print(f"  {name} <- {folder} ({rec.frames[name]} frames)")
    print(f"  ground truth: {rec.ground_truth_frames} frames" if args.trc else "  no ground truth (--trc)")
    print(f"evaluate with: rumpl eval {out}")
    return 0
