"""Kinematic trees, Euler rotations and forward kinematics shared by the mocap parsers.

Everything is numpy and vectorised over frames: the only Python loop in forward
kinematics runs over joints (at most about 100), never over frames.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "KinematicTree",
    "MotionFormatError",
    "euler_to_matrix",
    "forward_kinematics",
    "rotation_x",
    "rotation_y",
    "rotation_z",
]


class MotionFormatError(ValueError):
    """A motion-capture file cannot be parsed or is inconsistent. The message names the file."""


class KinematicTree(NamedTuple):
    """A joint hierarchy in topological order (every parent before its children).

    Attributes:
        names: joint names, ``(J,)``.
        parents: parent index per joint, ``-1`` for the root, ``(J,)``; ``parents[j] < j``.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]

    def index(self, name: str) -> int:
        """Index of a joint by name (``KeyError`` naming the known joints if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"joint {name!r} not in skeleton ({len(self.names)} joints)") from None


def rotation_x(angle_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices about x, ``(...,) -> (..., 3, 3)`` (right-handed, column vectors)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(*np.shape(c), 3, 3)


def rotation_y(angle_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices about y, ``(...,) -> (..., 3, 3)``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(*np.shape(c), 3, 3)


def rotation_z(angle_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices about z, ``(...,) -> (..., 3, 3)``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(*np.shape(c), 3, 3)


_AXIS_ROTATION = {"x": rotation_x, "y": rotation_y, "z": rotation_z}


def euler_to_matrix(angles_deg: np.ndarray, axes: str) -> np.ndarray:
    """Compose axis rotations in the listed order: ``R = R_axes[0] · R_axes[1] · ...``.

    This is the BVH channel convention (``Zrotation Yrotation Xrotation`` -> ``Rz·Ry·Rx``,
    so x is applied to a vector first). The Acclaim ``rx ry rz`` dof order corresponds to
    ``axes="zyx"`` (``Rz·Ry·Rx``).

    Args:
        angles_deg: ``(..., len(axes))`` angles in degrees, in the order of ``axes``.
        axes: a string of ``x``/``y``/``z`` (any length from 0 to 3, repeats allowed).

    Returns:
        ``(..., 3, 3)`` rotation matrices.
    """
    angles = np.asarray(angles_deg, dtype=np.float64)
    if angles.shape[-1:] != (len(axes),):
        raise ValueError(f"angles of shape {angles.shape} do not match axes {axes!r}")
    out = np.broadcast_to(np.eye(3), (*angles.shape[:-1], 3, 3)).copy()
    rad = np.deg2rad(angles)
    for k, axis in enumerate(axes.lower()):
        out = out @ _AXIS_ROTATION[axis](rad[..., k])
    return out


def forward_kinematics(
    tree: KinematicTree,
    local_rotations: np.ndarray,
    local_offsets: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of every joint.

    ``R_world[j] = R_world[parent] · R_local[j]`` and
    ``p_world[j] = p_world[parent] + R_world[parent] · offset[j]`` (the root's offset is its
    world position). With ``parents[j] < j`` this is one pass over joints, vectorised over frames.

    Args:
        tree: the hierarchy, ``J`` joints.
        local_rotations: ``(F, J, 3, 3)`` joint rotations relative to the parent frame.
        local_offsets: ``(J, 3)`` or ``(F, J, 3)`` joint origins in the parent frame.

    Returns:
        ``(positions (F, J, 3), rotations (F, J, 3, 3))`` in the tree's world frame.
    """
    num_frames, num_joints = local_rotations.shape[:2]
    if local_rotations.shape[2:] != (3, 3) or num_joints != len(tree.parents):
        raise ValueError(f"local_rotations must be (F, {len(tree.parents)}, 3, 3), got {local_rotations.shape}")
    offsets = np.broadcast_to(local_offsets, (num_frames, num_joints, 3))
    positions = np.empty((num_frames, num_joints, 3))
    rotations = np.empty((num_frames, num_joints, 3, 3))
    for j, parent in enumerate(tree.parents):
        if parent < 0:
            positions[:, j] = offsets[:, j]
            rotations[:, j] = local_rotations[:, j]
        else:
            if parent >= j:
                raise ValueError(f"joint {tree.names[j]!r}: parent index {parent} is not before it")
            positions[:, j] = positions[:, parent] + np.einsum("fab,fb->fa", rotations[:, parent], offsets[:, j])
            rotations[:, j] = rotations[:, parent] @ local_rotations[:, j]
    return positions, rotations
