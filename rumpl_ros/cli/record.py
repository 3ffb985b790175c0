"""``rumpl record``: record live topics into an MCAP bag (rclpy raw subscriptions, streaming MCAP writer).

The serialized messages are stored as received (log time = receive time),
with each type's definition from the rosbags typestore (ROS 2 Jazzy types plus
yolo_msgs and hri_msgs). Topics that appear later are picked up. Stops on
SIGINT (Ctrl-C) or SIGTERM, with status 0, or after --duration seconds.

The file is written in place as the recording goes and synced to the disk about
every second: after a kill (SIGKILL) or a power loss it holds everything but the
last second, without its summary; `rumpl eval`, `rumpl play` and the bag reader
read such a file (they say how many messages they recovered).

    rumpl record -o lifted.mcap /lifter_node/skeletons /lifter_node/markers --duration 30
"""

from __future__ import annotations

import argparse
import sys
import time

__all__ = ["add_parser", "run"]

#: How often the main loop looks at the stop request and the duration, seconds.
POLL_S = 0.1


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record live topics into an MCAP bag",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", required=True, help="output .mcap file (or bag folder)")
    p.add_argument("topics", nargs="+", help="topics to record")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros import stop_signals

    stop = stop_signals.install()  # first: a stop that lands while rclpy loads is kept, not lost
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from rumpl_ros.bag.errors import BagError
    from rumpl_ros.bag.live import BagRecorder, spinning

    # rclpy's own handlers would shut the context down from their thread under the running executor.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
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
              + (f" for {args.duration:g} s" if args.duration else " (Ctrl-C or SIGTERM to stop)"), flush=True)
        with spinning(executor):
            end = time.monotonic() + args.duration if args.duration else None
            while not stop.wait(POLL_S) and (end is None or time.monotonic() < end):
                pass
    finally:
        # (the executor is shut down and joined above; the recorder and the node go in this thread)
        if recorder is not None:
            missing = recorder.missing
            path = recorder.close()
            print(f"wrote {path}: " + (", ".join(f"{t} {n}" for t, n in recorder.counts.items()) or "no messages"),
                  flush=True)
            if missing:
                print(f"never seen: {', '.join(missing)}", flush=True)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    if stop.requested:
        print(f"stopped by {stop.signal_name}", flush=True)
    return 0
