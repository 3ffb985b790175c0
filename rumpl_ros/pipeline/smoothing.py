"""Optional temporal smoothing of tracked skeletons: a One-Euro filter per track and joint (ROS-free).

The One-Euro filter (Casiez, Roussel and Vogel, CHI 2012) is a first-order
low-pass filter whose cut-off frequency rises with the speed of the signal:
still joints are smoothed strongly (little jitter), moving joints lightly
(little lag). For a sample ``x`` at time step ``dt`` seconds:

* ``alpha(f_c) = 1 / (1 + 1 / (2 pi f_c dt))``;
* speed ``dx = (x - x_prev_hat) / dt``, smoothed with ``alpha(d_cutoff_hz)`` into ``dx_hat``;
* ``f_c = min_cutoff_hz + beta * |dx_hat|``;
* ``x_hat = x_prev_hat + alpha(f_c) (x - x_prev_hat)``.

Here ``x`` is a 3D joint (metres) and ``|dx_hat|`` its speed (metres per second),
so the three coordinates of a joint share one cut-off. Stamps are integer
nanoseconds. A joint that is not valid in a set is left out (its output stays
invalid, nothing is invented) and its filter keeps its state; a joint unseen for
longer than ``reset_after_s`` restarts from its next sample. A person whose stamp
goes back, or moves on by more than ``reset_after_s`` (a time jump), is forgotten,
so nothing is smoothed across a jump; ``LiftingSession`` also calls
:meth:`SkeletonSmoother.reset` at a time jump the synchroniser declares.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rumpl_ros.skeleton import NUM_JOINTS
from rumpl_ros.types import Skeleton3D

from .errors import PipelineError

__all__ = ["OneEuroConfig", "OneEuroFilter", "SkeletonSmoother"]


@dataclass(frozen=True)
class OneEuroConfig:
    """Parameters of the One-Euro filter.

    Attributes:
        min_cutoff_hz: cut-off frequency of a still joint, Hz (lower: less jitter, more lag).
        beta: cut-off increase per unit speed, Hz per (m/s) (higher: less lag when moving).
        d_cutoff_hz: cut-off frequency of the speed estimate, Hz.
        reset_after_s: a joint not updated for longer than this restarts its filter, seconds.
    """

    min_cutoff_hz: float = 1.0
    beta: float = 1.5
    d_cutoff_hz: float = 1.0
    reset_after_s: float = 0.5

    def __post_init__(self) -> None:
        problems = [f"{name} must be > 0, got {getattr(self, name)}"
                    for name in ("min_cutoff_hz", "d_cutoff_hz", "reset_after_s") if not getattr(self, name) > 0]
        if not self.beta >= 0:
            problems.append(f"beta must be >= 0, got {self.beta}")
        if problems:
            raise PipelineError("OneEuroConfig: " + "; ".join(problems))


def _alpha(cutoff_hz: np.ndarray | float, dt_s: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + 1.0 / (2.0 * np.pi * cutoff_hz * dt_s))


class OneEuroFilter:
    """One-Euro filters for a fixed set of points, each of dimension ``D`` (see the module docstring).

    Args:
        shape: leading shape of the points, e.g. ``(17,)`` for the joints of one skeleton.
        dim: dimension of each point (3 for world positions).
        config: filter parameters.

    Example:
        >>> f = OneEuroFilter((1,), 1)
        >>> float(f(0, np.array([[1.0]]))[0, 0]), float(f(10**8, np.array([[2.0]]))[0, 0]) < 2.0
        (1.0, True)
    """

    def __init__(self, shape: tuple[int, ...], dim: int = 3, config: OneEuroConfig | None = None) -> None:
        self.config = config or OneEuroConfig()
        self.shape = tuple(shape)
        self.dim = int(dim)
        self._x = np.zeros((*self.shape, self.dim))
        self._dx = np.zeros((*self.shape, self.dim))
        self._t_ns = np.zeros(self.shape, dtype=np.int64)
        self._started = np.zeros(self.shape, dtype=bool)

    def reset(self) -> None:
        """Forget every point's state."""
        self._started[:] = False

    def __call__(self, stamp_ns: int, values: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
        """Filter one sample of every point.

        Args:
            stamp_ns: time of the sample, integer nanoseconds.
            values: (*shape, dim) the sample.
            valid: (*shape) bool, points present in this sample (default: finite ones).

        Returns:
            (*shape, dim) filtered values; NaN where not valid.
        """
        x = np.asarray(values, dtype=np.float64)
        if x.shape != (*self.shape, self.dim):
            raise ValueError(f"values: expected shape {(*self.shape, self.dim)}, got {x.shape}")
        ok = np.all(np.isfinite(x), axis=-1)
        if valid is not None:
            if np.shape(valid) != self.shape:
                raise ValueError(f"valid: expected shape {self.shape}, got {np.shape(valid)}")
            ok &= np.asarray(valid, dtype=bool)
        cfg = self.config
        stamp_ns = int(stamp_ns)
        dt = (stamp_ns - self._t_ns) * 1e-9
        restart = ok & (~self._started | (dt > cfg.reset_after_s) | (dt < 0))
        step = ok & ~restart & (dt > 0)
        if step.any():
            dts = dt[step][:, None]
            prev = self._x[step]
            dx = (x[step] - prev) / dts
            dx_hat = self._dx[step] + _alpha(cfg.d_cutoff_hz, dts) * (dx - self._dx[step])
            cutoff = cfg.min_cutoff_hz + cfg.beta * np.linalg.norm(dx_hat, axis=-1, keepdims=True)
            self._x[step] = prev + _alpha(cutoff, dts) * (x[step] - prev)
            self._dx[step] = dx_hat
            self._t_ns[step] = stamp_ns
        self._x[restart] = x[restart]
        self._dx[restart] = 0.0
        self._t_ns[restart] = stamp_ns
        self._started |= restart
        return np.where(ok[..., None], self._x, np.nan)


class SkeletonSmoother:
    """One-Euro filter of every tracked person's joints (``person_id >= 0``); untracked skeletons pass unchanged.

    Args:
        config: filter parameters; a person not seen for ``reset_after_s`` is forgotten.
    """

    def __init__(self, config: OneEuroConfig | None = None) -> None:
        self.config = config or OneEuroConfig()
        self._filters: dict[int, tuple[OneEuroFilter, int]] = {}

    def reset(self) -> None:
        """Forget every person."""
        self._filters = {}

    def set_config(self, config: OneEuroConfig) -> None:
        """New filter parameters, for the people being smoothed and those to come (their state is kept)."""
        self.config = config
        for filt, _seen in self._filters.values():
            filt.config = config

    def update(self, stamp_ns: int, skeletons: Sequence[Skeleton3D]) -> tuple[Skeleton3D, ...]:
        """Smooth one set's skeletons.

        Args:
            stamp_ns: stamp of the set, integer nanoseconds.
            skeletons: the set's skeletons, with their track ids.

        Returns:
            The skeletons in input order, ``joints_world_m`` smoothed for tracked ones
            (``valid``, ``confidence``, ``triangulated_world_m`` and ``covariance_world_m2``
            unchanged: the smoothed joint keeps the lifter's covariance of this set, no
            smaller for the averaging, since the filter's lag on a moving joint is an error
            the covariance does not model).
        """
        stamp_ns = int(stamp_ns)
        limit_ns = round(self.config.reset_after_s * 1e9)
        self._filters = {pid: (f, seen) for pid, (f, seen) in self._filters.items()
                         if 0 <= stamp_ns - seen <= limit_ns}
        out = []
        for sk in skeletons:
            if sk.person_id < 0:
                out.append(sk)
                continue
            filt = self._filters.get(sk.person_id, (None, 0))[0] or OneEuroFilter((NUM_JOINTS,), 3, self.config)
            self._filters[sk.person_id] = (filt, stamp_ns)
            joints = filt(stamp_ns, sk.joints_world_m, sk.valid)
            out.append(dataclasses.replace(sk, joints_world_m=joints))
        return tuple(out)
