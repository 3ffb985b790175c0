"""Stop on SIGINT / SIGTERM: one process-wide stop request, handled in the main thread.

``lifter_node``, ``rumpl record`` and ``rumpl play`` end on either signal with exit status 0
and no traceback, at any moment of their run. They share this module:

* :func:`install` sets Python handlers for both signals with ``signal.signal``, also when the
  process started with SIGINT ignored (a shell's ``cmd &`` passes SIGINT on as ``SIG_IGN``; a
  process that only keeps the handlers it inherits would then never stop on SIGINT).
* A signal only records the request (:attr:`StopSignals.requested`, :meth:`StopSignals.wait`);
  the main loop polls it and then tears down in order (executor, node, context), in one
  thread. The handler takes no lock (``threading.Event.set`` in a handler can deadlock
  against the interrupted thread's own ``Event.wait``), so waiting is polling, in
  :data:`POLL_S` steps. rclpy's own handlers must stay off (``rclpy.init(signal_handler_options=
  SignalHandlerOptions.NO)``): they shut the context down from a thread of their own while
  the main thread still runs callbacks or destroys the node's subscriptions, a race that
  crashed ``lifter_node`` (segmentation fault inside ``Subscription.destroy``) and left
  ``rumpl record`` spinning with a dead executor.
* Code that cannot poll (imports of torch and rclpy take seconds) runs inside
  :meth:`StopSignals.raising`, where a signal raises :class:`StopRequestedError` instead.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["POLL_S", "STOP_SIGNALS", "StopRequestedError", "StopSignals", "install"]

#: The signals that ask the process to stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: How often :meth:`StopSignals.wait` looks at the request, seconds (the longest delay of a stop).
POLL_S = 0.05


class StopRequestedError(Exception):
    """A stop signal arrived inside :meth:`StopSignals.raising`; the message is the signal's name."""


class StopSignals:
    """The process's stop request (use :func:`install`, not this class directly).

    It also serves where a ``threading.Event`` is asked for as a stop flag (``is_set``,
    ``wait``), e.g. :meth:`rumpl_ros.bag.live.BagPlayer.play`.
    """

    def __init__(self) -> None:
        self._requested = False
        self._raise = False
        #: Name of the first stop signal received (``'SIGTERM'``), None before one.
        self.signal_name: str | None = None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signal_name is None:
            self.signal_name = signal.Signals(signum).name
        self._requested = True
        if self._raise:
            raise StopRequestedError(self.signal_name)

    @property
    def requested(self) -> bool:
        """Whether a stop signal has arrived."""
        return self._requested

    def is_set(self) -> bool:
        """:attr:`requested` (as ``threading.Event.is_set``)."""
        return self._requested

    def wait(self, timeout_s: float | None = None) -> bool:
        """Sleep until a stop signal arrives or ``timeout_s`` passes; True when stopped.

        Python runs signal handlers in the main thread, between bytecodes; a sleep there is
        cut short by the signal, so a stop is seen within :data:`POLL_S`.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self._requested:
            step = POLL_S if deadline is None else min(POLL_S, deadline - time.monotonic())
            if step <= 0:
                return False
            time.sleep(step)
        return True

    @contextmanager
    def raising(self) -> Iterator[None]:
        """Within the block a stop signal (or one that arrived before it) raises :class:`StopRequestedError`.

        For work that cannot poll, such as imports; the caller catches the exception outside the
        ``with`` (a signal that lands while the block is left may raise it from there too).
        """
        self._raise = True
        try:
            if self._requested:
                raise StopRequestedError(self.signal_name)
            yield
        finally:
            self._raise = False


_STOP = StopSignals()


def install() -> StopSignals:
    """Handle SIGINT and SIGTERM as a stop request from now on; returns the process's :class:`StopSignals`.

    Idempotent. Must run in the main thread (``signal.signal``). A signal that arrived before
    stays recorded.
    """
    for sig in STOP_SIGNALS:
        if signal.getsignal(sig) != _STOP._handle:
            signal.signal(sig, _STOP._handle)
    return _STOP
