"""rumpl_ros.pipeline.tracking and .smoothing: stable ids over crossing paths, track life cycle, One-Euro filter."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from rumpl_ros.pipeline.errors import PipelineError
from rumpl_ros.pipeline.smoothing import OneEuroConfig, OneEuroFilter, SkeletonSmoother
from rumpl_ros.pipeline.tracking import Tracker, TrackerConfig, skeleton_distances
from rumpl_ros.types import Skeleton3D

PERIOD_NS = 33_333_333  # 30 Hz
T0_NS = 1_700_000_000 * 10**9

#: Joint offsets of an upright person from its pelvis (x forward, y left, z up), metres.
BODY_OFFSETS_M = np.array([
    [0.1, 0.0, 0.7], [0.08, 0.03, 0.73], [0.08, -0.03, 0.73], [0.0, 0.08, 0.7], [0.0, -0.08, 0.7],
    [0.0, 0.19, 0.48], [0.0, -0.19, 0.48], [0.02, 0.22, 0.18], [0.02, -0.22, 0.18], [0.06, 0.24, -0.06],
    [0.06, -0.24, -0.06], [0.0, 0.1, 0.0], [0.0, -0.1, 0.0], [0.02, 0.1, -0.42], [0.02, -0.1, -0.42],
    [0.0, 0.1, -0.84], [0.0, -0.1, -0.84],
])


def _skeleton(pelvis_xy: np.ndarray, rng: np.random.Generator, noise_m: float = 0.015,
              drop: float = 0.1) -> Skeleton3D:
    joints = BODY_OFFSETS_M + np.array([pelvis_xy[0], pelvis_xy[1], 0.92]) + rng.normal(0, noise_m, (17, 3))
    valid = rng.random(17) >= drop
    return Skeleton3D(np.where(valid[:, None], joints, np.nan), np.where(valid, 0.9, 0.0), valid)


def _crossing_paths(t_s: np.ndarray) -> np.ndarray:
    """(T, 4, 2) pelvis positions of four people walking through the room centre and back."""
    def walk(start, end, speed_mps, t0_s):
        start, end = np.asarray(start, float), np.asarray(end, float)
        length = np.linalg.norm(end - start)
        phase = (speed_mps * (t_s + t0_s) / length) % 2.0
        frac = np.where(phase <= 1.0, phase, 2.0 - phase)  # there and back
        return start + frac[:, None] * (end - start)

    return np.stack([
        walk((-3.0, 0.25), (3.0, 0.25), 1.2, 0.0),
        walk((3.0, -0.25), (-3.0, -0.25), 1.3, 3.8),
        walk((0.35, -3.0), (0.35, 3.0), 1.0, 3.0),
        walk((-0.35, 3.0), (-0.35, -3.0), 1.1, 2.7),
    ], axis=1)


def test_ids_survive_crossing_paths_without_switches() -> None:
    rng = np.random.default_rng(2024)
    frames = 600  # 20 s, 2,400 person-frames
    paths = _crossing_paths(np.arange(frames) * PERIOD_NS * 1e-9)
    gaps = np.linalg.norm(paths[:, :, None] - paths[:, None], axis=-1)[:, ~np.eye(4, dtype=bool)]
    assert 0.4 < gaps.min() < 0.5  # the people do come close: 520 pair-frames under 0.8 m
    assert (gaps < 0.8).sum() > 800
    passing = int(np.argmin(np.linalg.norm(paths[:, 0] - paths[:, 1], axis=-1)))
    occluded = {(f, 1) for f in range(passing - 6, passing + 6)}  # person 1 unseen for 12 frames passing person 0
    tracker = Tracker(TrackerConfig())
    seen: dict[int, list[int]] = {p: [] for p in range(4)}
    for f in range(frames):
        people = [p for p in range(4) if (f, p) not in occluded and rng.random() > 0.1]
        skeletons = [_skeleton(paths[f, p], rng) for p in people]
        clutter = rng.random() < 0.05
        if clutter:  # a one-frame false skeleton somewhere in the room, 1 m or more from everyone
            spot = rng.uniform(-3, 3, 2)
            while np.linalg.norm(paths[f] - spot, axis=-1).min() < 1.0:
                spot = rng.uniform(-3, 3, 2)
            skeletons.append(_skeleton(spot, rng))
        order = rng.permutation(len(skeletons))
        out = tracker.update(T0_NS + f * PERIOD_NS, [skeletons[i] for i in order])
        by_input = {int(i): out[k].person_id for k, i in enumerate(order)}
        for k, p in enumerate(people):
            if by_input[k] >= 0:
                seen[p].append(by_input[k])
        if clutter:
            assert by_input[len(skeletons) - 1] == -1
    switches = sum(int(np.count_nonzero(np.diff(ids))) for ids in seen.values())
    assert switches == 0
    assert sorted(ids[0] for ids in seen.values()) == [0, 1, 2, 3]
    assert tracker.counters["births"] == 4
    assert all(len(ids) > 0.85 * frames for ids in seen.values())


def _run(tracker: Tracker, frames: list[int], rng: np.random.Generator) -> list[int]:
    return [tracker.update(T0_NS + f * PERIOD_NS, [_skeleton(np.array([0.1 * f * PERIOD_NS * 1e-9, 0.0]), rng)])[0]
            .person_id for f in frames]


def test_birth_after_min_hits_consecutive_sets() -> None:
    ids = _run(Tracker(TrackerConfig(min_hits=3)), list(range(5)), np.random.default_rng(0))
    assert ids == [-1, -1, 0, 0, 0]
    assert _run(Tracker(TrackerConfig(min_hits=1)), [0], np.random.default_rng(0)) == [0]


def test_tentative_track_dies_at_its_first_miss() -> None:
    tracker = Tracker(TrackerConfig(min_hits=3))
    rng = np.random.default_rng(1)
    assert _run(tracker, [0, 1], rng) == [-1, -1]
    tracker.update(T0_NS + 2 * PERIOD_NS, [])
    assert tracker.tracks == ()
    assert _run(tracker, [3, 4, 5], rng) == [-1, -1, 0]


def test_confirmed_track_coasts_through_short_gaps_and_dies_after_max_misses() -> None:
    rng = np.random.default_rng(2)
    tracker = Tracker(TrackerConfig(min_hits=1, max_misses=5, max_coast_s=10.0))
    assert _run(tracker, [0, 1, 2], rng) == [0, 0, 0]
    tracker.update(T0_NS + 3 * PERIOD_NS, [])
    tracker.update(T0_NS + 4 * PERIOD_NS, [])
    assert _run(tracker, [5], rng) == [0]  # 2 misses: same person
    for f in range(6, 12):
        tracker.update(T0_NS + f * PERIOD_NS, [])
    assert tracker.tracks == ()  # 6 misses > max_misses
    assert _run(tracker, [12], rng) == [1]
    assert tracker.counters["deaths"] == 1


def test_confirmed_track_dies_after_max_coast_s() -> None:
    rng = np.random.default_rng(3)
    tracker = Tracker(TrackerConfig(min_hits=1, max_misses=100, max_coast_s=0.5))
    assert _run(tracker, [0, 1], rng) == [0, 0]
    tracker.update(T0_NS + 30 * PERIOD_NS, [])  # 1 s later
    assert tracker.tracks == ()


def test_stamp_going_back_clears_the_tracks() -> None:
    rng = np.random.default_rng(4)
    tracker = Tracker(TrackerConfig(min_hits=1))
    assert _run(tracker, [10, 11], rng) == [0, 0]
    assert _run(tracker, [0], rng) == [1]
    assert tracker.counters["time_jumps_back"] == 1


def test_constant_velocity_prediction_follows_a_walker() -> None:
    rng = np.random.default_rng(5)
    tracker = Tracker(TrackerConfig(min_hits=1))
    _run(tracker, list(range(20)), rng)
    (track,) = tracker.tracks
    assert track.velocity_mps[0] == pytest.approx(0.1, abs=0.05)
    assert np.linalg.norm(track.velocity_mps[1:]) < 0.05


def test_skeleton_distances_use_common_joints_only() -> None:
    a = np.zeros((1, 17, 3))
    a[0, :10] = np.nan
    b = np.ones((2, 17, 3))
    valid = np.ones((2, 17), dtype=bool)
    valid[1, 10:15] = False
    d = skeleton_distances(a, b, valid, min_common_joints=3)
    assert d[0, 0] == pytest.approx(np.sqrt(3))
    assert d[0, 1] == np.inf  # only 2 joints in common
    with pytest.raises(ValueError, match=r"expected \(T, 17, 3\)"):
        skeleton_distances(np.zeros((17, 3)), b, valid)


def test_tracker_config_is_validated() -> None:
    with pytest.raises(PipelineError, match=r"min_hits must be >= 1.*velocity_window_s must be > 0"):
        TrackerConfig(min_hits=0, velocity_window_s=0.0)


# ------------------------------------------------------------------ One-Euro smoothing
def _filter_1d(values: np.ndarray, config: OneEuroConfig) -> np.ndarray:
    f = OneEuroFilter((1,), 1, config)
    return np.array([f(T0_NS + k * PERIOD_NS, np.array([[v]]))[0, 0] for k, v in enumerate(values)])


def test_one_euro_reduces_jitter_of_a_still_joint() -> None:
    noisy = 1.0 + np.random.default_rng(6).normal(0, 0.01, 300)
    out = _filter_1d(noisy, OneEuroConfig())
    assert np.std(out[30:] - 1.0) < 0.4 * np.std(noisy[30:] - 1.0)


def test_one_euro_lags_little_on_a_ramp() -> None:
    t_s = np.arange(300) * PERIOD_NS * 1e-9
    ramp = 1.0 * t_s  # 1 m/s
    cfg = OneEuroConfig()
    lag = float(np.mean(ramp[150:] - _filter_1d(ramp, cfg)[150:]))
    fixed = float(np.mean(ramp[150:] - _filter_1d(ramp, OneEuroConfig(cfg.min_cutoff_hz, 0.0))[150:]))
    assert fixed == pytest.approx(1.0 / (2 * np.pi * cfg.min_cutoff_hz), rel=0.25)  # plain low-pass: v * tau
    assert 0 < lag < 0.5 * fixed


def test_smoother_filters_tracked_people_and_passes_the_rest() -> None:
    rng = np.random.default_rng(7)
    smoother = SkeletonSmoother(OneEuroConfig(reset_after_s=0.2))
    base = _skeleton(np.zeros(2), rng, noise_m=0.0, drop=0.0)
    jitter = []
    for k in range(60):
        noisy = Skeleton3D(base.joints_world_m + rng.normal(0, 0.01, (17, 3)), base.confidence, base.valid, 3)
        untracked = Skeleton3D(noisy.joints_world_m, base.confidence, base.valid, -1)
        tracked, passed = smoother.update(T0_NS + k * PERIOD_NS, [noisy, untracked])
        assert passed is untracked
        assert tracked.person_id == 3
        jitter.append(np.abs(tracked.joints_world_m - base.joints_world_m).mean())
    assert np.mean(jitter[20:]) < 0.5 * 0.01 * np.sqrt(2 / np.pi)
    hidden = Skeleton3D(base.joints_world_m, base.confidence, np.arange(17) >= 1, 3)
    (out,) = smoother.update(T0_NS + 60 * PERIOD_NS, [hidden])
    assert np.isnan(out.joints_world_m[0]).all() and np.isfinite(out.joints_world_m[1:]).all()
    shifted = Skeleton3D(base.joints_world_m + 1.0, base.confidence, base.valid, 3)
    (out,) = smoother.update(T0_NS + 90 * PERIOD_NS, [shifted])  # 1 s later: forgotten, restarts
    np.testing.assert_allclose(out.joints_world_m, shifted.joints_world_m)


def test_one_euro_checks_shapes_and_config() -> None:
    with pytest.raises(ValueError, match=r"values: expected shape \(17, 3\)"):
        OneEuroFilter((17,))(0, np.zeros((16, 3)))
    with pytest.raises(PipelineError, match="min_cutoff_hz must be > 0"):
        OneEuroConfig(min_cutoff_hz=0.0)


class _RestackingTracker(Tracker):
    """The tracker with the velocity fit of the past: every hit stacks the track's history anew (a reference)."""

    def _hit(self, track, stamp_ns, joints, valid) -> None:
        cfg = self.config
        if not isinstance(track.history, deque):
            stamps, then, _seen = track.history.arrays()
            track.history = deque((int(s), j.copy()) for s, j in zip(stamps, then, strict=True))
        observed = np.where(valid[:, None], joints, np.nan)
        window_ns = round(cfg.velocity_window_s * 1e9)
        while track.history and stamp_ns - track.history[0][0] > window_ns:
            track.history.popleft()
        if track.history:
            dt = (stamp_ns - np.array([h[0] for h in track.history], dtype=np.int64)) * 1e-9
            then = np.stack([h[1] for h in track.history])
            common = valid[None] & np.all(np.isfinite(then), axis=-1)
            n = common.sum(axis=1)
            use = (dt > 0) & (n > 0)
            if use.any():
                step = np.where(common[..., None], joints[None] - then, 0.0).sum(axis=1) / np.maximum(n, 1)[:, None]
                velocity = (step[use] * dt[use, None]).sum(axis=0) / float(np.sum(dt[use] ** 2))
                speed = float(np.linalg.norm(velocity))
                track.velocity = velocity * min(1.0, cfg.max_speed_mps / speed) if speed > 0 else velocity
        track.history.append((stamp_ns, observed))
        track.joints = np.where(valid[:, None], joints, track.predict(stamp_ns))
        track.last_hit_ns = stamp_ns
        track.hits += 1
        track.misses = 0
        self._confirm_if_ready(track)


@pytest.mark.parametrize("velocity_window_s", [0.3, 2.0])  # 2 s: a history longer than the first arrays
def test_incremental_history_gives_the_tracks_of_restacking(velocity_window_s: float) -> None:
    rng = np.random.default_rng(7)
    frames = 300
    paths = _crossing_paths(np.arange(frames) * PERIOD_NS * 1e-9)
    config = TrackerConfig(velocity_window_s=velocity_window_s)
    tracker, reference = Tracker(config), _RestackingTracker(config)
    stamp_ns = T0_NS
    for f in range(frames):
        stamp_ns += PERIOD_NS + int(rng.integers(-3_000_000, 3_000_000)) + (PERIOD_NS * 5 if f % 97 == 50 else 0)
        skeletons = [_skeleton(paths[f, p], rng, drop=0.3) for p in range(4) if rng.random() > 0.15]
        out, expected = tracker.update(stamp_ns, skeletons), reference.update(stamp_ns, skeletons)
        assert [s.person_id for s in out] == [s.person_id for s in expected]
        assert len(tracker.tracks) == len(reference.tracks)
        for got, want in zip(tracker.tracks, reference.tracks, strict=True):
            assert (got.person_id, got.last_hit_ns, got.hits, got.misses) == (
                want.person_id, want.last_hit_ns, want.hits, want.misses)
            np.testing.assert_array_equal(got.joints_world_m, want.joints_world_m)
            np.testing.assert_array_equal(got.velocity_mps, want.velocity_mps)
    assert tracker.counters == reference.counters
    assert tracker.counters["births"] >= 4
