"""COCO-17 definition and mappings from other skeleton formats."""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.skeleton import (
    BLAZEPOSE33_NAMES,
    BLAZEPOSE33_TO_COCO17,
    BODY25_NAMES,
    BODY25_TO_COCO17,
    BODY25B_NAMES,
    BODY25B_TO_COCO17,
    COCO17_FLIP,
    COCO17_NAMES,
    COCO18_NAMES,
    COCO18_TO_COCO17,
    NUM_JOINTS,
    joint_index,
    to_coco17,
)


def test_index_maps_match_the_documented_orders() -> None:
    assert BODY25_TO_COCO17.tolist() == [0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11]
    assert BODY25B_TO_COCO17.tolist() == list(range(17))
    assert COCO18_TO_COCO17.tolist() == [0, 14, 15, 16, 17, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10]
    assert BLAZEPOSE33_TO_COCO17.tolist() == [0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28]


@pytest.mark.parametrize(
    ("fmt", "n_src"), [("BODY_25", 25), ("body25b", 25), ("openpose_coco", 18), ("mediapipe", 33), ("coco17", 17)]
)
def test_to_coco17_batched_shapes(fmt: str, n_src: int) -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(3, 4, n_src, 2))
    conf = rng.uniform(size=(3, 4, n_src))
    p17, c17 = to_coco17(pts, conf, fmt)
    assert p17.shape == (3, 4, NUM_JOINTS, 2)
    assert c17 is not None and c17.shape == (3, 4, NUM_JOINTS)
    assert to_coco17(pts[0, 0], None, fmt)[1] is None


def test_body25_left_wrist_lands_on_coco_left_wrist() -> None:
    pts = np.zeros((25, 2))
    pts[7] = (7.0, 7.0)  # BODY_25 LWrist
    pts[9] = (9.0, 9.0)  # BODY_25 RHip
    p17, _ = to_coco17(pts, None, "body_25")
    np.testing.assert_array_equal(p17[joint_index("left_wrist")], (7.0, 7.0))
    np.testing.assert_array_equal(p17[joint_index("right_hip")], (9.0, 9.0))


@pytest.mark.parametrize(
    ("names", "mapping"),
    [
        (BODY25_NAMES, BODY25_TO_COCO17),
        (BODY25B_NAMES, BODY25B_TO_COCO17),
        (COCO18_NAMES, COCO18_TO_COCO17),
        (BLAZEPOSE33_NAMES, BLAZEPOSE33_TO_COCO17),
    ],
)
def test_mappings_pick_same_named_joints(names: tuple[str, ...], mapping: np.ndarray) -> None:
    assert tuple(names[i] for i in mapping) == COCO17_NAMES
    # Mirroring commutes with the mapping: the source's own left/right pairs are used.
    flipped = [names[i] for i in mapping[COCO17_FLIP]]
    assert flipped == [COCO17_NAMES[i] for i in COCO17_FLIP]


def test_to_coco17_errors() -> None:
    with pytest.raises(KeyError, match="unknown skeleton format"):
        to_coco17(np.zeros((17, 2)), None, "h36m")
    with pytest.raises(ValueError, match=r"\(\.\.\., 25, C\)"):
        to_coco17(np.zeros((18, 2)), None, "body25")
    with pytest.raises(ValueError, match="confidence"):
        to_coco17(np.zeros((18, 2)), np.zeros(17), "coco18")


def test_joint_index_unknown() -> None:
    with pytest.raises(KeyError, match="unknown COCO-17 joint"):
        joint_index("left_toe")
