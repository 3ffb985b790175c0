"""rumpl_ros.evaluation.multi_person on hand-checked cases."""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.evaluation.multi_person import (
    LIMB_BONES,
    AssociationCounts,
    association_counts,
    average_precision,
    id_switches,
    match_people,
    pairwise_mpjpe_m,
    pcp,
    person_scores,
)


def _person(x: float, y: float = 0.0) -> np.ndarray:
    """(17, 3) a fixed, roughly human joint layout standing at (x, y)."""
    base = np.random.default_rng(0).uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 1.7], (17, 3))
    return base + np.array([x, y, 0.0])


def _people(*xs: float) -> np.ndarray:
    return np.stack([_person(x) for x in xs])


def test_limb_bones_are_the_eight_coco_limbs() -> None:
    assert len(LIMB_BONES) == 8
    assert (5, 7) in LIMB_BONES and (13, 15) in LIMB_BONES and (5, 6) not in LIMB_BONES


def test_pairwise_mpjpe_uses_shared_joints_only() -> None:
    gt = _people(0.0)
    pred = gt + np.array([0.1, 0.0, 0.0])
    pred[0, :5] = np.nan
    pred[0, 5] += [0.0, 0.0, 1.7]  # one joint 1.7 m further up: sqrt(0.1^2 + 1.7^2)
    d = pairwise_mpjpe_m(pred, gt)
    assert d.shape == (1, 1)
    assert d[0, 0] == pytest.approx((11 * 0.1 + np.hypot(0.1, 1.7)) / 12)
    assert pairwise_mpjpe_m(np.full((1, 17, 3), np.nan), gt)[0, 0] == np.inf


def test_matching_is_one_to_one_and_gated() -> None:
    gt = _people(0.0, 2.0, 4.0)
    pred = _people(4.05, 0.02, 9.0)  # third prediction is nowhere near anyone
    m = match_people(pred, gt, max_distance_m=0.5)
    assert sorted(zip(m.pred_index.tolist(), m.gt_index.tolist(), strict=True)) == [(0, 2), (1, 0)]
    assert sorted(m.mpjpe_mm.tolist()) == pytest.approx([20.0, 50.0])
    assert len(match_people(np.zeros((0, 17, 3)), gt).pred_index) == 0


def test_perfect_predictions_score_full_marks() -> None:
    gt = [_people(0.0, 2.0), _people(0.1, 2.1, 4.0)]
    scores = [np.array([0.9, 0.8]), np.array([0.7, 0.6, 0.5])]
    ap = average_precision(gt, scores, gt)
    assert ap == {"ap25": 100.0, "ap50": 100.0, "ap100": 100.0, "ap150": 100.0}
    assert pcp(gt, gt) == 100.0
    ids = [[0, 1], [0, 1, 2]]
    assert id_switches(gt, ids, gt, ids) == (0, 5)


def test_pcp_counts_each_limb_against_half_its_length() -> None:
    gt = np.zeros((1, 17, 3))
    gt[0, :, 2] = np.arange(17) * 0.4  # every bone (a, b) is 0.4 x |b - a| m long
    gt[0, :, 0] = 5.0
    pred = gt.copy()
    # left forearm (7, 9) is 0.8 m: a 0.45 m error at the wrist alone is a mean of 0.225 <= 0.4: correct
    pred[0, 9, 0] += 0.45
    # right shin (14, 16) is 0.8 m: 0.9 m at the ankle and 0.0 at the knee: mean 0.45 > 0.4: wrong
    pred[0, 16, 0] += 0.9
    # left thigh: the prediction lacks the knee: wrong (and the left shin too)
    pred[0, 13] = np.nan
    assert pcp([pred], [gt], max_distance_m=1.0) == pytest.approx(100.0 * 5 / 8)
    # an unmatched ground-truth person's limbs all count as wrong
    assert pcp([gt], [np.concatenate([gt, gt + np.array([0.0, 5.0, 0.0])])]) == pytest.approx(50.0)


def test_prediction_120_mm_off_counts_for_ap150_but_not_ap100() -> None:
    gt = _people(0.0)
    pred = gt + np.array([0.12, 0.0, 0.0])
    ap = average_precision([pred], [np.array([0.9])], [gt])
    assert ap == {"ap25": 0.0, "ap50": 0.0, "ap100": 0.0, "ap150": 100.0}


def test_false_positive_lowers_ap() -> None:
    gt = _people(0.0, 2.0)
    # best-scored prediction is a false positive: precision 0, 1/2, 2/3 at ranks 1-3
    pred = np.concatenate([_people(6.0), gt])
    ap = average_precision([pred], [np.array([0.9, 0.8, 0.7])], [gt], thresholds_mm=(50,))
    assert ap["ap50"] == pytest.approx(100.0 * (0.5 * 2 / 3 + 0.5 * 2 / 3))
    # scored last, it costs nothing: the curve reaches full recall at precision 1 first
    ap = average_precision([pred], [np.array([0.1, 0.8, 0.7])], [gt], thresholds_mm=(50,))
    assert ap["ap50"] == pytest.approx(100.0)
    # a duplicate of a found person is a false positive too: AP = 0.5 * 1 + 0.5 * 2/3
    dup = np.concatenate([gt[:1], gt[:1] + 0.01, gt[1:]])
    ap = average_precision([dup], [np.array([0.9, 0.8, 0.7])], [gt], thresholds_mm=(50,))
    assert ap["ap50"] == pytest.approx(100.0 * (0.5 + 0.5 * 2 / 3))


def test_missed_person_caps_recall() -> None:
    gt = _people(0.0, 2.0)
    ap = average_precision([gt[:1]], [np.array([0.9])], [gt], thresholds_mm=(100,))
    assert ap["ap100"] == pytest.approx(50.0)
    assert np.isnan(average_precision([np.zeros((0, 17, 3))], [np.zeros(0)], [np.zeros((0, 17, 3))])["ap100"])


def test_person_scores_are_mean_valid_confidence() -> None:
    conf = np.array([[0.5] * 10 + [1.0] * 7, [0.0] * 17])
    valid = np.ones((2, 17), dtype=bool)
    valid[0, 10:] = False
    assert person_scores(conf, valid).tolist() == pytest.approx([0.5, 0.0])
    assert person_scores(conf)[0] == pytest.approx((5.0 + 7.0) / 17)


def test_association_precision_recall_on_a_hand_example() -> None:
    # truth: person A in cams a, b, c; person B in cams a, b; cam c detection 1 is a false detection
    gt = [{"a": 0, "b": 1, "c": 0}, {"a": 1, "b": 0}]
    # prediction: A without cam c, and B wrongly joined by the false detection c/1
    pred = [{"a": 0, "b": 1}, [("a", 1), ("b", 0), ("c", 1)]]
    c = association_counts(pred, gt)
    # gt pairs: A: ab, ac, bc; B: ab -> 4. predicted: ab (ok), ab (ok), a1-c1, b0-c1 -> 4, 2 correct
    assert c == AssociationCounts(2, 4, 4)
    assert (c.precision, c.recall, c.f1) == pytest.approx((0.5, 0.5, 0.5))
    total = c + association_counts(gt, gt)
    assert total == AssociationCounts(6, 8, 8)
    assert association_counts(gt, gt).f1 == 1.0
    assert np.isnan(AssociationCounts().precision)


def test_swapped_ids_mid_sequence_are_two_switches() -> None:
    gt = _people(0.0, 2.0)
    frames = [gt] * 6
    gt_ids = [["A", "B"]] * 6
    ids = [[0, 1]] * 3 + [[1, 0]] * 3  # the tracker swaps the two people at frame 3 (and keeps the swap)
    assert id_switches(frames, ids, frames, gt_ids) == (2, 12)


def test_one_persons_id_change_is_one_switch_and_gaps_do_not_count() -> None:
    gt = _people(0.0, 2.0)
    preds = [gt, gt[1:], gt[1:], gt, gt]  # person A is missed in frames 1-2
    pids = [[0, 1], [1], [1], [5, 1], [5, 1]]  # and comes back as a new track 5
    gt_ids = [["A", "B"]] * 5
    sw = id_switches(preds, pids, [gt] * 5, gt_ids)
    assert sw == (1, 8)  # A: frames 0, 3, 4; B: every frame
    assert sw.per_1000 == pytest.approx(125.0)
    # untracked (-1) predictions are ignored: no switch, no match
    assert id_switches([gt, gt], [[0, 1], [-1, 1]], [gt, gt], [["A", "B"]] * 2) == (0, 3)


def test_missing_fail_makes_a_pose_without_a_true_joint_no_hit() -> None:
    gt = _people(0.0, 3.0)
    pred = gt + np.array([0.02, 0.0, 0.0])  # 20 mm off everywhere
    pred[1, 9] = np.nan  # the second prediction lacks a true joint
    d_ignore = pairwise_mpjpe_m(pred, gt)
    d_fail = pairwise_mpjpe_m(pred, gt, missing="fail")
    assert d_ignore[1, 1] == pytest.approx(0.02) and d_fail[0, 0] == pytest.approx(0.02)
    assert d_fail[1, 1] == np.inf and np.isinf(d_fail[1]).all()
    gt_partial = gt.copy()
    gt_partial[1, 9] = np.nan  # the truth lacks the joint too: nothing is missing
    assert pairwise_mpjpe_m(pred, gt_partial, missing="fail")[1, 1] == pytest.approx(0.02)
    scores = np.array([0.9, 0.8])
    assert average_precision([pred], [scores], [gt], (50,))["ap50"] == pytest.approx(100.0)
    assert average_precision([pred], [scores], [gt], (50,), missing="fail")["ap50"] == pytest.approx(50.0)
    with pytest.raises(ValueError, match="missing"):
        pairwise_mpjpe_m(pred, gt, missing="zero")


def test_ground_truth_groups_label_by_projection() -> None:
    from rumpl_ros.evaluation.multi_person import ground_truth_groups
    from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world
    from rumpl_ros.skeleton import COCO17_FLIP
    from rumpl_ros.types import Detections2D

    eye = np.array([5.0, 0.0, 2.0])
    R = look_at_rotation(eye, np.array([0.0, 0.0, 1.0]))
    cam = Camera("cam0", [[900, 0, 640], [0, 900, 360], [0, 0, 1]], [-0.1, 0.01, 0, 0, 0], (1280, 720),
                 R=R, t=-R @ eye)
    gt = np.stack([_person(0.0, -1.0), _person(0.0, 0.0), _person(0.0, 1.0)])  # side by side, facing the camera
    px = project_points_world(cam, gt)[0]
    rng = np.random.default_rng(1)
    dets = np.stack([
        px[2] + rng.normal(0, 3, (17, 2)),  # person 2, noisy
        px[0][COCO17_FLIP],  # person 0 with left and right swapped
        px[1] + np.array([400.0, 0.0]),  # a false detection off to the side
    ])
    conf = np.ones((3, 17))
    labels = ground_truth_groups({"cam0": Detections2D(0, "", dets, conf), "cam1": Detections2D(0, "", dets, conf)},
                                 {"cam0": cam}, gt)  # cam1 has no calibration: skipped
    assert labels == [{"cam0": 1}, {}, {"cam0": 0}]
    few = conf.copy()
    few[0, 2:] = 0.0  # two keypoints: not labelled
    assert ground_truth_groups({"cam0": Detections2D(0, "", dets, few)}, {"cam0": cam}, gt)[2] == {}
