"""COCO-17 skeleton definition shared by every part of the package.

All keypoint arrays in the core are in COCO-17 order (index = position in
``COCO17_NAMES``). Left/right are the person's own left and right.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BLAZEPOSE33_NAMES",
    "BLAZEPOSE33_TO_COCO17",
    "BODY25B_NAMES",
    "BODY25B_TO_COCO17",
    "BODY25_NAMES",
    "BODY25_TO_COCO17",
    "COCO17_BONES",
    "COCO17_FLIP",
    "COCO17_LEFT_RIGHT_PAIRS",
    "COCO17_NAMES",
    "COCO18_NAMES",
    "COCO18_TO_COCO17",
    "KPSTAR_INDICES",
    "NUM_JOINTS",
    "SOURCE_FORMATS",
    "joint_index",
    "source_format_indices",
    "to_coco17",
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

#: The face keypoints: nose, eyes, ears (synthetic ones are fixed offsets in the head frame).
FACE_INDICES: tuple[int, ...] = (0, 1, 2, 3, 4)

#: KP*: shoulders, elbows, wrists, knees, ankles (2D/3D definitions agree across datasets).
KPSTAR_INDICES: tuple[int, ...] = (5, 6, 7, 8, 9, 10, 13, 14, 15, 16)


def joint_index(name: str) -> int:
    """Index of a COCO-17 joint by name, e.g. ``joint_index('left_wrist') == 9``."""
    try:
        return COCO17_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown COCO-17 joint {name!r}; known: {', '.join(COCO17_NAMES)}") from None


# --------------------------------------------------------------------------- other skeleton formats
# Each ``*_TO_COCO17`` array has 17 entries: entry ``i`` is the index, in the source
# format, of COCO-17 joint ``i``, so ``coco = src[..., MAP, :]``.


def _index_map(names: tuple[str, ...]) -> np.ndarray:
    arr = np.array([names.index(n) for n in COCO17_NAMES], dtype=np.intp)
    arr.setflags(write=False)
    return arr


#: OpenPose BODY_25 keypoint names (index order); 19-24 are the feet.
BODY25_NAMES: tuple[str, ...] = (
    "nose",
    "neck",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "mid_hip",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_eye",
    "left_eye",
    "right_ear",
    "left_ear",
    "left_big_toe",
    "left_small_toe",
    "left_heel",
    "right_big_toe",
    "right_small_toe",
    "right_heel",
)

#: OpenPose BODY_25B names: 0-16 are COCO-17 in COCO order.
BODY25B_NAMES: tuple[str, ...] = (
    *COCO17_NAMES,
    "upper_neck",
    "head_top",
    "left_big_toe",
    "left_small_toe",
    "left_heel",
    "right_big_toe",
    "right_small_toe",
    "right_heel",
)

#: OpenPose COCO-18 (also ROS4HRI ``hri_msgs/Skeleton2D``) names.
COCO18_NAMES: tuple[str, ...] = (
    "nose",
    "neck",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
)

#: MediaPipe BlazePose (33 landmarks) names.
BLAZEPOSE33_NAMES: tuple[str, ...] = (
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
)

#: BODY_25 -> COCO-17: (0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11).
BODY25_TO_COCO17: np.ndarray = _index_map(BODY25_NAMES)
#: BODY_25B -> COCO-17: the identity on 0-16.
BODY25B_TO_COCO17: np.ndarray = _index_map(BODY25B_NAMES)
#: COCO-18 / hri_msgs -> COCO-17: (0, 14, 15, 16, 17, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10).
COCO18_TO_COCO17: np.ndarray = _index_map(COCO18_NAMES)
#: BlazePose-33 -> COCO-17: (0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28).
BLAZEPOSE33_TO_COCO17: np.ndarray = _index_map(BLAZEPOSE33_NAMES)

_COCO17_IDENTITY = np.arange(NUM_JOINTS, dtype=np.intp)
_COCO17_IDENTITY.setflags(write=False)

#: Canonical source-format name -> (number of source joints, index map into COCO-17).
SOURCE_FORMATS: dict[str, tuple[int, np.ndarray]] = {
    "coco17": (NUM_JOINTS, _COCO17_IDENTITY),
    "body25": (len(BODY25_NAMES), BODY25_TO_COCO17),
    "body25b": (len(BODY25B_NAMES), BODY25B_TO_COCO17),
    "coco18": (len(COCO18_NAMES), COCO18_TO_COCO17),
    "blazepose33": (len(BLAZEPOSE33_NAMES), BLAZEPOSE33_TO_COCO17),
}

_ALIASES = {
    "coco": "coco17",
    "openposebody25": "body25",
    "openposebody25b": "body25b",
    "openposecoco": "coco18",
    "openposecoco18": "coco18",
    "hri": "coco18",
    "hrimsgs": "coco18",
    "blazepose": "blazepose33",
    "mediapipe": "blazepose33",
    "mediapipepose": "blazepose33",
}


def source_format_indices(source_format: str) -> tuple[int, np.ndarray]:
    """``(J_src, index map)`` for a source format name.

    Names are matched ignoring case, ``_``, ``-`` and spaces: ``coco17``,
    ``body25`` (``BODY_25``), ``body25b`` (``BODY_25B``), ``coco18`` (also
    ``openpose_coco``, ``hri_msgs``), ``blazepose33`` (also ``mediapipe``).
    """
    key = "".join(ch for ch in str(source_format).lower() if ch.isalnum())
    key = _ALIASES.get(key, key)
    if key not in SOURCE_FORMATS:
        raise KeyError(f"unknown skeleton format {source_format!r}; known: {', '.join(SOURCE_FORMATS)}")
    return SOURCE_FORMATS[key]


def to_coco17(
    points: np.ndarray, confidence: np.ndarray | None, source_format: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """Reorder keypoints of another skeleton format into COCO-17.

    Args:
        points: (..., J_src, C) keypoints (any trailing coordinate size C, e.g. 2
            for pixels, 3 for 3D points).
        confidence: (..., J_src) per-keypoint confidence, or None.
        source_format: see :func:`source_format_indices`.

    Returns:
        points17: (..., 17, C) copy in COCO-17 order.
        confidence17: (..., 17) copy, or None when ``confidence`` is None.

    Raises:
        KeyError: unknown format. ValueError: ``J_src`` does not match the format.
    """
    n_src, index = source_format_indices(source_format)
    pts = np.asarray(points)
    if pts.ndim < 2 or pts.shape[-2] != n_src:
        raise ValueError(f"points: expected shape (..., {n_src}, C) for {source_format!r}, got {pts.shape}")
    out = pts[..., index, :]
    if confidence is None:
        return out, None
    conf = np.asarray(confidence)
    if conf.shape != pts.shape[:-1]:
        raise ValueError(f"confidence: expected shape {pts.shape[:-1]}, got {conf.shape}")
    return out, conf[..., index]
