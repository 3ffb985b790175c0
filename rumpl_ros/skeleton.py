"""COCO-17 skeleton definition shared by every part of the package.

All keypoint arrays in the core are in COCO-17 order (index = position in
``COCO17_NAMES``). Left/right are the person's own left and right.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "COCO17_BONES",
    "COCO17_FLIP",
    "COCO17_LEFT_RIGHT_PAIRS",
    "COCO17_NAMES",
    "KPSTAR_INDICES",
    "NUM_JOINTS",
    "joint_index",
]

COCO17_NAMES: tuple[str, ...] = (
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
)
NUM_JOINTS = len(COCO17_NAMES)

COCO17_LEFT_RIGHT_PAIRS: tuple[tuple[int, int], ...] = (
    (1, 2),
    (3, 4),
    (5, 6),
    (7, 8),
    (9, 10),
    (11, 12),
    (13, 14),
    (15, 16),
)

#: Index permutation that mirrors a skeleton (left <-> right).
COCO17_FLIP: np.ndarray = np.arange(NUM_JOINTS)
for _l, _r in COCO17_LEFT_RIGHT_PAIRS:
    COCO17_FLIP[_l], COCO17_FLIP[_r] = _r, _l
COCO17_FLIP.setflags(write=False)

#: Bones for drawing (pairs of joint indices).
COCO17_BONES: tuple[tuple[int, int], ...] = (
    (0, 1),
    (0, 2),
    (1, 3),
    (2, 4),
    (5, 6),
    (5, 7),
    (7, 9),
    (6, 8),
    (8, 10),
    (5, 11),
    (6, 12),
    (11, 12),
    (11, 13),
    (13, 15),
    (12, 14),
    (14, 16),
)

#: KP*: shoulders, elbows, wrists, knees, ankles (2D/3D definitions agree across datasets).
KPSTAR_INDICES: tuple[int, ...] = (5, 6, 7, 8, 9, 10, 13, 14, 15, 16)


def joint_index(name: str) -> int:
    """Index of a COCO-17 joint by name, e.g. ``joint_index('left_wrist') == 9``."""
    try:
        return COCO17_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown COCO-17 joint {name!r}; known: {', '.join(COCO17_NAMES)}") from None
