"""Jumps of the stamps (a looping bag, a clock reset, a replay restarted): detected, logged once, counted, survived.

The synchroniser holds a message far behind (``SyncPolicy.jump_back_ns``) or ahead
(``jump_forward_ns``) of its clock as evidence and declares a jump when
``min_views`` cameras agree; the session then restarts tracks and smoothing. Real
objects throughout: the synchroniser, a ``LiftingSession`` with the shipped lifter
on a synthetic scene, ``replay_bag`` on a bag that loops, and the live node fed
by ``rumpl play``'s player over rclpy.
"""

from __future__ import annotations

import logging
import random
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rumpl_ros.pipeline.sync import ApproxTimeSync, SyncedSet, SyncPolicy, SyncPolicyError

MS = 1_000_000
S = 1_000_000_000
PERIOD_NS = 33_333_333  # 30 Hz
T0_NS = 1_700_000_000 * S
HOUR_NS = 3600 * S
SYNC_LOGGER = "rumpl.pipeline.sync"

Message = tuple[str, int, Any]  # camera, stamp_ns, payload


def _cameras(n: int) -> tuple[str, ...]:
    return tuple(f"cam{i}" for i in range(n))


def _stream(cameras: Iterable[str], frames: Iterable[int], *, start_ns: int = T0_NS, tag: str = "",
            jitter_ns: int = 3 * MS, seed: int = 0) -> list[Message]:
    """30 Hz frames of every camera from ``start_ns``, jittered, in stamp order; payload (tag, camera, frame)."""
    rng = random.Random(seed)
    messages = [(camera, start_ns + frame * PERIOD_NS + rng.randint(-jitter_ns, jitter_ns), (tag, camera, frame))
                for frame in frames for camera in cameras]
    return sorted(messages, key=lambda m: m[1])


def _run(sync: ApproxTimeSync, messages: Iterable[Message], *, flush: bool = True) -> list[SyncedSet]:
    out: list[SyncedSet] = []
    for camera, stamp_ns, payload in messages:
        out.extend(sync.push(camera, stamp_ns, payload))
    if flush:
        out.extend(sync.flush())
    return out


def _assert_accounted(sync: ApproxTimeSync) -> None:
    for name, counts in sync.stats.per_camera.items():
        assert counts.received == counts.emitted + counts.dropped + counts.pending, name


def _jump_warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records
            if r.name == SYNC_LOGGER and r.levelno == logging.WARNING and "time jump" in r.getMessage()]


def _frames_of(sets: list[SyncedSet], tag: str) -> list[int]:
    """Frame numbers of the sets whose members all carry ``tag``."""
    return [next(iter(s.members.values()))[1][2] for s in sets
            if all(payload[0] == tag for _, payload in s.members.values())]


# --- policy -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"jump_back_ns": 0}, "jump_back_ns must be >= 1"),
    ({"jump_forward_ns": -5}, "jump_forward_ns must be >= 1"),
    ({"jump_back_ns": 0.5}, "jump_back_ns must be an int"),
])
def test_policy_rejects_bad_jump_thresholds(kwargs: dict, match: str) -> None:
    with pytest.raises(SyncPolicyError, match=match):
        SyncPolicy(cameras=("a", "b"), slop_ns=5 * MS, **kwargs)


def test_default_thresholds_are_half_a_second_back_and_ten_seconds_forward() -> None:
    policy = SyncPolicy(cameras=("a",), slop_ns=0, min_views=1)
    assert (policy.jump_back_ns, policy.jump_forward_ns) == (S // 2, 10 * S)


# --- the synchroniser ---------------------------------------------------------------------------


def test_loop_ten_seconds_back_resumes_at_once_with_one_warning(caplog: pytest.LogCaptureFixture) -> None:
    """300 frames, then the same 300 stamps again (a 10 s bag played twice): every set of both loops."""
    caplog.set_level(logging.WARNING, logger=SYNC_LOGGER)
    cameras = _cameras(4)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2))
    sets = _run(sync, _stream(cameras, range(300), tag="one") + _stream(cameras, range(300), tag="two"))
    assert _frames_of(sets, "one") == list(range(300))
    assert _frames_of(sets, "two") == list(range(300))  # resumes at the loop's first frame
    assert all(s.complete for s in sets)
    assert [s.epoch for s in sets] == [0] * 300 + [1] * 300
    st_ = sync.stats
    assert st_.time_jumps == sync.time_jumps == 1
    assert st_.dropped == 0
    (warning,) = _jump_warnings(caplog)
    assert "time jump back" in warning and "(-9.9" in warning  # 299 frames back
    _assert_accounted(sync)


def test_every_later_loop_is_synchronised_too() -> None:
    cameras = _cameras(3)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2))
    loops = [_stream(cameras, range(60), tag=f"loop{k}", seed=k) for k in range(5)]
    sets = _run(sync, [m for loop in loops for m in loop])
    for k in range(5):
        assert _frames_of(sets, f"loop{k}") == list(range(60)), k
    assert sync.stats.time_jumps == 4
    assert sorted({s.epoch for s in sets}) == [0, 1, 2, 3, 4]


def test_forward_three_hours_then_back_are_both_handled(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger=SYNC_LOGGER)
    cameras = _cameras(4)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2))
    messages = (_stream(cameras, range(100), tag="before")
                + _stream(cameras, range(100, 200), start_ns=T0_NS + 3 * HOUR_NS, tag="ahead")
                + _stream(cameras, range(200, 300), tag="after"))
    sets = _run(sync, messages)
    assert _frames_of(sets, "before") == list(range(100))
    assert _frames_of(sets, "ahead") == list(range(100, 200))
    assert _frames_of(sets, "after") == list(range(200, 300))
    assert sync.stats.time_jumps == 2
    warnings = _jump_warnings(caplog)
    assert len(warnings) == 2
    assert "forward" in warnings[0] and "back" in warnings[1]
    _assert_accounted(sync)


def test_a_late_message_within_the_threshold_is_stale_not_a_jump(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger=SYNC_LOGGER)
    cameras = _cameras(2)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS))
    _run(sync, _stream(cameras, range(20), jitter_ns=0), flush=False)
    late_ns = T0_NS + 12 * PERIOD_NS  # 0.23 s behind the clock, behind the decided horizon
    assert sync.push("cam1", late_ns, ("late", "cam1", 12)) == []
    assert sync.stats.dropped_stale == 1
    assert sync.stats.time_jumps == 0
    assert _jump_warnings(caplog) == []
    sets = _run(sync, _stream(cameras, range(20, 30), jitter_ns=0))
    assert len(sets) == 10 and all(s.epoch == 0 for s in sets)
    _assert_accounted(sync)


def test_a_stalled_camera_delivering_its_backlog_is_stale_not_a_jump() -> None:
    """One camera's detector stalls for 1.5 s, then delivers its frames at once: its own stamps still move on."""
    cameras = _cameras(3)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2))
    messages = _stream(cameras, range(30), jitter_ns=0)
    stalled = _stream(("cam2",), range(30, 75), jitter_ns=0)
    others = _stream(("cam0", "cam1"), range(30, 75), jitter_ns=0)
    messages += others + stalled  # cam2's 45 frames arrive after the others' (up to 1.5 s late)
    messages += _stream(cameras, range(75, 100), jitter_ns=0)
    sets = _run(sync, messages)
    st_ = sync.stats
    assert st_.time_jumps == 0
    assert st_.sets_emitted == 100  # every instant: full before and after, partial during the stall
    assert st_.per_camera["cam2"].dropped >= 40  # stale; the last few still join their undecided sets
    assert [s.complete for s in sets[75:]] == [True] * 25
    _assert_accounted(sync)


def test_one_camera_whose_clock_alone_jumps_back_resets_nothing() -> None:
    cameras = _cameras(3)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2))
    messages = []
    for camera, stamp_ns, payload in _stream(cameras, range(100), jitter_ns=0):
        if camera == "cam2" and payload[2] >= 10:  # cam2's clock goes back 10 s, the others carry on
            stamp_ns -= 10 * S
        messages.append((camera, stamp_ns, payload))
    sets = _run(sync, messages)
    assert sync.stats.time_jumps == 0
    assert sync.clock_ns is not None and sync.clock_ns >= T0_NS + 99 * PERIOD_NS
    assert len({s.stamp_ns for s in sets}) == 100  # every instant of the good cameras
    assert sync.pending == 0
    _assert_accounted(sync)


def test_one_camera_three_hours_ahead_does_not_take_the_clock() -> None:
    cameras = _cameras(3)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2, max_queue=8))
    messages = []
    for camera, stamp_ns, payload in _stream(cameras, range(100), jitter_ns=0):
        if camera == "cam2" and payload[2] >= 50:
            stamp_ns += 3 * HOUR_NS
        messages.append((camera, stamp_ns, payload))
    sets = _run(sync, messages, flush=False)
    assert sync.stats.time_jumps == 0
    assert sync.clock_ns == T0_NS + 99 * PERIOD_NS
    assert sync.stats.per_camera["cam2"].pending == 8  # cam2's held evidence is bounded by max_queue
    assert len(sets) >= 95  # the last few wait for their deadline
    sets += sync.flush()
    assert len(sets) == 100 and all(set(s.cameras) >= {"cam0", "cam1"} for s in sets)
    assert sync.pending == 0
    _assert_accounted(sync)


def test_a_message_from_before_the_jump_delivered_after_it_is_dropped() -> None:
    cameras = _cameras(3)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=2))
    first = _stream(cameras, range(60), tag="one", jitter_ns=0)
    second = _stream(cameras, range(60), tag="two", jitter_ns=0)
    straggler = first.pop()  # cam2's last frame of the first loop arrives after the second loop began
    sets = _run(sync, first + second[:2] + [straggler] + second[2:])
    assert sync.stats.time_jumps == 1
    assert _frames_of(sets, "two") == list(range(60))
    assert straggler[2] not in [p for s in sets for _, p in s.members.values()]
    _assert_accounted(sync)


def test_single_camera_jumps_with_min_views_one() -> None:
    sync = ApproxTimeSync(SyncPolicy(cameras=("solo",), slop_ns=0, min_views=1))
    sets = _run(sync, _stream(("solo",), range(40), tag="a") + _stream(("solo",), range(40), tag="b"))
    assert (_frames_of(sets, "a"), _frames_of(sets, "b")) == (list(range(40)), list(range(40)))
    assert sync.stats.time_jumps == 1


def test_unconfirmed_evidence_is_dropped_at_flush_and_reset() -> None:
    cameras = _cameras(2)
    sync = ApproxTimeSync(SyncPolicy(cameras=cameras, slop_ns=10 * MS))
    _run(sync, _stream(cameras, range(30), jitter_ns=0), flush=False)
    sync.push("cam0", T0_NS - 10 * S, "alone")
    assert sync.pending == 1 and sync.stats.per_camera["cam0"].pending == 1
    sync.flush()
    assert (sync.pending, sync.stats.dropped_stale, sync.stats.time_jumps) == (0, 1, 0)
    sync.push("cam0", T0_NS - 10 * S, "again")
    sync.reset()
    assert (sync.pending, sync.stats.dropped_reset) == (0, 1)
    _assert_accounted(sync)


SEGMENT_NS = (T0_NS, T0_NS - 10 * S, T0_NS + 3 * HOUR_NS)
EVENT = st.one_of(
    st.tuples(st.just("push"), st.integers(0, 4), st.integers(0, 2), st.integers(0, 40)),
    st.tuples(st.just("poll"), st.just(0), st.integers(0, 2), st.integers(0, 40)),
)


@settings(max_examples=200, deadline=None)
@given(n_cameras=st.integers(1, 4), min_views_seed=st.integers(0, 10), max_queue=st.integers(1, 6),
       events=st.lists(EVENT, max_size=100))
def test_invariants_hold_across_any_jumps(n_cameras: int, min_views_seed: int, max_queue: int,
                                          events: list[tuple[str, int, int, int]]) -> None:
    """Stamps from three timelines (now, 10 s back, 3 h ahead) in any order, 20 ms steps, polls between."""
    cameras = _cameras(n_cameras)
    policy = SyncPolicy(cameras=cameras, slop_ns=10 * MS, min_views=1 + min_views_seed % n_cameras,
                        deadline_ns=100 * MS, max_queue=max_queue)
    sync = ApproxTimeSync(policy)
    sets: list[SyncedSet] = []
    pushed: dict[int, tuple[str, int]] = {}
    for index, (kind, camera_index, segment, value) in enumerate(events):
        stamp_ns = SEGMENT_NS[segment] + value * 20 * MS
        if kind == "poll":
            sets.extend(sync.poll(stamp_ns))
            continue
        camera = f"cam{camera_index}"
        pushed[index] = (camera, stamp_ns)
        sets.extend(sync.push(camera, stamp_ns, index))
        assert sync.pending <= 2 * n_cameras * max_queue
    sets.extend(sync.flush())
    emitted = [payload for s in sets for _, payload in s.members.values()]
    assert len(emitted) == len(set(emitted)), "a message was emitted twice"
    for s in sets:
        stamps = [stamp for stamp, _ in s.members.values()]
        assert s.stamp_ns == min(stamps) and max(stamps) - min(stamps) <= policy.slop_ns
        assert len(s.members) >= policy.min_views
        for camera, (stamp, payload) in s.members.items():
            assert pushed[payload] == (camera, stamp)
    assert [s.epoch for s in sets] == sorted(s.epoch for s in sets)
    for epoch in {s.epoch for s in sets}:
        stamps = [s.stamp_ns for s in sets if s.epoch == epoch]
        assert stamps == sorted(stamps)
    assert sync.pending == 0
    assert sync.stats.time_jumps >= (sets[-1].epoch if sets else 0)
    _assert_accounted(sync)


# --- tracker ------------------------------------------------------------------------------------


def test_tracker_alone_drops_its_tracks_at_a_stamp_that_goes_back(caplog: pytest.LogCaptureFixture) -> None:
    from rumpl_ros.pipeline.tracking import Tracker, TrackerConfig
    from rumpl_ros.types import Skeleton3D

    caplog.set_level(logging.WARNING, logger="rumpl.pipeline.tracking")
    tracker = Tracker(TrackerConfig(min_hits=1))
    sk = Skeleton3D(np.zeros((17, 3)), np.ones(17), np.ones(17, bool))
    ids = [tracker.update(T0_NS + k * PERIOD_NS, [sk])[0].person_id for k in range(5)]
    ids += [tracker.update(T0_NS + k * PERIOD_NS, [sk])[0].person_id for k in range(5)]
    assert ids == [0] * 5 + [1] * 5  # a new track after the jump; ids are never reused
    assert tracker.counters["time_jumps_back"] == 1
    assert sum("jump back in time" in r.getMessage() for r in caplog.records) == 1


# --- a lifting session --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scene() -> Any:
    from rumpl_ros.bag.synthetic import SyntheticBagConfig, builtin_motion, synthesize_scene

    return synthesize_scene(SyntheticBagConfig(frames=300, cameras=3, seed=4), motions=[builtin_motion(305)])


@pytest.fixture(scope="module")
def lifter(lifter_model_path: Path) -> Any:
    from rumpl_ros.model.runtime import Lifter

    return Lifter(lifter_model_path)


def _scene_messages(scene: Any) -> list[tuple[int, str, Any]]:
    """(receive time, camera, keypoints_cloud message) of every published keypoint message, in receive order."""
    from msg_adapters import RosbagsTypes, detections2d_to_keypoints_cloud, make_typestore
    from rumpl_ros.types import Detections2D

    factory = RosbagsTypes(make_typestore())
    out = []
    for f in range(scene.published.shape[0]):
        for v, cam in enumerate(scene.cameras):
            if not scene.published[f, v]:
                continue
            det = Detections2D(int(scene.camera_stamps_ns[f, v]), cam.frame_id, scene.pixels[f, v][None],
                               scene.confidence[f, v][None])
            out.append((int(scene.receive_ns[f, v]), cam.name, detections2d_to_keypoints_cloud(det, factory)))
    return sorted(out, key=lambda m: m[0])


def _split_at_jumps(frames: list) -> list[list]:
    """Frames cut where their stamp goes back."""
    parts: list[list] = [[]]
    for frame in frames:
        if parts[-1] and frame.stamp_ns < parts[-1][-1].stamp_ns:
            parts.append([])
        parts[-1].append(frame)
    return parts


def test_session_lifts_the_second_loop_with_new_tracks(scene: Any, lifter: Any,
                                                       caplog: pytest.LogCaptureFixture) -> None:
    """Live-like: 300 frames, then the same 300 frames with the same stamps 10 s later, a 10 ms poll timer."""
    from rumpl_ros.pipeline.diagnostics import session_report
    from rumpl_ros.pipeline.lifting import PipelineConfig
    from rumpl_ros.pipeline.session import CameraSource, LiftingSession, SessionConfig
    from rumpl_ros.pipeline.smoothing import OneEuroConfig
    from rumpl_ros.pipeline.tracking import TrackerConfig

    caplog.set_level(logging.WARNING, logger="rumpl")
    sources = [CameraSource(c.name, "keypoints_cloud", c, False, c.frame_id) for c in scene.cameras]
    config = SessionConfig(pipeline=PipelineConfig(tracking=TrackerConfig(min_hits=3), smoothing=OneEuroConfig(),
                                                   world_up=(0.0, 0.0, 1.0)))
    session = LiftingSession(sources, lifter, config)
    messages = _scene_messages(scene)
    loop_ns = messages[-1][0] - messages[0][0] + PERIOD_NS  # the receive clock runs on; the stamps go back
    frames = []
    timer_ns = messages[0][0]
    for receive_ns, camera, msg in messages + [(r + loop_ns, c, m) for r, c, m in messages]:
        while timer_ns <= receive_ns:
            offset = session.stamp_clock_offset_ns()
            if offset is not None:
                frames += session.poll(timer_ns - offset)
            timer_ns += 10 * MS
        frames += session.on_keypoints(camera, msg, receive_ns=receive_ns)
    for _ in range(30):  # the cameras stop, the timer runs on
        frames += session.poll(timer_ns - session.stamp_clock_offset_ns())
        timer_ns += 10 * MS
    first, second = _split_at_jumps(frames)
    assert len(first) >= 295 and len(second) >= 295, (len(first), len(second))
    assert sum(bool(f.skeletons) for f in second) >= 295
    ids_first = {s.person_id for f in first for s in f.skeletons}
    ids_second = {s.person_id for f in second for s in f.skeletons}
    assert ids_first == {-1, 0} and ids_second == {-1, 1}  # a new track after the jump, ids count on
    assert [s.person_id for f in second[:4] for s in f.skeletons][:3] == [-1, -1, 1]
    for f in frames:
        for s in f.skeletons:
            assert np.all(np.isfinite(s.joints_world_m[s.valid]))
    # The same input from a fresh tracker and smoother: the same skeletons as the first loop.
    by_stamp = {f.stamp_ns: f for f in first}
    same = [(by_stamp[f.stamp_ns], f) for f in second if f.stamp_ns in by_stamp and f.skeletons
            and by_stamp[f.stamp_ns].skeletons and by_stamp[f.stamp_ns].cameras == f.cameras]
    assert len(same) >= 290
    for a, b in same:
        np.testing.assert_allclose(a.skeletons[0].joints_world_m[a.skeletons[0].valid],
                                   b.skeletons[0].joints_world_m[b.skeletons[0].valid], atol=1e-6)
    assert session.sync.stats.time_jumps == 1
    assert len(_jump_warnings(caplog)) == 1
    assert not [r for r in caplog.records if r.name == "rumpl.pipeline.tracking"]  # the session reset it first
    (sync_status,) = [r for r in session_report(session, timer_ns) if r.name.endswith("synchroniser")]
    assert ("time_jumps", "1") in sync_status.values
    assert "1 time jump" in sync_status.message


# --- bag replay and the live node ---------------------------------------------------------------


def _looped_bag(source: Path, out: Path, passes: int) -> Path:
    """``source`` written ``passes`` times one after the other, bytes unchanged (a recording of a looping player)."""
    from msg_adapters import make_typestore
    from rumpl_ros.bag import BagReader
    from rumpl_ros.bag.writer import LATCHED, RELIABLE, BagWriter

    with BagReader(source) as reader, BagWriter(out, make_typestore(), overwrite=True) as bag:
        for name, t in reader.topics.items():
            bag.add_topic(name, t.msgtype, qos=LATCHED if name == "/tf_static" else RELIABLE,
                          msgdef=t.msgdef or None, rihs01=t.digest or None)
        messages = list(reader.messages())
        span_ns = messages[-1].log_time_ns - messages[0].log_time_ns + PERIOD_NS
        for k in range(passes):
            for m in messages:
                if k == 0 or m.topic != "/tf_static":
                    bag.write_raw(m.topic, m.log_time_ns + k * span_ns, m.raw)
    return out


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rumpl_ros.bag.synthetic import SyntheticBagConfig, builtin_motion, synthesize_scene, write_scene_bag

    path = tmp_path_factory.mktemp("bags") / "small.mcap"
    write_scene_bag(synthesize_scene(SyntheticBagConfig(frames=40, cameras=3), motions=[builtin_motion(45)]), path)
    return path


def test_replay_of_a_bag_whose_stamps_repeat_lifts_both_halves(small_bag: Path, tmp_path: Path,
                                                                lifter: Any) -> None:
    from rumpl_ros.bag.replay import replay_bag
    from rumpl_ros.pipeline.lifting import PipelineConfig
    from rumpl_ros.pipeline.session import SessionConfig

    config = SessionConfig(pipeline=PipelineConfig(world_up=(0.0, 0.0, 1.0)))  # no up estimate carried over
    once = replay_bag(small_bag, lifter, config=config)
    twice = replay_bag(_looped_bag(small_bag, tmp_path / "looped.mcap", 2), lifter, config=config)
    first, second = _split_at_jumps(twice.frames)
    assert len(once.frames) >= 38
    assert [f.stamp_ns for f in first] == [f.stamp_ns for f in once.frames]
    assert [f.stamp_ns for f in second] == [f.stamp_ns for f in once.frames]
    for a, b in zip(once.frames, second, strict=True):
        assert len(a.skeletons) == len(b.skeletons) == 1
        np.testing.assert_allclose(a.skeletons[0].joints_world_m, b.skeletons[0].joints_world_m, atol=1e-6)
    assert twice.counters["messages_dropped"] == 2 * once.counters["messages_dropped"]


def test_live_node_lifts_every_pass_of_a_looping_player(rclpy_context: Any, small_bag: Path, tmp_path: Path,
                                                        lifter_model_path: Path) -> None:
    """``rumpl play --loop --loops 3`` into the lifter node over rclpy: every pass gives skeletons."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from rumpl_ros.bag.live import BagPlayer, spinning
    from rumpl_ros.bag.reader import BagReader
    from rumpl_ros.bag.replay import bag_cameras, discover_cameras
    from rumpl_ros.geometry import save_cameras_yaml
    from rumpl_ros.node import LifterNode
    from rumpl_ros.pipeline.diagnostics import session_report

    class CapturingNode(LifterNode):
        def __init__(self, **kwargs: Any) -> None:
            self.captured: list[Any] = []
            super().__init__(**kwargs)

        def _publish(self, frames: list) -> None:
            self.captured.extend(frames)
            super()._publish(frames)

    calibration = tmp_path / "rig.yaml"
    save_cameras_yaml(list(bag_cameras(small_bag).values()), calibration)
    with BagReader(small_bag) as reader:
        cams = discover_cameras(reader.topics)
    params = [Parameter("cameras", value=[c.name for c in cams]), Parameter("calibration_file", value=str(calibration)),
              Parameter("model_path", value=str(lifter_model_path)), Parameter("keypoints_qos", value="reliable"),
              Parameter("diagnostics_period_s", value=0.0), Parameter("sync.deadline_s", value=0.5)]
    for c in cams:
        params += [Parameter(f"{c.name}.keypoints_topic", value=c.keypoints_topics[0]),
                   Parameter(f"{c.name}.format", value=c.format),
                   Parameter(f"{c.name}.camera_info_topic", value=c.camera_info_topic)]
    node = CapturingNode(context=rclpy_context, parameter_overrides=params)
    io = rclpy.create_node("rumpl_test_loop_player", context=rclpy_context)
    player = BagPlayer(io, small_bag, rate=1.0)
    node_ex, io_ex = SingleThreadedExecutor(context=rclpy_context), SingleThreadedExecutor(context=rclpy_context)
    node_ex.add_node(node)
    io_ex.add_node(io)
    try:
        with spinning(node_ex), spinning(io_ex):
            assert player.wait_for_subscribers([t.name for t in player.topics if "/cam" in t.name], 10.0) == []
            player.play(loop=True, loops=3)
            time.sleep(1.0)
        passes = _split_at_jumps(node.captured)
        jumps = node.session.sync.stats.time_jumps
        report = session_report(node.session, node.get_clock().now().nanoseconds)
    finally:
        node.destroy_node()
        io.destroy_node()
    assert jumps == 2
    assert len(passes) == 3
    for k, frames in enumerate(passes):
        assert sum(bool(f.skeletons) for f in frames) >= 30, (k, len(frames))
    (sync_status,) = [r for r in report if r.name.endswith("synchroniser")]
    assert ("time_jumps", "2") in sync_status.values
