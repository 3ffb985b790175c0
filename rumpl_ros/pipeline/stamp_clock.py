"""The receive clock mapped onto stamp time, for deciding sets at their deadline (ROS-free).

A set is decided ``deadline_ns`` after its reference stamp *in stamp time*; the node only has its
own clock (the receive time of messages, or of the poll timer). Each message gives one sample of
``offset = receive - stamp``: the transport delay plus the difference of the two clocks. The least
delayed messages lie on the lower envelope of these samples, and the stamp time "now" is
``receive_now - offset(receive_now)``.

When the stamps run at the rate of the receive clock (live cameras, ``rumpl play`` at rate 1) the
envelope is flat and its lowest recent sample is the offset. When they run slower or faster (a bag
played at ``--rate 0.5`` or ``2`` without ``use_sim_time``) the offsets drift by ``1 - rate`` per
second; the lowest sample of a window of seconds is then seconds of stamp time behind, and every
set would be decided before its other cameras arrive (a bag at rate 0.5 gave 3 sets of 120).
:class:`StampClock` therefore keeps the lowest sample of each ``bucket_ns`` of receive time over
``window_ns``, fits the drift (least squares over those minima) and lowers the line until no
minimum is below it: the lower supporting line, read at ``receive_now``.

The fit may only make the offset larger than the recent samples say, never smaller: a lower
offset puts stamp time "now" ahead and decides sets before their messages are in. A transient
delay (the node catching up after a slow start, a burst of load) makes older samples high and
the fitted drift negative; read at ``receive_now`` that line would run ahead, so the offset is
never below the lowest sample of the last ``guard_ns`` less ``guard_margin_ns``.
"""

from __future__ import annotations

from collections import deque

__all__ = ["StampClock"]


class StampClock:
    """Lower envelope of ``receive - stamp`` over recent messages, with its drift.

    Args:
        window_ns: receive time over which samples count (older buckets are forgotten).
        bucket_ns: receive time per bucket; each keeps its lowest sample.
        min_span_ns: below this span of buckets the drift is not fitted (the newest bucket's lowest sample is
            used).
        guard_ns: the offset is never below the lowest sample of this much recent receive time ...
        guard_margin_ns: ... less this margin.
    """

    #: Largest drift followed, in offset per receive time (stamps standing still are a pause, not a rate).
    MAX_DRIFT = 0.99

    def __init__(self, window_ns: int = 10_000_000_000, bucket_ns: int = 100_000_000,
                 min_span_ns: int = 300_000_000, guard_ns: int = 1_000_000_000,
                 guard_margin_ns: int = 5_000_000) -> None:
        if not 0 < bucket_ns <= window_ns:
            raise ValueError(f"StampClock: need 0 < bucket_ns <= window_ns, got {bucket_ns}, {window_ns}")
        self.window_ns, self.bucket_ns, self.min_span_ns = int(window_ns), int(bucket_ns), int(min_span_ns)
        self.guard_ns, self.guard_margin_ns = int(guard_ns), int(guard_margin_ns)
        self._buckets: deque[list[int]] = deque()  # [bucket index, receive of the lowest sample, lowest offset]
        self._line: tuple[int, float, float, int] | None = None  # (x0, slope, offset at x0, guard); None: stale

    def clear(self) -> None:
        """Forget every sample (a time jump: the receive clock maps onto the new timeline differently)."""
        self._buckets.clear()
        self._line = None

    def __bool__(self) -> bool:
        return bool(self._buckets)

    def add(self, receive_ns: int, stamp_ns: int) -> None:
        """One message's receive time and header stamp, integer nanoseconds."""
        offset = int(receive_ns) - int(stamp_ns)
        index = int(receive_ns) // self.bucket_ns
        buckets = self._buckets
        if buckets and buckets[-1][0] >= index:  # (the newest bucket, or a receive time that went back a little)
            last = buckets[-1]
            if offset < last[2]:
                last[1], last[2] = int(receive_ns), offset
                self._line = None
        else:
            buckets.append([index, int(receive_ns), offset])
            self._line = None
            while buckets and buckets[0][0] <= index - self.window_ns // self.bucket_ns:
                buckets.popleft()

    def offset_ns(self, receive_now_ns: int | None = None) -> int | None:
        """``receive - stamp`` of a least-delayed message received at ``receive_now_ns`` (default: the newest
        sample's receive time); None without samples."""
        if not self._buckets:
            return None
        if self._line is None:
            self._line = self._fit()
        x0, slope, y0, guard = self._line
        now = self._buckets[-1][1] if receive_now_ns is None else int(receive_now_ns)
        return max(round(y0 + slope * (now - x0)), guard)

    def _fit(self) -> tuple[int, float, float, int]:
        xs = [b[1] for b in self._buckets]
        ys = [b[2] for b in self._buckets]
        x0 = xs[-1]
        guard = min(y for x, y in zip(xs, ys, strict=True) if x >= x0 - self.guard_ns) - self.guard_margin_ns
        if len(xs) < 3 or xs[-1] - xs[0] < self.min_span_ns:  # too short to fit a drift: the newest bucket's
            return x0, 0.0, float(ys[-1]), guard
        mx = sum(xs) / len(xs) - x0
        my = sum(ys) / len(ys)
        sxx = sum((x - x0 - mx) ** 2 for x in xs)
        slope = sum((x - x0 - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx if sxx > 0 else 0.0
        slope = min(max(slope, -1.0 / (1.0 - self.MAX_DRIFT)), self.MAX_DRIFT)
        y0 = min(y - slope * (x - x0) for x, y in zip(xs, ys, strict=True))  # lowered onto the lowest minimum
        return x0, slope, y0, guard
