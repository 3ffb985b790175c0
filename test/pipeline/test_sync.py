"""rumpl_ros.pipeline.sync: variable-N approximate-time synchroniser (no rclpy)."""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Iterable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rumpl_ros.pipeline.sync import ApproxTimeSync, SyncedSet, SyncPolicy, SyncPolicyError

MS = 1_000_000
PERIOD_NS = 33_333_333  # 30 Hz
T0_NS = 1_700_000_000 * 10**9

Message = tuple[str, int, tuple[str, int]]  # camera, stamp_ns, payload (camera, frame)


def _cameras(n: int) -> tuple[str, ...]:
    return tuple(f"cam{i}" for i in range(n))


def _stream(
    cameras: Iterable[str],
    frames: Iterable[int],
    *,
    jitter_ns: int = 3 * MS,
    seed: int = 0,
    skip: set[tuple[str, int]] = frozenset(),
) -> list[Message]:
    """30 Hz frames from every camera, stamps jittered, in stamp order."""
    rng = random.Random(seed)
    messages = [
        (camera, T0_NS + frame * PERIOD_NS + rng.randint(-jitter_ns, jitter_ns), (camera, frame))
        for frame in frames
        for camera in cameras
        if (camera, frame) not in skip
    ]
    return sorted(messages, key=lambda m: m[1])


def _run(sync: ApproxTimeSync, messages: Iterable[Message], *, flush: bool = True) -> list[SyncedSet]:
    out: list[SyncedSet] = []
    for camera, stamp_ns, payload in messages:
        out.extend(sync.push(camera, stamp_ns, payload))
    if flush:
        out.extend(sync.flush())
    return out


def _frames(sync_set: SyncedSet) -> set[int]:
    return {payload[1] for _, payload in sync_set.members.values()}


def _assert_accounted(sync: ApproxTimeSync) -> None:
    for name, counts in sync.stats.per_camera.items():
        assert counts.received == counts.emitted + counts.dropped + counts.pending, name


# --- policy -------------------------------------------------------------------------------------


def test_policy_converts_cameras_to_tuple() -> None:
    policy = SyncPolicy(cameras=["a", "b"], slop_ns=5 * MS)
    assert policy.cameras == ("a", "b")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cameras": ()}, "cameras is empty"),
        ({"cameras": "ab"}, "sequence of names"),
        ({"cameras": ("a", "a")}, r"unique; repeated: \['a'\]"),
        ({"cameras": ("a", "")}, "non-empty strings"),
        ({"slop_ns": -1}, "slop_ns must be >= 0"),
        ({"slop_ns": 1.5}, "slop_ns must be an int"),
        ({"min_views": 3}, r"min_views must be in 1\.\.2"),
        ({"min_views": 0}, r"min_views must be in 1\.\.2"),
        ({"deadline_ns": 1 * MS}, r"deadline_ns \(1000000\) must be >= slop_ns"),
        ({"max_queue": 0}, "max_queue must be >= 1"),
    ],
)
def test_policy_rejects_bad_values(kwargs: dict, match: str) -> None:
    args = {"cameras": ("a", "b"), "slop_ns": 5 * MS, **kwargs}
    with pytest.raises(SyncPolicyError, match=match):
        SyncPolicy(**args)


def test_float_stamp_is_rejected() -> None:
    sync = ApproxTimeSync(SyncPolicy(cameras=("a", "b"), slop_ns=5 * MS))
    with pytest.raises(TypeError):
        sync.push("a", 1.5e9, None)


# --- full sets ----------------------------------------------------------------------------------


def test_full_sets_four_cameras_jittered_30hz() -> None:
    cameras = _cameras(4)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2))
    messages = _stream(cameras, range(300), jitter_ns=4 * MS)
    sets: list[SyncedSet] = []
    for camera, stamp_ns, payload in messages:
        new = sync.push(camera, stamp_ns, payload)
        # A full set comes out with the push of its last member, not later.
        assert all(s.members[camera] == (stamp_ns, payload) for s in new)
        sets.extend(new)

    assert len(sets) == 300
    assert all(s.complete and s.cameras == cameras for s in sets)
    assert [_frames(s) for s in sets] == [{frame} for frame in range(300)]
    assert all(s.stamp_ns == min(stamp for stamp, _ in s.members.values()) for s in sets)
    assert all(s.spread_ns <= 10 * MS for s in sets)
    stats = sync.stats
    assert (stats.sets_full, stats.sets_partial, stats.dropped) == (300, 0, 0)
    assert sync.pending == 0
    _assert_accounted(sync)


@pytest.mark.parametrize(("offset_ns", "joins"), [(0, True), (10 * MS, True), (10 * MS + 1, False)])
def test_member_at_exactly_slop_joins(offset_ns: int, joins: bool) -> None:
    sync = ApproxTimeSync(SyncPolicy(cameras=("a", "b"), slop_ns=10 * MS, min_views=1, deadline_ns=50 * MS))
    # b first, so that both are pending when a (the older one) arrives and is the pivot.
    assert sync.push("b", T0_NS + offset_ns, "b") == []
    sets = sync.push("a", T0_NS, "a") + sync.flush()
    assert [s.cameras for s in sets] == ([("a", "b")] if joins else [("a",), ("b",)])


def test_single_camera_policy_passes_messages_through() -> None:
    sync = ApproxTimeSync(SyncPolicy(cameras=("solo",), slop_ns=0, min_views=1))
    sets = _run(sync, _stream(("solo",), range(5)), flush=False)
    assert [s.cameras for s in sets] == [("solo",)] * 5


# --- partial sets -------------------------------------------------------------------------------


def test_camera_drops_out_then_rejoins() -> None:
    cameras = _cameras(4)
    policy = SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2, deadline_ns=100 * MS)
    sync = ApproxTimeSync(policy)
    silent = {("cam3", frame) for frame in range(100, 200)}
    sets = _run(sync, _stream(cameras, range(300), skip=silent), flush=False)

    assert [_frames(s) for s in sets] == [{frame} for frame in range(300)]
    by_frame = {_frames(s).pop(): s for s in sets}
    assert all(by_frame[f].complete for f in (*range(100), *range(200, 300)))
    assert all(by_frame[f].cameras == ("cam0", "cam1", "cam2") for f in range(100, 200))
    assert all(not by_frame[f].complete for f in range(100, 200))
    assert (sync.stats.sets_full, sync.stats.sets_partial) == (200, 100)
    assert sync.stats.per_camera["cam3"].received == 200


def test_partial_set_waits_for_the_deadline_when_a_camera_is_silent() -> None:
    cameras = _cameras(3)
    policy = SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2, deadline_ns=100 * MS)
    sync = ApproxTimeSync(policy)
    for camera, stamp_ns, payload in _stream(cameras[:2], range(20)):
        for s in sync.push(camera, stamp_ns, payload):
            # Decided by the first message at or past the deadline, not before.
            assert stamp_ns >= s.stamp_ns + policy.deadline_ns
            assert stamp_ns < s.stamp_ns + policy.deadline_ns + PERIOD_NS + 6 * MS  # 2 x jitter
    assert sync.stats.sets_partial == 20 - 3  # the last 100 ms (3 frames) are still pending
    assert len(sync.flush()) == 3


def test_missing_frame_of_a_live_camera_gives_a_partial_set_at_once() -> None:
    cameras = _cameras(3)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2, deadline_ns=500 * MS))
    messages = _stream(cameras, range(3), jitter_ns=0, skip={("cam2", 1)})
    sets = _run(sync, messages, flush=False)
    # cam2's frame 2 shows it has nothing for frame 1: no need to wait for the deadline.
    assert [s.cameras for s in sets] == [cameras, ("cam0", "cam1"), cameras]


def test_fewer_than_min_views_emits_nothing_and_counts_drops() -> None:
    cameras = _cameras(4)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=3))
    sets = _run(sync, _stream(cameras[:2], range(50)))
    assert sets == []
    stats = sync.stats
    assert stats.sets_emitted == 0
    assert stats.dropped_unmatched == 100
    assert stats.per_camera["cam0"].dropped == 50
    assert sync.pending == 0
    _assert_accounted(sync)


def test_faster_camera_joins_with_its_nearest_message() -> None:
    sync = ApproxTimeSync(SyncPolicy(cameras=("fast", "slow"), slop_ns=5 * MS, min_views=2))
    fast = [("fast", T0_NS + i * MS, ("fast", i)) for i in range(0, 40)]  # 1 kHz
    slow = [("slow", T0_NS + 20 * MS, ("slow", 20))]
    sets = _run(sync, sorted(fast + slow, key=lambda m: m[1]))
    assert len(sets) == 1
    assert sets[0].complete
    assert sets[0].members["slow"][0] - sets[0].members["fast"][0] in range(0, 5 * MS + 1)
    assert sync.stats.dropped_superseded + sync.stats.dropped_unmatched == 39


# --- order, duplicates, stale -------------------------------------------------------------------


def test_out_of_order_message_still_pending_is_used() -> None:
    cameras = _cameras(3)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS))
    messages = _stream(cameras, range(6), jitter_ns=0)
    # cam0 delivers frame 3 before frame 2, both before the others' frame 2.
    order = [m for m in messages if m[2][1] < 2]
    order += [("cam0", T0_NS + 3 * PERIOD_NS, ("cam0", 3)), ("cam0", T0_NS + 2 * PERIOD_NS, ("cam0", 2))]
    order += [m for m in messages if m[2][1] >= 2 and m[2] not in {("cam0", 2), ("cam0", 3)}]
    sets = _run(sync, order)
    assert [_frames(s) for s in sets] == [{f} for f in range(6)]
    assert all(s.complete for s in sets)
    assert sync.stats.reordered == 1
    assert sync.stats.per_camera["cam0"].reordered == 1


def test_message_older_than_last_set_is_stale() -> None:
    cameras = _cameras(2)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS))
    _run(sync, _stream(cameras, range(10), jitter_ns=0), flush=False)
    assert sync.horizon_ns == T0_NS + 9 * PERIOD_NS
    assert sync.push("cam1", T0_NS + 5 * PERIOD_NS, ("cam1", 5)) == []
    assert sync.stats.dropped_stale == 1
    assert sync.pending == 0


def test_duplicate_stamp_keeps_the_first() -> None:
    cameras = _cameras(2)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS))
    assert sync.push("cam0", T0_NS, "first") == []
    assert sync.push("cam0", T0_NS, "second") == []
    (synced,) = sync.push("cam1", T0_NS + MS, "other")
    assert synced.members["cam0"] == (T0_NS, "first")
    # The same stamp again after it was emitted is a duplicate too, not a new set.
    assert sync.push("cam0", T0_NS, "third") == []
    assert sync.flush() == []
    assert sync.stats.dropped_duplicate == 2
    _assert_accounted(sync)


def test_unknown_camera_is_counted_and_ignored() -> None:
    sync = ApproxTimeSync(SyncPolicy(cameras=("a", "b"), slop_ns=MS))
    assert sync.push("z", T0_NS, None) == []
    assert sync.stats.dropped_unknown_camera == 1
    assert "z" not in sync.stats.per_camera
    assert sync.clock_ns is None


def test_reset_forgets_pending_and_horizon() -> None:
    cameras = _cameras(2)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS))
    _run(sync, _stream(cameras, range(5), jitter_ns=0), flush=False)
    sync.push("cam0", T0_NS + 10 * PERIOD_NS, "pending")
    sync.reset()
    assert (sync.pending, sync.horizon_ns, sync.clock_ns) == (0, None, None)
    assert sync.stats.dropped_reset == 1
    # After a jump back in time (e.g. a looping bag) old stamps are usable again.
    sets = _run(sync, _stream(cameras, range(3), jitter_ns=0), flush=False)
    assert len(sets) == 3
    _assert_accounted(sync)


# --- bounded memory and cost --------------------------------------------------------------------


def test_flood_from_one_camera_stays_bounded() -> None:
    cameras = _cameras(4)
    policy = SyncPolicy(cameras=cameras, slop_ns=10 * MS, deadline_ns=100 * MS, max_queue=16)
    sync = ApproxTimeSync(policy)
    for i in range(20_000):  # 1 MHz of stamps: the deadline never passes within a queue's length
        sync.push("cam0", T0_NS + i * 1_000, i)
        assert sync.pending <= policy.max_queue
    assert sync.stats.dropped_overflow + sync.stats.dropped_unmatched + sync.stats.dropped_superseded >= 20_000 - 16
    # The other cameras still synchronise afterwards.
    start = T0_NS + 20_000 * 1_000 + 200 * MS
    sets = _run(sync, [(c, start + f * PERIOD_NS, (c, f)) for f in range(5) for c in cameras])
    assert len(sets) == 5
    assert all(s.complete for s in sets)
    _assert_accounted(sync)


@pytest.mark.parametrize("n_cameras", [2, 4, 8, 16])
def test_cost_per_message_is_linear_in_cameras(n_cameras: int) -> None:
    cameras = _cameras(n_cameras)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=1, max_queue=64))
    # Every third frame one camera is missing, so partial sets happen too.
    skip = {(cameras[f % n_cameras], f) for f in range(0, 200, 3)}
    messages = _stream(cameras, range(200), skip=skip)
    sets = _run(sync, messages)
    assert len(sets) == 200
    # Each decision looks at every queue twice; every push makes at most one
    # undecided pass, and every decision settles at least one message.
    assert sync.stats.work <= 4 * n_cameras * (len(messages) + 1)


def test_cost_ratio_between_2_and_16_cameras_is_linear() -> None:
    per_message = {}
    for n_cameras in (2, 16):
        cameras = _cameras(n_cameras)
        sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2))
        messages = _stream(cameras, range(100))
        _run(sync, messages)
        per_message[n_cameras] = sync.stats.work / len(messages)
    # 8x the cameras costs about 8x per message (a queue^(N-1) search would explode).
    assert 2 < per_message[16] / per_message[2] <= 8 * 1.5


# --- live node vs bag replay --------------------------------------------------------------------


def _arrivals(seed: int, max_latency_ns: int) -> list[tuple[int, Message]]:
    """Messages with arrival times: 4 cameras, dropped frames, one camera dead for a while."""
    rng = random.Random(seed)
    cameras = _cameras(4)
    skip = {(c, f) for c in cameras for f in range(120) if rng.random() < 0.1}
    skip |= {("cam2", f) for f in range(40, 80)}
    messages = _stream(cameras, range(120), seed=seed, skip=skip)
    arrivals = [(stamp + rng.randint(0, max_latency_ns), (camera, stamp, p)) for camera, stamp, p in messages]
    # Arrival order = stamp order (a bag written in receive order, replayed as recorded).
    arrivals.sort(key=lambda a: a[1][1])
    latest = 0
    for i, (arrival, message) in enumerate(arrivals):
        latest = max(latest, arrival)
        arrivals[i] = (latest, message)
    return arrivals


def _signature(sets: list[SyncedSet]) -> list[tuple[int, tuple]]:
    return [(s.stamp_ns, tuple(sorted(s.members.items()))) for s in sets]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_live_with_timer_polls_matches_bag_replay(seed: int) -> None:
    policy = SyncPolicy(cameras=_cameras(4), slop_ns=10 * MS, min_views=2, deadline_ns=60 * MS)
    arrivals = _arrivals(seed, max_latency_ns=policy.deadline_ns - policy.slop_ns)

    replay = ApproxTimeSync(policy)
    replay_sets = _run(replay, [message for _, message in arrivals])

    live = ApproxTimeSync(policy)
    live_sets: list[SyncedSet] = []
    timer_ns = arrivals[0][0]
    for arrival_ns, (camera, stamp_ns, payload) in arrivals:
        while timer_ns <= arrival_ns:  # a 5 ms timer calling poll(now) between messages
            live_sets.extend(live.poll(timer_ns))
            timer_ns += 5 * MS
        live_sets.extend(live.push(camera, stamp_ns, payload))
    for _ in range(40):  # the cameras stop; the timer keeps running
        live_sets.extend(live.poll(timer_ns))
        timer_ns += 5 * MS
    assert live.pending == 0

    assert _signature(live_sets) == _signature(replay_sets)
    assert len(replay_sets) > 100


# --- properties ---------------------------------------------------------------------------------

EVENT = st.one_of(
    st.tuples(st.just("push"), st.integers(0, 5), st.integers(0, 40)),
    st.tuples(st.just("poll"), st.just(0), st.integers(0, 80)),
)


@settings(max_examples=300, deadline=None)
@given(
    n_cameras=st.integers(1, 5),
    slop_ns=st.integers(0, 10),
    extra_deadline_ns=st.integers(0, 30),
    min_views_seed=st.integers(0, 10),
    max_queue=st.integers(1, 8),
    events=st.lists(EVENT, max_size=120),
)
def test_sets_are_within_slop_and_messages_emitted_once(
    n_cameras: int,
    slop_ns: int,
    extra_deadline_ns: int,
    min_views_seed: int,
    max_queue: int,
    events: list[tuple[str, int, int]],
) -> None:
    cameras = _cameras(n_cameras)
    policy = SyncPolicy(
        cameras=cameras,
        slop_ns=slop_ns,
        min_views=1 + min_views_seed % n_cameras,
        deadline_ns=slop_ns + extra_deadline_ns,
        max_queue=max_queue,
    )
    sync = ApproxTimeSync(policy)
    sets: list[SyncedSet] = []
    pushed: dict[int, tuple[str, int]] = {}
    for index, (kind, camera_index, value) in enumerate(events):
        if kind == "poll":
            sets.extend(sync.poll(value))
            continue
        camera = f"cam{camera_index}"  # indices past n_cameras are unknown cameras
        pushed[index] = (camera, value)
        sets.extend(sync.push(camera, value, index))
        assert sync.pending <= n_cameras * max_queue
    sets.extend(sync.flush())

    emitted = [payload for s in sets for _, payload in s.members.values()]
    assert len(emitted) == len(set(emitted)), "a message was emitted twice"
    for s in sets:
        stamps = [stamp for stamp, _ in s.members.values()]
        assert s.stamp_ns == min(stamps)
        assert max(stamps) - min(stamps) <= slop_ns
        assert len(s.members) >= policy.min_views
        assert s.complete == (len(s.members) == n_cameras)
        assert list(s.members) == [c for c in cameras if c in s.members]
        for camera, (stamp, payload) in s.members.items():
            assert pushed[payload] == (camera, stamp)
    assert [s.stamp_ns for s in sets] == sorted(s.stamp_ns for s in sets)
    assert sync.pending == 0
    stats = sync.stats
    assert stats.sets_emitted == len(sets)
    assert len(emitted) + stats.dropped == len(pushed)
    _assert_accounted(sync)


def test_set_policy_changes_slop_min_views_and_queue_bound_of_pending_messages() -> None:
    sync: ApproxTimeSync[str] = ApproxTimeSync(SyncPolicy(cameras=("a", "b", "c"), slop_ns=5, min_views=2,
                                                          deadline_ns=100))
    assert sync.push("a", 1000, "a0") == [] and sync.push("b", 1008, "b0") == []  # 8 apart: over the slop
    sync.set_policy(dataclasses.replace(sync.policy, slop_ns=10))
    (partial,) = sync.poll(1100)  # deadline passed: a and b now agree under the wider slop
    assert partial.cameras == ("a", "b") and partial.stamp_ns == 1000
    sync.set_policy(dataclasses.replace(sync.policy, min_views=3))
    sync.push("a", 2000, "a1")
    sync.push("b", 2001, "b1")
    assert sync.poll(2200) == [] and sync.stats.dropped_unmatched == 2  # two views are no longer enough
    for k in range(5):
        sync.push("a", 3000 + 20 * k, f"a{k}")  # apart by more than the slop, within the deadline
    sync.set_policy(dataclasses.replace(sync.policy, max_queue=2))
    assert sync.pending == 2 and sync.stats.dropped_overflow == 3
    _assert_accounted(sync)
    with pytest.raises(SyncPolicyError, match="cannot change the cameras"):
        sync.set_policy(dataclasses.replace(sync.policy, cameras=("a", "c", "b")))
