"""``StampClock``: the receive clock onto stamp time, for stamps at the receive clock's rate and at others."""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.pipeline.stamp_clock import StampClock

MS = 1_000_000
S = 1_000_000_000
T0 = 1_700_000_000 * S
PERIOD = 33_333_333


def _feed(clock: StampClock, rate: float, seconds: float, rng: np.random.Generator, cameras: int = 3,
          fps: float = 30.0) -> int:
    """Messages of ``cameras`` cameras whose stamps run at ``rate`` times the receive clock, received 1-6 ms
    after their stamp time; returns the last receive time."""
    receive = T0
    for k in range(int(seconds * fps / rate)):
        receive = T0 + round(k / fps / rate * S)
        stamp = T0 + round(k / fps * S)
        for _ in range(cameras):
            clock.add(receive + int(rng.integers(1 * MS, 6 * MS)), stamp)
    return receive


@pytest.mark.parametrize("rate", [1.0, 0.5, 0.25, 2.0, 4.0])
def test_stamp_time_now_follows_stamps_at_any_rate(rate: float) -> None:
    clock = StampClock()
    last = _feed(clock, rate, 12.0, np.random.default_rng(int(rate * 10)))
    for later_ms in (0, 20, 50):  # the poll timer, between messages
        now = last + later_ms * MS
        true_stamp_now = T0 + round((now - T0) * rate)
        estimate = now - clock.offset_ns(now)
        # never ahead by more than the jitter; behind by at most the least delay and the jitter, and for stamps
        # faster than the clock what they ran on since the newest sample (the guard does not extrapolate)
        behind_ms = 8 * max(1.0, rate) + max(0.0, rate - 1.0) * later_ms + 5
        assert -2 * MS <= true_stamp_now - estimate <= behind_ms * MS, (rate, later_ms,
                                                                        (true_stamp_now - estimate) / MS)


def test_at_the_receive_rate_it_is_the_lowest_recent_offset() -> None:
    clock = StampClock()
    rng = np.random.default_rng(0)
    offsets = []
    for k in range(600):
        offset = 40 * MS + int(rng.integers(0, 5 * MS))
        offsets.append(offset)
        clock.add(T0 + k * 33 * MS + offset, T0 + k * 33 * MS)
    assert abs(clock.offset_ns() - min(offsets[-300:])) < 1 * MS


def test_few_samples_and_a_clear() -> None:
    clock = StampClock()
    assert clock.offset_ns() is None and not clock
    clock.add(T0 + 7 * MS, T0)
    clock.add(T0 + 40 * MS, T0 + 30 * MS)
    assert clock.offset_ns() == 7 * MS  # under min_span: the newest bucket's lowest sample (one bucket here)
    clock.clear()
    assert clock.offset_ns() is None
    with pytest.raises(ValueError, match="bucket_ns"):
        StampClock(window_ns=S, bucket_ns=2 * S)


def test_old_samples_leave_the_window() -> None:
    clock = StampClock(window_ns=2 * S)
    clock.add(T0, T0)  # offset 0, long ago
    for k in range(100):
        clock.add(T0 + 10 * S + k * 30 * MS + 20 * MS, T0 + 10 * S + k * 30 * MS)
    assert abs(clock.offset_ns() - 20 * MS) < MS


def test_a_transient_delay_does_not_put_stamp_time_ahead() -> None:
    """The node catching up after a slow start: offsets fall from 300 ms to 3 ms over 2 s, then stay. A drift
    fitted through that would run ahead; the estimate never is more than a few ms ahead of the stamps."""
    clock = StampClock()
    rng = np.random.default_rng(5)
    worst_ahead_ms = 0.0
    for k in range(300):  # 10 s at 30 Hz, 3 cameras
        stamp = T0 + k * PERIOD
        lag = max(3 * MS, 300 * MS - k * 5 * MS)
        for _ in range(3):
            clock.add(stamp + lag + int(rng.integers(0, 2 * MS)), stamp)
        now = stamp + lag + 10 * MS  # the poll timer a little later
        worst_ahead_ms = max(worst_ahead_ms, ((now - clock.offset_ns(now)) - (now - 3 * MS)) / MS)
    assert worst_ahead_ms <= 6.0, worst_ahead_ms
