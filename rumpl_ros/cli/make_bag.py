"""``rumpl make-bag``: a synthetic multi-camera recording as a rosbag2 MCAP bag.

A contiguous clip of CMU motion (default: the held-out test subjects), a fixed
seeded rig with mild lens distortion, per-camera stamp jitter of a few ms, the
calibrated 2D detector error model, optional camera drop-outs. The bag holds
/tf_static, /<cam>/camera_info, the 2D keypoints in the chosen format and the
ground truth on /ground_truth/skeletons (see docs/bags.md); the rig is also
written as a native calibration YAML beside it (for lifter_node's
calibration_file). Same arguments, same bag.

    rumpl make-bag -o scene.mcap --frames 300 --cameras 4 --dropout cam2:100-150
    rumpl make-bag -o crowd.mcap --frames 300 --cameras 4 --people 4
    rumpl make-bag -o leave.mcap --cameras 2 --out-of-view cam1:90-149   # 2 s seen by cam0 only
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("make-bag", help="write a synthetic multi-camera bag with ground truth",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", required=True, help="output .mcap file (or a bag folder name without .mcap)")
    p.add_argument("--frames", type=int, default=300, help="number of frames (default 300)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30; at most 120)")
    p.add_argument("--cameras", type=int, default=4, help="number of cameras cam0..camN-1 (default 4)")
    p.add_argument("--format", default="keypoints_cloud", choices=("keypoints_cloud", "yolo", "hri_skeleton2d"),
                   help="2D keypoint message type (default keypoints_cloud)")
    p.add_argument("--seed", type=int, default=0, help="seed of clip, rig, stamps and 2D errors (default 0)")
    p.add_argument("--motion", default="cmu", choices=("cmu", "builtin"),
                   help="cmu: a clip of the CMU mocap data (default); builtin: a procedural motion, no data needed")
    p.add_argument("--subjects", default="test",
                   help="CMU subjects: test, val, train, all, or ids like 02,49 (default test)")
    p.add_argument("--trial", default="", help="a specific trial, e.g. 02_05 (default: drawn from the subjects)")
    p.add_argument("--people", type=int, default=1,
                   help="persons in the scene, 1..6 (default 1); 2..6 walk crossing paths and occlude each other")
    p.add_argument("--dropout", action="append", default=[], metavar="CAM:FIRST-LAST",
                   help="camera publishes no keypoints in these frames, e.g. cam2:100-150 (repeatable)")
    p.add_argument("--out-of-view", action="append", default=[], metavar="CAM:FIRST-LAST[@PERSON]",
                   help="the person (or person PERSON of --people) walks out of this camera's view in these frames "
                        "and back, crossing the image edge joint by joint; the camera keeps publishing "
                        "(repeatable), e.g. cam1:90-149")
    p.add_argument("--jitter-ms", type=float, default=3.0, help="largest stamp offset of a camera (default 3 ms)")
    p.add_argument("--no-distortion", action="store_true", help="pinhole cameras without lens distortion")
    p.add_argument("--no-calibration", action="store_true", help="do not write <output>.cameras.yaml")
    p.add_argument("--force", action="store_true", help="overwrite existing output")
    p.set_defaults(func=run)


def _subjects(text: str) -> tuple[str, ...]:
    from rumpl_ros.synth.motion import split_subjects

    split = split_subjects()
    named = {"test": split.test, "val": split.val, "train": split.train,
             "all": split.train + split.val + split.test}
    if text in named:
        return tuple(named[text])
    ids = tuple(s.strip() for s in text.split(",") if s.strip())
    if not ids or not all(s.isdigit() for s in ids):
        raise ValueError(f"--subjects {text!r}: expected test, val, train, all or comma-separated subject ids")
    return ids


def calibration_path(output: Path) -> Path:
    """``scene.mcap`` -> ``scene.cameras.yaml`` beside it."""
    return output.with_name(f"{output.name.removesuffix('.mcap')}.cameras.yaml")


def run(args: argparse.Namespace) -> int:
    from rumpl_ros.bag.errors import BagError
    from rumpl_ros.bag.synthetic import (
        SyntheticBagConfig,
        parse_dropout,
        parse_out_of_view,
        synthesize_scene,
        write_scene_bag,
    )
    from rumpl_ros.geometry import save_cameras_yaml
    from rumpl_ros.synth.kinematics import MotionFormatError

    out = Path(args.output)
    try:
        cfg = SyntheticBagConfig(
            frames=args.frames, fps=args.fps, cameras=args.cameras, seed=args.seed, motion=args.motion,
            subjects=_subjects(args.subjects),
            trial=args.trial, dropouts=tuple(parse_dropout(d) for d in args.dropout),
            stamp_jitter_ms=args.jitter_ms, distortion=not args.no_distortion, people=args.people,
            out_of_view=tuple(parse_out_of_view(o) for o in args.out_of_view))
        if out.exists() and not args.force:
            raise BagError(f"{out}: exists already (use --force to overwrite)")
        scene = synthesize_scene(cfg)
        counts = write_scene_bag(scene, out, args.format, overwrite=args.force)
        calib = None if args.no_calibration else calibration_path(out)
        if calib is not None:  # (written before anything is printed: a closed stdout must not cost the file)
            save_cameras_yaml(scene.cameras, calib, world_frame=cfg.world_frame)
    except (BagError, ValueError, MotionFormatError, OSError) as exc:
        print(f"rumpl make-bag: error: {exc}", file=sys.stderr)
        return 2
    source = f"CMU {scene.clip}" if cfg.motion == "cmu" else scene.clip
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB): {cfg.frames} frames at {cfg.fps:g} fps of {source}, "
          f"{cfg.cameras} cameras, {args.format} keypoints, seed {cfg.seed}"
          + (f", {cfg.people} people" if cfg.people > 1 else ""))
    for cam in scene.cameras:
        w, h = cam.image_size
        print(f"  {cam.name}: {w}x{h}, f = {cam.K[0, 0]:.0f} px, {cam.centre_world.round(2).tolist()} m")
    for topic, n in counts.items():
        print(f"  {topic}: {n} messages")
    if calib is not None:
        print(f"rig calibration: {calib}")
    return 0
