"""Entry point of ``lifter_node``: a stop signal that lands during start-up ends it quietly.

Importing the node (rclpy, torch) takes seconds, and rclpy installs its own SIGINT / SIGTERM
handlers only once it is initialised. A launch file or process manager that stops the node in
that window would otherwise get a KeyboardInterrupt traceback (SIGINT) or a kill by signal
(SIGTERM). Here either ends the process with status 0 and one line on stderr.
"""

from __future__ import annotations

import signal
import sys
from types import FrameType


class _StopSignalError(Exception):
    """A SIGINT or SIGTERM arrived before the node was initialised."""


def _request_stop(signum: int, frame: FrameType | None) -> None:
    raise _StopSignalError(signal.Signals(signum).name)


def main() -> int:
    """Import the node with stop signals caught, then hand over to :func:`rumpl_ros.node.main`."""
    stops = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, _request_stop) for s in stops}
    try:
        try:
            from rumpl_ros import node
        finally:  # (a signal that lands while the handlers are put back is caught below too)
            for s, handler in previous.items():
                signal.signal(s, handler)
    except _StopSignalError as stop:
        print(f"lifter_node: {stop} during start-up; stopped before running", file=sys.stderr)
        return 0
    return node.main()


if __name__ == "__main__":
    sys.exit(main())
