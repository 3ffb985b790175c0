"""Persistent 3D person tracks: stable ``person_id``s for the skeletons of successive sets (ROS-free).

Each set's skeletons are matched to the existing tracks by the Hungarian method
(``scipy.optimize.linear_sum_assignment``) on the mean 3D distance between a
skeleton's valid joints and the track's joints predicted to the set's stamp with
a constant-velocity model (one velocity per person, fitted to its recent hits).
Confirmed tracks are matched first, then tentative ones, so a spurious new track
cannot take a detection from an established person.

Life cycle (thresholds in ``TrackerConfig``):

* **birth**: an unmatched skeleton starts a *tentative* track; after ``min_hits``
  consecutive matched sets it is *confirmed* and gets the next ``person_id``
  (ids count up from 0 and are never reused);
* **coasting**: a confirmed track that misses a set keeps moving with its velocity;
* **death**: a tentative track dies at its first miss; a confirmed one after
  ``max_misses`` consecutive misses or ``max_coast_s`` without a match.

Skeletons of tentative tracks come out with ``person_id = -1`` (untracked).
Stamps are integer nanoseconds; a stamp earlier than the previous one (a bag
replay that loops) clears all tracks, with a warning; after a long gap forward the
tracks die of coasting (``max_coast_s``). ``LiftingSession`` resets the tracker
itself at a time jump the synchroniser declares (``docs/sync.md``). Method and
measured numbers: ``docs/multi-person.md``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from rumpl_ros.skeleton import NUM_JOINTS
from rumpl_ros.types import Skeleton3D

from .errors import PipelineError

__all__ = ["TrackState", "Tracker", "TrackerConfig", "skeleton_distances"]

_NO_MATCH = 1e9

log = logging.getLogger("rumpl.pipeline.tracking")


@dataclass(frozen=True)
class TrackerConfig:
    """Thresholds of ``Tracker``.

    Attributes:
        max_distance_m: a skeleton matches a track only when the mean distance
            of their common joints (track predicted to the set's stamp) is at most
            this, plus ``gate_growth_mps`` times the seconds since the track's last
            hit (the prediction grows less certain while a track coasts), metres.
        gate_growth_mps: widening of the gate while a track coasts, metres per second.
        min_common_joints: joints a skeleton and a track must share to be compared.
        min_hits: consecutive matched sets before a track is confirmed (1: at once).
        max_misses: consecutive missed sets after which a confirmed track dies.
        max_coast_s: a confirmed track dies when unmatched for longer than this, seconds.
        velocity_window_s: the velocity is fitted to the displacements from the hits of
            the last this many seconds (least squares through the newest hit), seconds.
        max_speed_mps: the velocity is clamped to this speed, metres per second.
    """

    max_distance_m: float = 0.3
    gate_growth_mps: float = 0.5
    min_common_joints: int = 3
    min_hits: int = 3
    max_misses: int = 30
    max_coast_s: float = 1.0
    velocity_window_s: float = 0.3
    max_speed_mps: float = 4.0

    def __post_init__(self) -> None:
        problems = []
        if not self.max_distance_m > 0:
            problems.append(f"max_distance_m must be > 0, got {self.max_distance_m}")
        if not self.gate_growth_mps >= 0:
            problems.append(f"gate_growth_mps must be >= 0, got {self.gate_growth_mps}")
        if self.min_common_joints < 1:
            problems.append(f"min_common_joints must be >= 1, got {self.min_common_joints}")
        if self.min_hits < 1:
            problems.append(f"min_hits must be >= 1, got {self.min_hits}")
        if self.max_misses < 0:
            problems.append(f"max_misses must be >= 0, got {self.max_misses}")
        if not self.max_coast_s >= 0:
            problems.append(f"max_coast_s must be >= 0, got {self.max_coast_s}")
        if not self.velocity_window_s > 0:
            problems.append(f"velocity_window_s must be > 0, got {self.velocity_window_s}")
        if not self.max_speed_mps >= 0:
            problems.append(f"max_speed_mps must be >= 0, got {self.max_speed_mps}")
        if problems:
            raise PipelineError("TrackerConfig: " + "; ".join(problems))


class TrackState(NamedTuple):
    """A snapshot of one track (``Tracker.tracks``).

    Attributes:
        person_id: the id, -1 while tentative.
        joints_world_m: (17, 3) last estimate, world metres (NaN for joints never seen).
        velocity_mps: (3,) body velocity, metres per second.
        last_hit_ns: stamp of the last matched set, nanoseconds.
        hits: consecutive matched sets (while tentative) or all matched sets (once confirmed).
        misses: consecutive missed sets.
    """

    person_id: int
    joints_world_m: np.ndarray
    velocity_mps: np.ndarray
    last_hit_ns: int
    hits: int
    misses: int


class _HitHistory:
    """A track's recent hits, oldest first, in arrays that grow in place: a hit appends a row, the
    window drops rows at the front, and the rows in use are read as one view (no re-stacking per hit)."""

    def __init__(self, capacity: int = 16) -> None:
        self._stamps_ns = np.zeros(capacity, dtype=np.int64)
        self._joints = np.zeros((capacity, NUM_JOINTS, 3))
        self._seen = np.zeros((capacity, NUM_JOINTS), dtype=bool)
        self._start = 0
        self._stop = 0

    def __len__(self) -> int:
        return self._stop - self._start

    def append(self, stamp_ns: int, observed: np.ndarray) -> None:
        """Add a hit: its stamp and (17, 3) joints, NaN where not seen."""
        if self._stop == len(self._stamps_ns):
            self._make_room()
        k = self._stop
        self._stamps_ns[k] = stamp_ns
        self._joints[k] = observed
        self._seen[k] = np.all(np.isfinite(observed), axis=-1)
        self._stop += 1

    def drop_older_than(self, oldest_ns: int) -> None:
        """Forget the hits stamped before ``oldest_ns``."""
        while self._start < self._stop and self._stamps_ns[self._start] < oldest_ns:
            self._start += 1

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(H,) stamps in nanoseconds, (H, 17, 3) joints (NaN where not seen), (H, 17) joints seen."""
        rows = slice(self._start, self._stop)
        return self._stamps_ns[rows], self._joints[rows], self._seen[rows]

    def _make_room(self) -> None:
        """Move the rows in use to the front, and double the arrays when they are more than half full."""
        size = len(self)
        grow = 2 if size > len(self._stamps_ns) // 2 else 1
        for name in ("_stamps_ns", "_joints", "_seen"):
            old = getattr(self, name)
            new = np.zeros((len(old) * grow, *old.shape[1:]), dtype=old.dtype) if grow > 1 else old
            new[:size] = old[self._start:self._stop]
            setattr(self, name, new)
        self._start, self._stop = 0, size


@dataclass
class _Track:
    joints: np.ndarray  # (17, 3), NaN where never seen
    velocity: np.ndarray  # (3,)
    last_hit_ns: int
    hits: int = 1
    misses: int = 0
    person_id: int = -1
    history: _HitHistory = field(default_factory=_HitHistory)  # recent hits

    def predict(self, stamp_ns: int) -> np.ndarray:
        return self.joints + self.velocity * ((stamp_ns - self.last_hit_ns) * 1e-9)


def skeleton_distances(
    predicted_world_m: np.ndarray, joints_world_m: np.ndarray, valid: np.ndarray, *, min_common_joints: int = 3
) -> np.ndarray:
    """Mean joint distance between every track prediction and every skeleton.

    Args:
        predicted_world_m: (T, 17, 3) track joints, metres (NaN where unknown).
        joints_world_m: (S, 17, 3) skeleton joints, metres.
        valid: (S, 17) bool, the skeletons' valid joints.
        min_common_joints: pairs sharing fewer joints get ``inf``.

    Returns:
        (T, S) mean Euclidean distance over the joints known to both, metres.
    """
    pred = np.asarray(predicted_world_m, dtype=np.float64)
    det = np.asarray(joints_world_m, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"predicted_world_m: expected (T, {NUM_JOINTS}, 3), got {pred.shape}")
    if det.ndim != 3 or det.shape[1:] != (NUM_JOINTS, 3) or np.shape(valid) != det.shape[:2]:
        raise ValueError(f"joints_world_m / valid: expected (S, {NUM_JOINTS}, 3) / (S, {NUM_JOINTS}), "
                         f"got {det.shape} / {np.shape(valid)}")
    d = np.linalg.norm(pred[:, None] - det[None], axis=-1)  # (T, S, J)
    both = np.isfinite(d) & np.asarray(valid, dtype=bool)[None]
    n = both.sum(axis=-1)
    mean = np.where(both, d, 0.0).sum(axis=-1) / np.maximum(n, 1)
    return np.where(n >= max(min_common_joints, 1), mean, np.inf)


class Tracker:
    """Assigns stable ``person_id``s to the skeletons of successive sets (see the module docstring).

    Args:
        config: thresholds.

    Example:
        >>> tracker = Tracker(TrackerConfig(min_hits=1))
        >>> sk = Skeleton3D(np.zeros((17, 3)), np.ones(17), np.ones(17, bool))
        >>> [s.person_id for s in tracker.update(0, [sk])]
        [0]
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._tracks: list[_Track] = []
        self._next_id = 0
        self._last_stamp_ns: int | None = None
        self.counters: Counter[str] = Counter()

    @property
    def tracks(self) -> tuple[TrackState, ...]:
        """The live tracks, confirmed and tentative."""
        return tuple(TrackState(t.person_id, t.joints.copy(), t.velocity.copy(), t.last_hit_ns, t.hits, t.misses)
                     for t in self._tracks)

    def reset(self) -> None:
        """Drop all tracks (ids keep counting up)."""
        self._tracks = []
        self._last_stamp_ns = None

    def predicted(self, stamp_ns: int) -> list[tuple[int, np.ndarray, float, np.ndarray]]:
        """The confirmed tracks predicted to ``stamp_ns``: ``(person_id, (17, 3) joints in world metres
        (NaN where never seen), seconds since the last hit, (3,) velocity in m/s)`` each (for
        ``single_view``'s ray association)."""
        if self._last_stamp_ns is not None and int(stamp_ns) < self._last_stamp_ns:
            return []  # (``update`` drops the tracks at a jump back)
        return [(t.person_id, t.predict(int(stamp_ns)), (int(stamp_ns) - t.last_hit_ns) * 1e-9, t.velocity.copy())
                for t in self._tracks if t.person_id >= 0]

    def update(self, stamp_ns: int, skeletons: Sequence[Skeleton3D],
               assigned: Mapping[int, int] | None = None) -> tuple[Skeleton3D, ...]:
        """Match one set's skeletons to the tracks and advance the tracks to ``stamp_ns``.

        Args:
            stamp_ns: stamp of the set, integer nanoseconds.
            skeletons: the set's skeletons (``person_id`` ignored).
            assigned: skeleton index -> ``person_id`` of a confirmed track that skeleton already
                belongs to (a one-view skeleton associated by its rays, ``single_view``): the pair is
                matched without the 3D gate; ids no longer alive are ignored (the skeleton is then
                matched like the others).

        Returns:
            The skeletons in input order with ``person_id`` set (-1 for tentative tracks); every other
            field (joints, covariance, views) is the skeleton's own.
        """
        stamp_ns = int(stamp_ns)
        if self._last_stamp_ns is not None and stamp_ns < self._last_stamp_ns:
            self.counters["time_jumps_back"] += 1
            log.warning("tracker: set stamp %.3f s is %.3f s before the previous one (a jump back in time): "
                        "%d track(s) dropped, new ones start", stamp_ns / 1e9,
                        (self._last_stamp_ns - stamp_ns) / 1e9, len(self._tracks))
            self.reset()
        self._last_stamp_ns = stamp_ns
        cfg = self.config
        s = len(skeletons)
        joints = np.stack([np.asarray(k.joints_world_m, dtype=np.float64) for k in skeletons]) if s else (
            np.zeros((0, NUM_JOINTS, 3)))
        valid = np.stack([np.asarray(k.valid, dtype=bool) for k in skeletons]) if s else np.zeros((0, NUM_JOINTS), bool)
        valid = valid & np.all(np.isfinite(joints), axis=-1)
        match: dict[int, int] = {}  # skeleton -> track index
        by_id = {t.person_id: i for i, t in enumerate(self._tracks) if t.person_id >= 0}
        for k, pid in (assigned or {}).items():
            ti = by_id.get(int(pid))
            if 0 <= int(k) < s and ti is not None and ti not in match.values() and valid[int(k)].any():
                match[int(k)] = ti
        free = [k for k in range(s) if k not in match]
        for stage in (True, False):  # confirmed tracks first, then tentative ones
            cand = [i for i, t in enumerate(self._tracks) if (t.person_id >= 0) == stage and i not in match.values()]
            if not cand or not free:
                continue
            pred = np.stack([self._tracks[i].predict(stamp_ns) for i in cand])
            cost = skeleton_distances(pred, joints[free], valid[free], min_common_joints=cfg.min_common_joints)
            coast_s = np.array([(stamp_ns - self._tracks[i].last_hit_ns) * 1e-9 for i in cand])
            gate = cfg.max_distance_m + cfg.gate_growth_mps * np.maximum(coast_s, 0.0)
            gated = np.where(cost <= gate[:, None], cost, _NO_MATCH)
            rows, cols = linear_sum_assignment(gated)
            taken = set()
            for r, c in zip(rows, cols, strict=True):
                if gated[r, c] < _NO_MATCH:
                    match[free[c]] = cand[r]
                    taken.add(free[c])
            free = [f for f in free if f not in taken]
        matched_tracks = set(match.values())
        ids: dict[int, int] = {}
        for k, ti in match.items():
            track = self._tracks[ti]
            self._hit(track, stamp_ns, joints[k], valid[k])
            ids[k] = track.person_id
        survivors = []
        for ti, t in enumerate(self._tracks):
            if ti not in matched_tracks:
                t.misses += 1
                coast_s = (stamp_ns - t.last_hit_ns) * 1e-9
                if t.person_id < 0 or t.misses > cfg.max_misses or coast_s > cfg.max_coast_s:
                    self.counters["deaths" if t.person_id >= 0 else "tentative_dropped"] += 1
                    continue
            survivors.append(t)
        self._tracks = survivors
        for k in free:
            observed = np.where(valid[k][:, None], joints[k], np.nan)
            t = _Track(observed, np.zeros(3), stamp_ns)
            t.history.append(stamp_ns, observed)
            self._confirm_if_ready(t)
            self._tracks.append(t)
            ids[k] = t.person_id
        return tuple(dataclasses.replace(sk, person_id=ids[k]) for k, sk in enumerate(skeletons))

    def _confirm_if_ready(self, track: _Track) -> None:
        if track.person_id < 0 and track.hits >= self.config.min_hits:
            track.person_id = self._next_id
            self._next_id += 1
            self.counters["births"] += 1

    def _hit(self, track: _Track, stamp_ns: int, joints: np.ndarray, valid: np.ndarray) -> None:
        """Fold a matched skeleton ((17, 3) joints, (17,) valid) into the track."""
        cfg = self.config
        observed = np.where(valid[:, None], joints, np.nan)
        track.history.drop_older_than(stamp_ns - round(cfg.velocity_window_s * 1e9))
        # v = sum(d_k dt_k) / sum(dt_k^2): the least-squares velocity through the newest hit, with d_k the mean
        # displacement of the joints seen both now and at hit k, dt_k seconds before.
        if len(track.history):
            stamps_ns, then, seen = track.history.arrays()  # (H,), (H, 17, 3), (H, 17)
            dt = (stamp_ns - stamps_ns) * 1e-9  # (H,)
            common = valid[None] & seen  # (H, 17)
            n = common.sum(axis=1)
            use = (dt > 0) & (n > 0)
            if use.any():
                step = np.where(common[..., None], joints[None] - then, 0.0).sum(axis=1) / np.maximum(n, 1)[:, None]
                velocity = (step[use] * dt[use, None]).sum(axis=0) / float(np.sum(dt[use] ** 2))
                speed = float(np.linalg.norm(velocity))
                track.velocity = velocity * min(1.0, cfg.max_speed_mps / speed) if speed > 0 else velocity
        track.history.append(stamp_ns, observed)
        track.joints = np.where(valid[:, None], joints, track.predict(stamp_ns))
        track.last_hit_ns = stamp_ns
        track.hits += 1
        track.misses = 0
        self._confirm_if_ready(track)
