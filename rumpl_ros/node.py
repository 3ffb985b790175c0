"""The live lifter node (rclpy). Placeholder until issue 5 lands."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="lifter_node",
        description="RUMPL lifter node: per-camera 2D keypoints -> 3D skeletons in the world frame. "
        "ROS arguments follow --ros-args (e.g. --ros-args --params-file config/lifter.yaml).",
    )
    if "--ros-args" in argv:
        argv = argv[: argv.index("--ros-args")]
    parser.parse_args(argv)
    print("lifter_node: not implemented yet", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
