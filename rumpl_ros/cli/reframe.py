"""``rumpl reframe``: the same recording expressed in another world frame.

Rewrites only the extrinsics (/tf_static, and /tf when present: every
transform from the world frame) and the ground truth (/ground_truth/skeletons,
each point p -> R p + t); keypoints, camera_info and every other message are
copied byte for byte, with their topics, order and log times. The new world W'
is given by a rigid transform [R | t] with p_W' = R p_W + t:

  zup      identity (the bag's own world; z up in bags from make-bag)
  yup      y up: new (x, y, z) = old (x, z, -y)
  camera0  the optical frame of the first camera by name (as OpenCV stereo / anipose)
  tilted   25 degrees about the axis (1, 2, 2) / 3, offset (1.5, -0.7, 0.4) m

or --matrix=r11,r12,r13,r21,r22,r23,r31,r32,r33,tx,ty,tz (row-major R, t in
metres; --inverse applies the inverse, undoing an earlier reframe). The world
frame keeps its id. A bag calibrated from a file only (no /tf_static) is refused.

    rumpl reframe scene.mcap scene_yup.mcap --frame yup
    rumpl eval scene_yup.mcap --no-model     # same triangulation MPJPE as scene.mcap
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "parse_matrix", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    from rumpl_ros.bag.reframe import NAMED_FRAMES

    p = sub.add_parser("reframe", help="rewrite a bag's extrinsics and ground truth into another world frame",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="bag folder or .mcap file with /tf_static extrinsics")
    p.add_argument("output", help="output .mcap file (or a bag folder name without .mcap)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--frame", choices=tuple(NAMED_FRAMES), help="a named world frame (see above)")
    which.add_argument("--matrix", metavar="R11,...,R33,TX,TY,TZ",
                       help="12 comma-separated numbers: row-major rotation, then translation (metres); "
                            "write --matrix=-1,... when the first one is negative")
    p.add_argument("--inverse", action="store_true", help="apply the inverse transform (undo an earlier reframe)")
    p.add_argument("--world-frame", default=None,
                   help="world frame id (default: the ground truth's frame, else the root of /tf_static)")
    p.add_argument("--ground-truth-topic", default="/ground_truth/skeletons", help="ground-truth skeleton topic")
    p.add_argument("--force", action="store_true", help="overwrite existing output")
    p.set_defaults(func=run)


def parse_matrix(text: str) -> np.ndarray:
    """``"r11,...,r33,tx,ty,tz"`` -> (4, 4) ``new_from_old``.

    Raises:
        ValueError: not 12 numbers, or not a rigid transform.
    """
    from rumpl_ros.bag.reframe import as_transform

    parts = [p for p in text.replace(";", ",").split(",") if p.strip()]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"--matrix {text!r}: expected 12 comma-separated numbers (R row-major, then t)") from None
    if len(values) != 12:
        raise ValueError(f"--matrix: expected 12 numbers (9 of R row-major, 3 of t), got {len(values)}")
    return as_transform((np.reshape(values[:9], (3, 3)), values[9:]))


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.bag.errors import BagError
    from rumpl_ros.bag.reframe import find_world_frame, invert_transform, named_transform, reframe_bag
    from rumpl_ros.bag.replay import bag_cameras
    from rumpl_ros.geometry import CalibrationError

    out = Path(args.output)
    try:
        if out.exists() and not args.force:
            raise BagError(f"{out}: exists already (use --force to overwrite)")
        if args.matrix is not None:
            T = parse_matrix(args.matrix)
        else:
            cameras = None
            if args.frame == "camera0":  # its pose in the bag's world, whatever that frame is called
                world = find_world_frame(args.input, world_frame=args.world_frame,
                                         ground_truth_topic=args.ground_truth_topic)
                cameras = bag_cameras(args.input, world_frame=world)
            T = named_transform(args.frame, cameras)
        if args.inverse:
            T = invert_transform(T)
        stats = reframe_bag(args.input, out, T, world_frame=args.world_frame,
                            ground_truth_topic=args.ground_truth_topic, overwrite=args.force)
    except (BagError, CalibrationError, ValueError, OSError) as exc:
        print(f"rumpl reframe: error: {exc}", file=sys.stderr)
        return 2
    print(stats.summary())
    return 0
