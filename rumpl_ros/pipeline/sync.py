"""Variable-N approximate-time synchroniser keyed on ``header.stamp`` (ROS-free).

``message_filters.ApproximateTimeSynchronizer`` needs a message from every input
(one dead camera stops all output) and searches ``queue^(N-1)`` combinations.
:class:`ApproxTimeSync` instead emits a set as soon as every camera has a message
within ``slop_ns`` of the others, emits a *partial* set of at least
``min_views`` cameras once the missing ones are known to have nothing to offer,
and costs ``O(N)`` per message for ``N`` cameras.

All times are integer nanoseconds on the clock of the message stamps
(``stamp.sec * 10**9 + stamp.nanosec``); the module never reads a clock itself.
A jump of the stamps (a bag played in a loop, a clock reset, a replay restarted)
is detected, logged once and counted (``SyncStats.time_jumps``); the
synchroniser then starts again on the new timeline (``SyncPolicy.jump_back_ns``,
``SyncPolicy.jump_forward_ns``). See ``docs/sync.md`` for the semantics in full.

Example:
    >>> sync = ApproxTimeSync(SyncPolicy(cameras=("a", "b"), slop_ns=5_000_000))
    >>> sync.push("a", 1_000_000_000, "frame a")
    []
    >>> [s.stamp_ns for s in sync.push("b", 1_002_000_000, "frame b")]
    [1000000000]
"""

from __future__ import annotations

import bisect
import logging
import operator
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Generic, TypeVar

from rumpl_ros.pipeline.errors import PipelineError

__all__ = [
    "ApproxTimeSync",
    "CameraSyncStats",
    "SyncPolicy",
    "SyncPolicyError",
    "SyncStats",
    "SyncedSet",
]

T = TypeVar("T")

log = logging.getLogger("rumpl.pipeline.sync")


class SyncPolicyError(PipelineError):
    """A :class:`SyncPolicy` with inconsistent values (a ``ValueError``)."""


@dataclass(frozen=True, kw_only=True)
class SyncPolicy:
    """How :class:`ApproxTimeSync` groups messages. All durations in nanoseconds of stamp time.

    Attributes:
        cameras: camera names, unique; the order of members in every emitted set.
        slop_ns: largest stamp difference allowed between two members of a set.
            Keep it below half the frame period, or one camera's consecutive
            frames can fall in one window.
        min_views: fewest cameras a partial set may have (1 <= min_views <= N).
        deadline_ns: how long, in stamp time after a set's reference stamp, to
            wait for cameras that have sent nothing yet before deciding the set
            (emit it partial, or drop its oldest message if under ``min_views``).
            The stamp clock is the newest accepted stamp, or the ``now_ns`` of
            :meth:`ApproxTimeSync.poll` when that is later. Must be >= ``slop_ns``.
        max_queue: most pending messages kept per camera; the oldest is dropped
            (counted as overflow) when a push would exceed it.
        jump_back_ns: a message more than this behind both the stamp clock and
            its own camera's previous stamp is evidence of a jump back in time.
            The default, 0.5 s (15 frames at 30 Hz), is far beyond the reordering
            of one camera's messages and the lateness the deadline tolerates, and
            below the length of any recording worth looping.
        jump_forward_ns: a message more than this ahead of the stamp clock is
            evidence of a jump forward. The default, 10 s, is longer than any
            pause of a working rig; tracks die after ``TrackerConfig.max_coast_s``
            anyway, so a longer gap loses nothing by starting afresh.

    A jump is declared when ``min_views`` cameras (the fewest that make a set)
    have sent such evidence in the same direction, with stamps within
    ``jump_back_ns`` of each other: one late or misconfigured camera cannot
    reset the others.
    """

    cameras: tuple[str, ...]
    slop_ns: int
    min_views: int = 2
    deadline_ns: int = 100_000_000
    max_queue: int = 32
    jump_back_ns: int = 500_000_000
    jump_forward_ns: int = 10_000_000_000

    def __post_init__(self) -> None:
        cameras = self.cameras
        if isinstance(cameras, str) or not isinstance(cameras, Sequence):
            raise SyncPolicyError(f"cameras must be a sequence of names, got {cameras!r}")
        cameras = tuple(cameras)
        object.__setattr__(self, "cameras", cameras)
        if not cameras:
            raise SyncPolicyError("cameras is empty; give at least one camera name")
        for name in cameras:
            if not isinstance(name, str) or not name:
                raise SyncPolicyError(f"camera names must be non-empty strings, got {name!r}")
        if len(set(cameras)) != len(cameras):
            duplicated = sorted({name for name in cameras if cameras.count(name) > 1})
            raise SyncPolicyError(f"camera names must be unique; repeated: {duplicated}")
        for name in ("slop_ns", "min_views", "deadline_ns", "max_queue", "jump_back_ns", "jump_forward_ns"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise SyncPolicyError(f"{name} must be an int, got {value!r}")
        if self.slop_ns < 0:
            raise SyncPolicyError(f"slop_ns must be >= 0, got {self.slop_ns}")
        if not 1 <= self.min_views <= len(cameras):
            raise SyncPolicyError(f"min_views must be in 1..{len(cameras)} (number of cameras), got {self.min_views}")
        if self.deadline_ns < self.slop_ns:
            raise SyncPolicyError(f"deadline_ns ({self.deadline_ns}) must be >= slop_ns ({self.slop_ns})")
        if self.max_queue < 1:
            raise SyncPolicyError(f"max_queue must be >= 1, got {self.max_queue}")
        for name in ("jump_back_ns", "jump_forward_ns"):
            if getattr(self, name) < 1:
                raise SyncPolicyError(f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True)
class SyncedSet(Generic[T]):
    """One synchronised set of per-camera messages.

    Attributes:
        stamp_ns: the reference stamp: the *earliest* member stamp. Every member
            lies in ``[stamp_ns, stamp_ns + slop_ns]``.
        members: camera -> ``(stamp_ns, payload)``, in the policy's camera order;
            only the cameras in the set. Treat it as read-only.
        complete: True when every camera of the policy is a member.
        epoch: time jumps declared before this set; sets of one epoch share one
            timeline (a consumer that keeps state over time, such as a tracker,
            starts again when it changes).
    """

    stamp_ns: int
    members: dict[str, tuple[int, T]]
    complete: bool
    epoch: int = 0

    @property
    def cameras(self) -> tuple[str, ...]:
        """Member cameras, in the policy's order."""
        return tuple(self.members)

    @property
    def spread_ns(self) -> int:
        """Latest minus earliest member stamp (<= ``slop_ns``)."""
        return max(stamp for stamp, _ in self.members.values()) - self.stamp_ns


@dataclass(frozen=True)
class CameraSyncStats:
    """Counts for one camera. ``received == emitted + dropped + pending`` always holds."""

    received: int
    emitted: int
    dropped: int
    reordered: int
    pending: int


@dataclass(frozen=True)
class SyncStats:
    """A snapshot of :class:`ApproxTimeSync` counters.

    Attributes:
        sets_full, sets_partial: sets emitted with every camera / with fewer.
        dropped_stale: older than the decided horizon (the reference stamp of the
            last set decided) or than a later message of the same camera that
            has already left the queue; also evidence of a time jump that was
            never confirmed, and a camera's messages from before a confirmed one.
        dropped_duplicate: same camera and stamp as a pending message, or as that
            camera's last message to leave the queue; the first one is kept.
        dropped_overflow: pushed out of a full per-camera queue (oldest first).
        dropped_unknown_camera: pushed for a camera not in the policy.
        dropped_unmatched: the oldest message of a set that was decided with fewer
            than ``min_views`` cameras.
        dropped_reset: pending when :meth:`ApproxTimeSync.reset` was called.
        dropped_superseded: the oldest message of an incomplete set whose camera
            has a newer message within the same window (a camera faster than the
            others); the set is tried again from the next oldest message.
        reordered: accepted although older than the newest stamp already seen on
            its camera (late but still usable).
        work: per-camera queue examinations so far; a cost measure: about
            ``2 * N`` per message for ``N`` cameras in a steady stream, at most
            about ``4 * N``.
        time_jumps: jumps of the stamps declared (back or forward; each one
            logged once as a warning, and each one restarts the timeline).
        per_camera: camera -> :class:`CameraSyncStats` (configured cameras only;
            ``pending`` includes messages held as evidence of a time jump).
    """

    sets_full: int
    sets_partial: int
    dropped_stale: int
    dropped_duplicate: int
    dropped_overflow: int
    dropped_unknown_camera: int
    dropped_unmatched: int
    dropped_reset: int
    dropped_superseded: int
    reordered: int
    work: int
    time_jumps: int
    per_camera: MappingProxyType[str, CameraSyncStats] = field(repr=False)

    @property
    def sets_emitted(self) -> int:
        return self.sets_full + self.sets_partial

    @property
    def dropped(self) -> int:
        """Messages dropped for any reason."""
        return (
            self.dropped_stale
            + self.dropped_duplicate
            + self.dropped_overflow
            + self.dropped_unknown_camera
            + self.dropped_unmatched
            + self.dropped_reset
            + self.dropped_superseded
        )


class _CameraQueue(Generic[T]):
    """Pending messages of one camera, sorted by stamp, unique stamps."""

    __slots__ = ("dropped", "emitted", "held", "last_ns", "newest_ns", "payloads", "received", "reordered",
                 "settled_ns", "stamps")

    def __init__(self) -> None:
        self.stamps: list[int] = []
        self.payloads: list[T] = []
        self.newest_ns: int | None = None  # newest stamp ever accepted
        self.settled_ns: int | None = None  # newest stamp that has left the queue
        self.last_ns: int | None = None  # last stamp on the clock's timeline (kept over a time jump)
        self.held = 0  # messages held as evidence of a time jump
        self.received = 0
        self.emitted = 0
        self.dropped = 0
        self.reordered = 0

    def insert(self, stamp_ns: int, payload: T) -> bool:
        """Insert in stamp order; True when it went in behind a newer stamp."""
        late = self.newest_ns is not None and stamp_ns < self.newest_ns
        if late:
            index = bisect.bisect_left(self.stamps, stamp_ns)
            self.stamps.insert(index, stamp_ns)
            self.payloads.insert(index, payload)
        else:
            self.stamps.append(stamp_ns)
            self.payloads.append(payload)
            self.newest_ns = stamp_ns
        return late

    def contains(self, stamp_ns: int) -> bool:
        index = bisect.bisect_left(self.stamps, stamp_ns)
        return index < len(self.stamps) and self.stamps[index] == stamp_ns

    def pop_oldest(self) -> tuple[int, T]:
        stamp_ns = self.stamps.pop(0)
        payload = self.payloads.pop(0)
        if self.settled_ns is None or stamp_ns > self.settled_ns:
            self.settled_ns = stamp_ns
        return stamp_ns, payload


class ApproxTimeSync(Generic[T]):
    """Approximate-time synchroniser for a variable number of cameras.

    Feed it with :meth:`push` (one message, in arrival order); call :meth:`poll`
    from a timer in a live node so that sets still complete while every camera
    is silent; call :meth:`flush` at the end of a recording. Each returns the
    sets decided by that call, oldest first; across calls, sets come out in
    non-decreasing ``stamp_ns`` order and each message is in at most one set.

    Args:
        policy: the cameras, slop, minimum views, deadline and queue bound.
    """

    def __init__(self, policy: SyncPolicy) -> None:
        self._policy = policy
        self._queues: dict[str, _CameraQueue[T]] = {name: _CameraQueue() for name in policy.cameras}
        self._ordered = tuple(self._queues.items())
        self._clock_ns: int | None = None
        self._horizon_ns: int | None = None
        self._sets_full = 0
        self._sets_partial = 0
        self._dropped_stale = 0
        self._dropped_duplicate = 0
        self._dropped_overflow = 0
        self._dropped_unknown_camera = 0
        self._dropped_unmatched = 0
        self._dropped_reset = 0
        self._dropped_superseded = 0
        self._reordered = 0
        self._work = 0
        self._time_jumps = 0
        #: Evidence of a time jump, in arrival order: (camera, stamp_ns, payload, direction -1 / +1).
        self._held: list[tuple[str, int, T, int]] = []

    @property
    def policy(self) -> SyncPolicy:
        return self._policy

    def set_policy(self, policy: SyncPolicy) -> None:
        """Change slop, deadline, minimum views, queue bound or jump thresholds while running.

        The cameras must stay the same (in the same order). Pending messages stay and are
        decided under the new policy at the next push / poll; a lower ``max_queue`` drops
        each camera's oldest messages over it at once (counted as overflow).
        """
        if policy.cameras != self._policy.cameras:
            raise SyncPolicyError(f"set_policy cannot change the cameras ({self._policy.cameras} -> {policy.cameras})")
        self._policy = policy
        for queue in self._queues.values():
            while len(queue.stamps) > policy.max_queue:
                queue.pop_oldest()
                queue.dropped += 1
                self._dropped_overflow += 1

    @property
    def clock_ns(self) -> int | None:
        """The stamp clock: newest accepted stamp or poll time, None before any."""
        return self._clock_ns

    @property
    def horizon_ns(self) -> int | None:
        """Reference stamp of the last decided set; older messages are stale."""
        return self._horizon_ns

    @property
    def pending(self) -> int:
        """Messages waiting in the per-camera queues or held as evidence of a time jump."""
        return sum(len(queue.stamps) for queue in self._queues.values()) + len(self._held)

    @property
    def time_jumps(self) -> int:
        """Time jumps declared so far (cheap; also in :attr:`stats`). The epoch of the next set."""
        return self._time_jumps

    @property
    def stats(self) -> SyncStats:
        per_camera = {
            name: CameraSyncStats(
                received=queue.received,
                emitted=queue.emitted,
                dropped=queue.dropped,
                reordered=queue.reordered,
                pending=len(queue.stamps) + queue.held,
            )
            for name, queue in self._ordered
        }
        return SyncStats(
            sets_full=self._sets_full,
            sets_partial=self._sets_partial,
            dropped_stale=self._dropped_stale,
            dropped_duplicate=self._dropped_duplicate,
            dropped_overflow=self._dropped_overflow,
            dropped_unknown_camera=self._dropped_unknown_camera,
            dropped_unmatched=self._dropped_unmatched,
            dropped_reset=self._dropped_reset,
            dropped_superseded=self._dropped_superseded,
            reordered=self._reordered,
            work=self._work,
            time_jumps=self._time_jumps,
            per_camera=MappingProxyType(per_camera),
        )

    def push(self, camera: str, stamp_ns: int, payload: T) -> list[SyncedSet[T]]:
        """Add one message; return the sets this decides (often none).

        A message far behind or ahead of the stamp clock is held as evidence of a
        time jump (see :class:`SyncPolicy`); once ``min_views`` cameras agree, the
        sets pending on the old timeline are decided (as by :meth:`flush`), the
        synchroniser starts again and the held messages are pushed anew, so the
        sets returned may span the jump (their ``epoch`` tells them apart).

        Args:
            camera: a camera name of the policy; other names are counted and dropped.
            stamp_ns: the message's ``header.stamp`` in integer nanoseconds.
            payload: anything; handed back in the set.

        Raises:
            TypeError: when ``stamp_ns`` is not an integer (e.g. a float).
        """
        stamp_ns = operator.index(stamp_ns)
        queue = self._queues.get(camera)
        if queue is None:
            self._dropped_unknown_camera += 1
            return []
        queue.received += 1
        return self._admit(camera, queue, stamp_ns, payload)

    def _admit(self, camera: str, queue: _CameraQueue[T], stamp_ns: int, payload: T) -> list[SyncedSet[T]]:
        """A received message: held as jump evidence, dropped, or queued; returns the sets decided."""
        direction = self._jump_direction(queue, stamp_ns)
        if direction:
            return self._hold(camera, queue, stamp_ns, payload, direction)
        if queue.held:  # the camera is on the clock's timeline after all: its evidence was not a jump
            self._drop_held(camera, queue)
        clock_ns = self._clock_ns
        if (clock_ns is not None and queue.last_ns is not None and queue.last_ns > clock_ns + self._policy.jump_back_ns
                and stamp_ns > clock_ns + self._policy.jump_back_ns):
            # Only after a jump back is a camera's last stamp ahead of the clock: this message still
            # belongs to the timeline that ended (it was sent before the jump, delivered after it).
            queue.dropped += 1
            self._dropped_stale += 1
            return []
        queue.last_ns = stamp_ns
        if stamp_ns == queue.settled_ns or queue.contains(stamp_ns):
            queue.dropped += 1
            self._dropped_duplicate += 1
            return []
        if (self._horizon_ns is not None and stamp_ns < self._horizon_ns) or (
            queue.settled_ns is not None and stamp_ns < queue.settled_ns
        ):
            queue.dropped += 1
            self._dropped_stale += 1
            return []
        if queue.insert(stamp_ns, payload):
            queue.reordered += 1
            self._reordered += 1
        if len(queue.stamps) > self._policy.max_queue:
            queue.pop_oldest()
            queue.dropped += 1
            self._dropped_overflow += 1
        if self._clock_ns is None or stamp_ns > self._clock_ns:
            self._clock_ns = stamp_ns
        return self._drain(final=False)

    def poll(self, now_ns: int) -> list[SyncedSet[T]]:
        """Advance the stamp clock to ``now_ns`` (if later) and return the sets that decides.

        ``now_ns`` must be on the stamps' clock (in a node: ``get_clock().now()``
        with the cameras' stamps from the same, or a synchronised, clock).
        """
        now_ns = operator.index(now_ns)
        if self._clock_ns is None or now_ns > self._clock_ns:
            self._clock_ns = now_ns
        return self._drain(final=False)

    def flush(self) -> list[SyncedSet[T]]:
        """Decide every pending message now, as if every deadline had passed (end of a bag).

        Evidence of a time jump that no other camera confirmed is dropped as stale.
        """
        for name, queue in self._ordered:
            if queue.held:
                self._drop_held(name, queue)
        return self._drain(final=True)

    def reset(self) -> None:
        """Forget pending and held messages, the clock and the horizon: start afresh.

        Pending messages are counted as ``dropped_reset``; counters are kept. A
        jump of the stamps needs no call: :meth:`push` detects it.
        """
        for queue in self._queues.values():
            dropped = len(queue.stamps) + queue.held
            queue.dropped += dropped
            self._dropped_reset += dropped
            queue.stamps.clear()
            queue.payloads.clear()
            queue.newest_ns = None
            queue.settled_ns = None
            queue.last_ns = None
            queue.held = 0
        self._held = []
        self._clock_ns = None
        self._horizon_ns = None

    # ------------------------------------------------------------------ time jumps
    def _jump_direction(self, queue: _CameraQueue[T], stamp_ns: int) -> int:
        """-1 / +1 when the message is evidence of a jump back / forward, else 0.

        Back: more than ``jump_back_ns`` behind the clock *and* behind the camera's
        own previous stamp (a camera that was merely slow, e.g. a stalled detector
        delivering its backlog, still moves forward on its own timeline and is
        only stale). Forward: more than ``jump_forward_ns`` ahead of the clock.
        """
        clock_ns = self._clock_ns
        if clock_ns is None:
            return 0
        policy = self._policy
        if stamp_ns > clock_ns + policy.jump_forward_ns:
            return 1
        if stamp_ns < clock_ns - policy.jump_back_ns and (
                queue.last_ns is None or stamp_ns < queue.last_ns - policy.jump_back_ns):
            return -1
        return 0

    def _hold(self, camera: str, queue: _CameraQueue[T], stamp_ns: int, payload: T,
              direction: int) -> list[SyncedSet[T]]:
        """Keep a message that looks like a time jump; declare the jump once ``min_views`` cameras agree.

        Cameras agree when they hold evidence in the same direction with a stamp within
        ``jump_back_ns`` of this one: they moved to the same new timeline (the held
        messages of a camera with a clock of its own do not count and do not lead).
        """
        held = self._held
        held.append((camera, stamp_ns, payload, direction))
        queue.held += 1
        if queue.held > self._policy.max_queue:  # bounded: drop this camera's oldest evidence
            index = next(i for i, item in enumerate(held) if item[0] == camera)
            del held[index]
            queue.held -= 1
            queue.dropped += 1
            self._dropped_stale += 1
        window_ns = self._policy.jump_back_ns
        agreeing = {item[0] for item in held if item[3] == direction and abs(item[1] - stamp_ns) <= window_ns}
        if len(agreeing) < self._policy.min_views:
            return []
        return self._jump(camera, stamp_ns, direction, agreeing)

    def _drop_held(self, camera: str, queue: _CameraQueue[T]) -> None:
        """Drop a camera's held evidence (counted stale): the camera did not jump."""
        self._held = [item for item in self._held if item[0] != camera]
        queue.dropped += queue.held
        self._dropped_stale += queue.held
        queue.held = 0

    def _jump(self, camera: str, stamp_ns: int, direction: int, agreeing: set[str]) -> list[SyncedSet[T]]:
        """Declare a time jump: decide the old timeline, start again, push the held messages anew.

        The agreeing cameras' evidence goes first (in arrival order) and sets the new
        clock; other held messages follow and are judged against it.
        """
        old_clock_ns = self._clock_ns
        emitted = self._drain(final=True)  # the old timeline ends as a recording does
        held, self._held = self._held, []
        for queue in self._queues.values():
            queue.newest_ns = None
            queue.settled_ns = None
            queue.held = 0
        self._clock_ns = None
        self._horizon_ns = None
        self._time_jumps += 1
        jump_s = (stamp_ns - (old_clock_ns or 0)) / 1e9
        log.warning("time jump %s of the stamps (%+.3f s: camera %r at %.3f s, clock at %.3f s; %d camera(s) agree): "
                    "synchroniser restarted, %d set(s) of the old timeline decided (time jump %d)",
                    "back" if direction < 0 else "forward", jump_s, camera, stamp_ns / 1e9,
                    (old_clock_ns or 0) / 1e9, len(agreeing), len(emitted), self._time_jumps)
        lead = [item for item in held if item[0] in agreeing and item[3] == direction]
        rest = [item for item in held if not (item[0] in agreeing and item[3] == direction)]
        for name, held_ns, payload, _direction in lead + rest:
            emitted.extend(self._admit(name, self._queues[name], held_ns, payload))
        return emitted

    def _drain(self, *, final: bool) -> list[SyncedSet[T]]:
        """Decide pending sets, oldest first, until one must wait. O(N) per decision."""
        policy = self._policy
        ordered = self._ordered
        n_cameras = len(ordered)
        emitted: list[SyncedSet[T]] = []
        while True:
            # The pivot: the oldest pending message of any camera (queues are sorted).
            pivot_ns: int | None = None
            pivot_queue: _CameraQueue[T] | None = None
            for _, queue in ordered:
                if queue.stamps and (pivot_ns is None or queue.stamps[0] < pivot_ns):
                    pivot_ns = queue.stamps[0]
                    pivot_queue = queue
            self._work += n_cameras
            if pivot_ns is None or pivot_queue is None:
                return emitted
            # Per camera, its oldest message is the one nearest the pivot; a member
            # if within slop. A camera with a newer message but none in the window
            # has nothing to offer; a camera with nothing pending might still send.
            window_end_ns = pivot_ns + policy.slop_ns
            members: list[tuple[str, _CameraQueue[T]]] = []
            waiting = False
            for name, queue in ordered:
                if not queue.stamps:
                    waiting = True
                elif queue.stamps[0] <= window_end_ns:
                    members.append((name, queue))
            self._work += n_cameras
            complete = len(members) == n_cameras
            if not complete and len(pivot_queue.stamps) > 1 and pivot_queue.stamps[1] <= window_end_ns:
                # The pivot's camera has a newer message in the same window: the
                # window that starts after the pivot holds every member this one
                # does, and maybe more (a camera faster than the others).
                self._horizon_ns = pivot_ns
                pivot_queue.pop_oldest()
                pivot_queue.dropped += 1
                self._dropped_superseded += 1
                continue
            expired = self._clock_ns is not None and self._clock_ns >= pivot_ns + policy.deadline_ns
            if not (complete or final or expired or not waiting):
                return emitted
            self._horizon_ns = pivot_ns
            if len(members) < policy.min_views:
                pivot_queue.pop_oldest()
                pivot_queue.dropped += 1
                self._dropped_unmatched += 1
                continue
            set_members: dict[str, tuple[int, T]] = {}
            for name, queue in members:
                set_members[name] = queue.pop_oldest()
                queue.emitted += 1
            if complete:
                self._sets_full += 1
            else:
                self._sets_partial += 1
            emitted.append(SyncedSet(stamp_ns=pivot_ns, members=set_members, complete=complete,
                                     epoch=self._time_jumps))
