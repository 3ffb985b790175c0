"""``rumpl play``: publish a bag's topics on the live ROS 2 graph (rclpy, no ros2cli needed).

Messages go out at the recorded rate (by log time), or --rate times faster,
as the CDR bytes stored in the bag. Topics whose types rclpy cannot import are
skipped with a warning (without a ROS installation that includes /tf_static:
tf2_msgs is not on PyPI; lifter_node then takes extrinsics from its
calibration file, e.g. the one `rumpl make-bag` writes). SIGINT (Ctrl-C) or
SIGTERM stops it at once, with status 0.

A damaged bag (an MCAP chunk that does not decompress, fails its checksum or is
cut short) is an error naming the file and the chunk (exit 2); --skip-damaged
plays the rest and reports the chunks and messages lost (also messages that do
not decode: zstd passes some corruption on). A file without its footer (a
recording that was killed) is played from its complete chunks; `rumpl bag
recover` writes such files as complete bags.

    rumpl play scene.mcap --rate 2 --topics /cam0/keypoints /cam0/camera_info
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="publish a bag's topics on the live ROS graph",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="bag folder or .mcap file")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1: recorded rate)")
    p.add_argument("--loop", action="store_true", help="play again from the start until Ctrl-C (or --loops passes)")
    p.add_argument("--loops", type=int, default=None, metavar="N", help="with --loop: stop after N passes")
    p.add_argument("--topics", nargs="+", default=None, help="play only these topics")
    p.add_argument("--wait-subscribers", type=float, default=2.0, metavar="S",
                   help="wait up to S seconds for a subscriber on each topic before starting (default 2)")
    p.add_argument("--skip-damaged", action="store_true",
                   help="go on past damaged MCAP chunks (a decompression error, checksum mismatch or truncated "
                        "record) and leave out messages that do not decode, and report the messages lost; "
                        "without it either is an error (exit 2)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rumpl_ros import stop_signals

    stop = stop_signals.install()  # first: a stop that lands while the bag loads is kept, not lost
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from rumpl_ros.bag.errors import BagError
    from rumpl_ros.bag.live import BagPlayer
    from rumpl_ros.bag.reader import DamagedBagError

    if args.loops is not None and args.loops < 1:
        print(f"rumpl play: error: --loops must be >= 1, got {args.loops}", file=sys.stderr)
        return 2
    # rclpy's own handlers would shut the context down from their thread while a message is published.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("rumpl_player")  # publishing needs no executor
    try:
        try:
            player = BagPlayer(node, args.bag, topics=args.topics, rate=args.rate, skip_damaged=args.skip_damaged)
        except BagError as exc:
            hint = " (--skip-damaged goes on past damaged chunks)" if isinstance(exc, DamagedBagError) else ""
            print(f"rumpl play: error: {exc}{hint}", file=sys.stderr)
            return 2
        if player.salvage is not None:
            print(player.salvage.summary_line() + "".join(f"\n  {line}" for line in player.salvage.detail),
                  flush=True)
        for t in player.topics:
            print(f"  {t.name} ({t.msgtype}): {t.count} messages")
        for name, reason in sorted(player.skipped.items()):
            print(f"  skipped {name}: {reason}")
        if args.wait_subscribers > 0:
            player.wait_for_subscribers([t.name for t in player.topics], args.wait_subscribers, stop=stop)
        print(f"playing {args.bag} ({player.duration_s:.1f} s at rate {args.rate:g}{', looping' if args.loop else ''})",
              flush=True)
        sent = player.play(loop=args.loop, loops=args.loops, stop=stop)
        print(f"published {sent} messages", flush=True)
        if stop.requested:
            print(f"stopped by {stop.signal_name}", flush=True)
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
