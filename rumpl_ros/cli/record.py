"""``rumpl record``: record live topics into an MCAP bag (rclpy raw subscriptions, rosbags writer).

The serialized messages are stored as received (log time = receive time),
with each type's definition from the rosbags typestore (ROS 2 Jazzy types plus
yolo_msgs and hri_msgs). Topics that appear later are picked up. Stops on
Ctrl-C or after --duration seconds.

    rumpl record -o lifted.mcap /lifter_node/skeletons /lifter_node/markers --duration 30
"""

from __future__ import annotations

import argparse
import sys
import time

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record live topics into an MCAP bag",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", required=True, help="output .mcap file (or bag folder)")
    p.add_argument("topics", nargs="+", help="topics to record")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from rumpl_ros.bag.errors import BagError
    from rumpl_ros.bag.live import BagRecorder, spinning

    rclpy.init()
    node = rclpy.create_node("rumpl_recorder")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    recorder = None
    try:
        try:
            recorder = BagRecorder(node, args.output, args.topics, overwrite=args.force)
        except BagError as exc:
            print(f"rumpl record: error: {exc}", file=sys.stderr)
            return 2
        print(f"recording {', '.join(recorder.wanted)} to {args.output}"
              + (f" for {args.duration:g} s" if args.duration else " (Ctrl-C to stop)"))
        with spinning(executor):
            end = time.monotonic() + args.duration if args.duration else None
            while end is None or time.monotonic() < end:
                time.sleep(0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if recorder is not None:
            missing = recorder.missing
            path = recorder.close()
            print(f"wrote {path}: " + (", ".join(f"{t} {n}" for t, n in recorder.counts.items()) or "no messages"))
            if missing:
                print(f"never seen: {', '.join(missing)}")
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
