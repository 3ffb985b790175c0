"""BVH (Biovision hierarchy) reader and forward kinematics.

Handles any hierarchy (the CMU MotionBuilder and 3dsMax conversions, the iClone CC_Base rig
with or without its extra ``RL_BoneRoot``), LF, CRLF or mixed line endings, any channel order,
and position channels on any joint. Positions stay in file units; conversion to metres and to
the project's world frame happens in :mod:`rumpl_ros.synth.motion`.

Conventions: a joint's position is its **origin**. Rotation channels compose in the listed
order, ``Zrotation Yrotation Xrotation`` -> ``Rz·Ry·Rx``. A joint's translation is its
``OFFSET`` plus its position channels (if any). ``End Site`` entries become extra joints
named ``"<parent>/End"`` without channels.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from .kinematics import KinematicTree, MotionFormatError, euler_to_matrix, forward_kinematics

__all__ = ["BvhData", "bvh_forward_kinematics", "read_bvh"]

_POSITION_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROTATION_CHANNELS = {"xrotation": "x", "yrotation": "y", "zrotation": "z"}


class BvhData(NamedTuple):
    """A parsed BVH file.

    Attributes:
        tree: hierarchy of ``J`` joints (end sites included, named ``"<parent>/End"``).
        offsets: ``(J, 3)`` joint offsets in the parent frame, file units.
        channels: per joint, its channel names in file order (lower case), ``()`` for end sites.
        channel_start: ``(J,)`` column of each joint's first channel in ``motion``.
        motion: ``(F, C)`` channel values per frame (degrees for rotations, file units for positions).
        frame_time_s: seconds per frame.
    """

    tree: KinematicTree
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_start: np.ndarray
    motion: np.ndarray
    frame_time_s: float

    @property
    def fps(self) -> float:
        """Frames per second (``1 / frame_time_s``)."""
        return 1.0 / self.frame_time_s

    @property
    def num_frames(self) -> int:
        """Number of frames ``F``."""
        return int(self.motion.shape[0])


def read_bvh(path: str | Path) -> BvhData:
    """Parse a BVH file.

    Raises:
        MotionFormatError: the file is malformed (message names the file and the problem).
        OSError: the file cannot be read.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8", errors="replace")
    head, sep, body = text.partition("MOTION")
    if not sep:
        raise MotionFormatError(f"{path}: no MOTION section")
    try:
        parsed = _parse_hierarchy(head.split())
    except (IndexError, ValueError) as exc:
        raise MotionFormatError(f"{path}: bad HIERARCHY section: {exc}") from None
    names, parents, offsets, channels = parsed
    motion, frame_time = _parse_motion(path, body, sum(len(c) for c in channels))
    starts = np.cumsum([0] + [len(c) for c in channels[:-1]])
    return BvhData(
        tree=KinematicTree(tuple(names), tuple(parents)),
        offsets=np.asarray(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        channel_start=starts.astype(np.int64),
        motion=motion,
        frame_time_s=frame_time,
    )


def _parse_hierarchy(
    tokens: list[str],
) -> tuple[list[str], list[int], list[list[float]], list[tuple[str, ...]]]:
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    stack: list[int] = []
    if not tokens or tokens[0].upper() != "HIERARCHY":
        raise ValueError("file does not start with HIERARCHY")
    i = 1
    while i < len(tokens):
        tok = tokens[i]
        key = tok.upper()
        if key in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            i += 2
        elif key == "END":  # "End Site"
            parent = stack[-1] if stack else -1
            names.append(f"{names[parent]}/End")
            parents.append(parent)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            i += 2
        elif tok == "{":
            stack.append(len(names) - 1)
            i += 1
        elif tok == "}":
            if not stack:
                raise ValueError("unbalanced '}'")
            stack.pop()
            i += 1
        elif key == "OFFSET":
            offsets[stack[-1]] = [float(tokens[i + 1]), float(tokens[i + 2]), float(tokens[i + 3])]
            i += 4
        elif key == "CHANNELS":
            n = int(tokens[i + 1])
            chans = tuple(t.lower() for t in tokens[i + 2 : i + 2 + n])
            unknown = [c for c in chans if c not in _POSITION_CHANNELS and c not in _ROTATION_CHANNELS]
            if unknown:
                raise ValueError(f"joint {names[stack[-1]]!r}: unknown channels {unknown}")
            channels[stack[-1]] = chans
            i += 2 + n
        else:
            raise ValueError(f"unexpected token {tok!r}")
    if stack:
        raise ValueError("unbalanced '{'")
    if not names:
        raise ValueError("no joints")
    return names, parents, offsets, channels


def _parse_motion(path: Path, body: str, num_channels: int) -> tuple[np.ndarray, float]:
    lines = body.lstrip().split("\n", 2)
    if len(lines) < 2 or not lines[0].strip().lower().startswith("frames:"):
        raise MotionFormatError(f"{path}: MOTION section lacks 'Frames:'")
    if not lines[1].strip().lower().startswith("frame time:"):
        raise MotionFormatError(f"{path}: MOTION section lacks 'Frame Time:'")
    try:
        num_frames = int(lines[0].split(":", 1)[1])
        frame_time = float(lines[1].split(":", 1)[1])
        values = np.array((lines[2] if len(lines) > 2 else "").split(), dtype=np.float64)
    except ValueError as exc:
        raise MotionFormatError(f"{path}: bad MOTION section: {exc}") from None
    if frame_time <= 0:
        raise MotionFormatError(f"{path}: frame time {frame_time} is not positive")
    if values.size != num_frames * num_channels:
        raise MotionFormatError(
            f"{path}: expected {num_frames} frames x {num_channels} channels = "
            f"{num_frames * num_channels} values, found {values.size}"
        )
    return values.reshape(num_frames, num_channels), frame_time


def bvh_forward_kinematics(data: BvhData, frames: slice | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of every joint of a BVH file (file units and axes).

    Args:
        data: the parsed file.
        frames: optional frame selection applied before kinematics (e.g. ``slice(1, None)``).

    Returns:
        ``(positions (F, J, 3), rotations (F, J, 3, 3))``.
    """
    motion = data.motion if frames is None else data.motion[frames]
    num_frames = motion.shape[0]
    num_joints = len(data.tree.names)
    local_rot = np.broadcast_to(np.eye(3), (num_frames, num_joints, 3, 3)).copy()
    local_off = np.broadcast_to(data.offsets, (num_frames, num_joints, 3)).copy()
    for j, chans in enumerate(data.channels):
        if not chans:
            continue
        cols = motion[:, data.channel_start[j] : data.channel_start[j] + len(chans)]
        rot_axes = "".join(_ROTATION_CHANNELS[c] for c in chans if c in _ROTATION_CHANNELS)
        rot_cols = [k for k, c in enumerate(chans) if c in _ROTATION_CHANNELS]
        if rot_axes:
            local_rot[:, j] = euler_to_matrix(cols[:, rot_cols], rot_axes)
        for k, c in enumerate(chans):
            if c in _POSITION_CHANNELS:
                local_off[:, j, _POSITION_CHANNELS[c]] += cols[:, k]
    return forward_kinematics(data.tree, local_rot, local_off)
