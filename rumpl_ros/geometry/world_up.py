"""Which way is up in the user's world frame, and the lifter's gravity-aligned frame from it.

The lifter is trained in a world with +z up. Users' calibrations come in every convention
(z up, y up, camera 0's optical frame, a tilted robot ``map``), so the lifter works in its own
frame ("lifter frame"): rays, camera centres and projections are turned into it before the
network and the joints turned back (``Lifter.lift(..., world_to_lifter=Q)``).

``WorldUpEstimator`` says where up is in the world frame:

* configured (``world_up`` given): that vector; people are still watched, and a warning says
  when they disagree with it by more than ``disagree_warn_deg``;
* ``auto``: first the rig's (``rig_image_up``: cameras are rarely rolled, so their image x
  axes are level and their image-up axes point roughly up), then, once ``min_samples``
  people have been seen, what their triangulated skeletons say over the last ``window``
  samples: up is nearly perpendicular to every across-body axis (left minus right hip, left
  minus right shoulder: level whether a person stands straight or leans forward) and close
  to the hip-centre -> shoulder-centre direction. The estimate is the unit ``u`` that
  minimises ``mean((a . u)^2) - torso_weight * mean((t . u)^2)`` over the across axes ``a``
  and torso directions ``t`` (the smallest eigenvector of a 3 x 3 matrix): where people turn,
  the across axes fix up and a forward lean does not bias it; where they all face one way,
  the torso directions fix the remaining direction. The rig counts as ``rig_weight`` people:
  its cameras' image x axes as across axes, their image-up axes as torso directions, so a few
  people do not throw the estimate far from the rig's.
  Samples beyond ``outlier_deg`` of the estimate are left out and it is solved again.

``world_to_lifter`` is the rotation ``Q`` (``p_lifter = Q p_world``). With a configured up it is
the smallest rotation taking up to +z (the identity for ``(0, 0, 1)``, so a z-up world gives
exactly the z-up results); with ``auto`` its yaw is also fixed by the rig (the first camera's
horizontal viewing direction becomes +x), so the lifter's input does not depend on the world
frame's axes at all.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .camera import Camera

__all__ = ["WorldUpConfig", "WorldUpEstimator", "WorldUpStatus", "parse_world_up", "rotation_to_z_up"]

log = logging.getLogger("rumpl.world_up")

#: COCO-17 joints of the torso direction and the across-body axes (left, right).
_SHOULDERS = (5, 6)
_HIPS = (11, 12)


def parse_world_up(text: str | Sequence[float] | None) -> np.ndarray | None:
    """``"auto"`` / ``None`` / ``""`` -> None; ``"x,y,z"`` or three numbers -> the unit vector.

    Raises:
        ValueError: not three finite numbers, or a zero vector.
    """
    if text is None or (isinstance(text, str) and text.strip().lower() in ("", "auto")):
        return None
    if isinstance(text, str):
        try:
            values = [float(v) for v in text.replace(" ", "").split(",")]
        except ValueError:
            raise ValueError(f"world_up: {text!r} is not 'auto' or three numbers 'x,y,z'") from None
    else:
        values = [float(v) for v in text]
    vec = np.asarray(values, dtype=np.float64)
    if vec.shape != (3,) or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) < 1e-9:
        raise ValueError(f"world_up: {text!r} is not 'auto' or a non-zero vector 'x,y,z'")
    return vec / np.linalg.norm(vec)


def rotation_to_z_up(up: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation ``Q`` with ``Q up = +z`` (exactly the identity for ``up = (0, 0, 1)``)."""
    u = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(u, z)
    s, c = float(np.linalg.norm(axis)), float(u @ z)
    if s == 0.0:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])  # up or down: identity, or half a turn about x
    k = axis / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def _rig_yaw_axis(cameras: Sequence[Camera], up: np.ndarray) -> np.ndarray | None:
    """Unit horizontal direction of the first camera (by name) that looks or points sideways, or None."""
    for cam in sorted(cameras, key=lambda c: c.name):
        for axis in (cam.R[2], cam.R[0]):  # viewing direction, else the image's x axis
            flat = axis - (axis @ up) * up
            n = float(np.linalg.norm(flat))
            if n > 0.1:
                return flat / n
    return None


def rig_image_up(cameras: Sequence[Camera], image_up_weight: float = 0.2) -> np.ndarray | None:
    """The rig's idea of up (world frame, unit), or None without cameras.

    Cameras are rarely rolled, however far they pitch down: their image x axes are level, so
    up is nearly perpendicular to every camera's x axis and close to its image-up (``-y``
    optical) axis. The estimate is the unit ``u`` minimising ``mean((x . u)^2) -
    image_up_weight * mean((y_up . u)^2)`` (with one camera, or parallel x axes, the image-up
    decides), signed to agree with the mean image-up.
    """
    if not cameras:
        return None
    xs = np.array([c.R[0] for c in cameras])
    ups = -np.array([c.R[1] for c in cameras])
    m = xs.T @ xs / len(xs) - image_up_weight * (ups.T @ ups) / len(ups)
    u = np.linalg.eigh(m)[1][:, 0]
    mean_up = ups.mean(axis=0)
    return u * (1.0 if u @ mean_up >= 0 else -1.0)


@dataclass(frozen=True)
class WorldUpConfig:
    """Settings of ``WorldUpEstimator``.

    Attributes:
        up: the configured up vector in the world frame (unit), or None for ``auto``.
        window: most recent torso directions kept.
        min_samples: torso directions needed before the people's estimate replaces the rig's.
        outlier_deg: torso directions further than this from the estimate, and across axes further
            than this from level, are left out.
        torso_weight: weight of the torso directions against the across-body axes.
        rig_weight: the rig counts as this many people (its image x axes as across axes, its
            image-up axes as torso directions; 0: people only).
        report_change_deg: the estimate is logged when it moves by more than this.
        renew_deg: the lifter's frame follows the estimate when it moves by more than this.
        disagree_warn_deg: a configured up that disagrees with the people by more than this is warned about.
    """

    up: np.ndarray | None = None
    window: int = 600
    min_samples: int = 60
    outlier_deg: float = 30.0
    torso_weight: float = 0.2
    rig_weight: float = 150.0
    report_change_deg: float = 3.0
    renew_deg: float = 0.5
    disagree_warn_deg: float = 20.0

    def __post_init__(self) -> None:
        if self.window < 1 or self.min_samples < 1:
            raise ValueError("window and min_samples must be >= 1")


@dataclass(frozen=True)
class WorldUpStatus:
    """What the estimator says now (for logs, ``/diagnostics`` and reports).

    Attributes:
        up: the up vector in use, world frame (unit).
        source: ``"configured"``, ``"people"``, ``"cameras"`` (the rig's image-up) or ``"default"`` (+z).
        settled: the people's estimate is in use (``auto``) or the configured vector is (always settled).
        samples: torso directions kept.
        spread_deg: angular standard deviation of the kept directions about the estimate (NaN: none).
        people_up: the people's robust estimate (NaN until ``min_samples``).
        disagreement_deg: angle between the vector in use and the people's estimate (NaN until known).
    """

    up: np.ndarray
    source: str
    settled: bool
    samples: int
    spread_deg: float
    people_up: np.ndarray
    disagreement_deg: float

    def as_dict(self) -> dict[str, object]:
        return {"up": [round(float(v), 6) for v in self.up], "source": self.source, "settled": self.settled,
                "samples": self.samples, "spread_deg": round(self.spread_deg, 3),
                "people_up": [round(float(v), 6) for v in self.people_up],
                "disagreement_deg": round(self.disagreement_deg, 3)}


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(a @ b, -1.0, 1.0))))


class WorldUpEstimator:
    """Estimates (or checks) the world frame's up direction from the rig and the people seen.

    Args:
        config: settings (``config.up`` None: ``auto``).
        logger: where the estimate's changes and disagreements are reported.
    """

    #: The people's estimate is solved again once the directions added since the last solve are at least
    #: this fraction (1 / RESOLVE_FRACTION) of those kept; until the first estimate, at every addition.
    RESOLVE_FRACTION: ClassVar[int] = 20
    #: The same where ``config.up`` is given: the people's estimate then only checks it (``status``), so it is
    #: solved again once a quarter of the directions kept are new.
    CHECK_FRACTION: ClassVar[int] = 4

    def __init__(self, config: WorldUpConfig | None = None, logger: logging.Logger | None = None) -> None:
        self.config = config or WorldUpConfig()
        self.log = logger or log
        self._dirs: deque[np.ndarray] = deque(maxlen=self.config.window)  # torso directions
        self._across: deque[np.ndarray] = deque(maxlen=2 * self.config.window)  # across-body axes
        self._people: np.ndarray | None = None
        self._unsolved = 0  # torso directions added since the last solve
        self._rig: np.ndarray | None = None
        self._cameras: tuple[Camera, ...] = ()
        self._rig_across = np.zeros((3, 3))  # mean x x^T of the cameras' image x axes (level)
        self._rig_ups = np.zeros((3, 3))  # mean y y^T of their image-up axes
        self._reported: np.ndarray | None = None
        self._reported_source = ""
        self._warned = False
        self._q = np.eye(3)
        self._q_up: np.ndarray | None = None
        self._q_source = ""
        self._q_rig: tuple[int, ...] = ()

    # ------------------------------------------------------------------ inputs
    def set_cameras(self, cameras: Sequence[Camera]) -> None:
        """The rig (its image-up direction is the starting estimate under ``auto``)."""
        self._rig = rig_image_up(cameras)
        self._cameras = tuple(cameras)
        n = max(len(self._cameras), 1)
        self._rig_across = sum((np.outer(c.R[0], c.R[0]) for c in self._cameras), np.zeros((3, 3))) / n
        self._rig_ups = sum((np.outer(c.R[1], c.R[1]) for c in self._cameras), np.zeros((3, 3))) / n
        self._report()

    def add_skeletons(self, triangulated_world_m: np.ndarray) -> int:
        """Add the torso directions and across-body axes of (P, 17, 3) triangulated joints (world metres).

        Returns:
            How many torso directions were added (people with both hips and both shoulders
            triangulated, torso 0.2-1.2 m long).
        """
        pts = np.asarray(triangulated_world_m, dtype=np.float64).reshape(-1, 17, 3)
        shoulders, hips = pts[:, list(_SHOULDERS)], pts[:, list(_HIPS)]
        torso = shoulders.mean(axis=1) - hips.mean(axis=1)
        length = np.linalg.norm(torso, axis=-1)
        good = np.isfinite(length) & (length > 0.2) & (length < 1.2)  # metres: a human torso, not a ghost
        across = np.concatenate([shoulders[good, 0] - shoulders[good, 1], hips[good, 0] - hips[good, 1]])
        width = np.linalg.norm(across, axis=-1)
        wide = width > 0.1  # metres
        self._dirs.extend(torso[good] / length[good, None])
        self._across.extend(across[wide] / width[wide, None])
        self._unsolved += int(good.sum())
        fraction = self.RESOLVE_FRACTION if self.config.up is None else self.CHECK_FRACTION
        if self._unsolved and (self._people is None or self._unsolved >= len(self._dirs) // fraction):
            self._unsolved = 0
            self._people = self._solve()
            self._report()
        return int(good.sum())

    def _solve(self) -> np.ndarray | None:
        """The people's up (module docstring), or None until ``min_samples`` torso directions are in."""
        cfg = self.config
        if len(self._dirs) < cfg.min_samples:
            return None
        torso, across = np.asarray(self._dirs), np.asarray(self._across).reshape(-1, 3)
        up = torso.mean(axis=0)
        up /= np.linalg.norm(up)
        cos_gate, sin_gate = math.cos(math.radians(cfg.outlier_deg)), math.sin(math.radians(cfg.outlier_deg))
        for _ in range(3):
            t = torso[torso @ up >= cos_gate]
            a = across[np.abs(across @ up) <= sin_gate]
            if len(t) < cfg.min_samples // 2:
                return None
            m = -cfg.torso_weight * (t.T @ t + cfg.rig_weight * self._rig_ups) / (len(t) + cfg.rig_weight)
            m += (a.T @ a + cfg.rig_weight * self._rig_across) / (len(a) + cfg.rig_weight)
            vecs = np.linalg.eigh(m)[1]
            new = vecs[:, 0] * np.sign(vecs[:, 0] @ t.mean(axis=0) or 1.0)
            if _angle_deg(new, up) < 1e-6:
                break
            up = new
        return new

    # ------------------------------------------------------------------ outputs
    @property
    def up(self) -> np.ndarray:
        """The up vector in use, world frame (unit)."""
        return self._in_use()[0]

    def _in_use(self) -> tuple[np.ndarray, str, bool]:
        """(up, source, settled) of the vector in use (``status`` without its statistics)."""
        if self.config.up is not None:
            return np.asarray(self.config.up, dtype=np.float64), "configured", True
        if self._people is not None:
            return self._people, "people", True
        if self._rig is not None:
            return self._rig, "cameras", False
        return np.array([0.0, 0.0, 1.0]), "default", False

    def status(self) -> WorldUpStatus:
        cfg = self.config
        people = self._people if self._people is not None else np.full(3, np.nan)
        up, source, settled = self._in_use()
        spread = float("nan")  # of the torso directions about the estimate
        if self._dirs and self._people is not None:
            ang = np.degrees(np.arccos(np.clip(np.asarray(self._dirs) @ self._people, -1.0, 1.0)))
            ang = ang[ang <= cfg.outlier_deg]
            spread = float(np.sqrt(np.mean(ang**2))) if ang.size else float("nan")
        disagreement = _angle_deg(up, people) if self._people is not None else float("nan")
        return WorldUpStatus(up, source, settled, len(self._dirs), spread, people, disagreement)

    def world_to_lifter(self) -> np.ndarray:
        """(3, 3) ``Q``: world frame -> the lifter's frame (``p_lifter = Q p_world``; see the module docstring).

        Renewed when the up in use moves by more than ``renew_deg``, its source changes or the rig does,
        so the lifter's frame does not wobble with every new torso direction.
        """
        up, source, _ = self._in_use()
        rig = tuple(id(c) for c in self._cameras)
        if (self._q_up is None or source != self._q_source or rig != self._q_rig
                or _angle_deg(self._q_up, up) > self.config.renew_deg):
            self._q, self._q_up, self._q_source, self._q_rig = self._rotation(up), up, source, rig
        return self._q

    def _rotation(self, up: np.ndarray) -> np.ndarray:
        if self.config.up is not None:
            return rotation_to_z_up(up)
        x = _rig_yaw_axis(self._cameras, up)
        if x is None:
            return rotation_to_z_up(up)
        return np.stack([x, np.cross(up, x), up])

    def _report(self) -> None:
        """Log when the estimate settles or moves by more than ``report_change_deg``; warn on a disagreement."""
        cfg = self.config
        up, source, _ = self._in_use()
        moved = self._reported is None or _angle_deg(self._reported, up) > cfg.report_change_deg
        disagrees = (cfg.up is not None and not self._warned and self._people is not None
                     and _angle_deg(up, self._people) > cfg.disagree_warn_deg)
        if not (moved or source != self._reported_source or disagrees):
            return
        st = self.status()  # the statistics, only for the log lines
        if moved or st.source != self._reported_source:
            self.log.info("world up: (%.3f, %.3f, %.3f) in the world frame, from %s%s", *st.up, st.source,
                          f" ({st.samples} torso directions, spread {st.spread_deg:.1f} deg)"
                          if st.source == "people" else "")
            self._reported, self._reported_source = st.up, st.source
        if disagrees:
            self._warned = True
            self.log.warning("world_up (%.3f, %.3f, %.3f) disagrees by %.0f deg with the people seen, whose torsos "
                             "point along (%.3f, %.3f, %.3f); check world_up and the calibration's axes",
                             *cfg.up, st.disagreement_deg, *self._people)
