"""2D detector error model: calibrated statistics, swaps, drop-outs, occlusion, confidence."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import spearmanr
from synth_helpers import STANDING

from rumpl_ros.geometry import look_at_rotation, triangulate_dlt
from rumpl_ros.skeleton import COCO17_FLIP
from rumpl_ros.synth.noise import (
    REAL_OPENPOSE_STATS,
    ErrorModelConfig,
    corrupt_keypoints,
    face_visibility_cos,
    joint_spread,
    person_height_m,
    person_height_px,
    self_occlusion,
    truncate_views,
)
from rumpl_ros.synth.scene import Rig, SceneConfig, place_person, project_batch, sample_placement, sample_rig

BODY = np.arange(5, 17)


def _poses(rng: np.random.Generator, b: int) -> np.ndarray:
    """Standing poses with per-joint jitter (3 cm body, 5 mm face) and random body scale."""
    scale = rng.uniform(0.9, 1.1, (b, 1, 1))
    jitter = rng.normal(0.0, 1.0, (b, 17, 3)) * np.where(np.arange(17) < 5, 0.005, 0.03)[:, None]
    return STANDING * scale + jitter


def _random_scene(seed: int, b: int, views: int):
    rng = np.random.default_rng(seed)
    cfg = SceneConfig()
    yaw, offset = sample_placement(rng, cfg, b)
    joints = place_person(_poses(rng, b), yaw, offset)
    rig = sample_rig(rng, cfg, np.full(b, views), joints.mean(axis=1))
    pixels, depth = project_batch(rig, joints)
    return rng, joints, rig, pixels, depth


def _fixed_rig(
    eyes: list[tuple[float, float, float]],
    target=(0.0, 0.0, 1.0),
    f: float = 1000.0,
    wh: tuple[int, int] = (1920, 1080),
    b: int = 1,
) -> Rig:
    R = np.stack([look_at_rotation(np.array(e), np.array(target)) for e in eyes])
    t = -np.einsum("vij,vj->vi", R, np.asarray(eyes, float))
    K = np.array([[f, 0, wh[0] / 2], [0, f, wh[1] / 2], [0, 0, 1.0]])
    v = len(eyes)
    return Rig(
        K=np.broadcast_to(K, (b, v, 3, 3)).copy(),
        R=np.broadcast_to(R, (b, v, 3, 3)).copy(),
        t=np.broadcast_to(t, (b, v, 3)).copy(),
        image_wh=np.broadcast_to(np.asarray(wh, float), (b, v, 2)).copy(),
        view_mask=np.ones((b, v), bool),
    )


def _corrupt(rng, joints, rig, pixels, depth, cfg=None, details=True):
    cfg = cfg or ErrorModelConfig()
    return corrupt_keypoints(rng, pixels, depth, rig.image_wh, rig.view_mask, joints, rig, cfg, return_details=details)


def test_person_height_of_standing_template() -> None:
    assert person_height_m(STANDING[None])[0] == pytest.approx(1.72, abs=0.01)


def test_output_shapes_and_missing_consistency() -> None:
    rng, joints, rig, pixels, depth = _random_scene(0, 200, 4)
    noisy, conf = _corrupt(rng, joints, rig, pixels, depth, details=False)
    assert noisy.shape == pixels.shape and conf.shape == depth.shape
    missing = np.isnan(noisy[..., 0])
    np.testing.assert_array_equal(missing, np.isnan(noisy[..., 1]))
    np.testing.assert_array_equal(missing, conf == 0)
    assert np.all((conf[~missing] > 0) & (conf[~missing] < 1))
    assert 0.9 < np.mean(~missing) < 1.0


def test_padded_views_are_all_missing() -> None:
    rng = np.random.default_rng(1)
    joints = place_person(_poses(rng, 20), np.zeros(20), np.zeros((20, 2)))
    rig = sample_rig(rng, SceneConfig(), rng.integers(1, 5, 20), joints.mean(axis=1), vmax=6)
    pixels, depth = project_batch(rig, joints)
    noisy, conf = _corrupt(rng, joints, rig, pixels, depth, details=False)
    assert np.all(np.isnan(noisy[~rig.view_mask])) and np.all(conf[~rig.view_mask] == 0)


def test_noise_free_is_exact() -> None:
    rng, joints, rig, pixels, depth = _random_scene(2, 100, 3)
    noisy, conf = _corrupt(rng, joints, rig, pixels, depth, ErrorModelConfig.noise_free(), details=False)
    seen = conf > 0
    np.testing.assert_allclose(noisy[seen], pixels[seen], atol=1e-9)


def _dlt_residuals(noisy: np.ndarray, conf: np.ndarray, rig: Rig, h: np.ndarray) -> np.ndarray:
    """Residuals against the confidence-weighted all-view DLT, fraction of person height (B, V, J)."""
    b, v, j, _ = noisy.shape
    K = rig.K
    xn = np.stack(
        [
            (noisy[..., 0] - K[..., None, 0, 2]) / K[..., None, 0, 0],
            (noisy[..., 1] - K[..., None, 1, 2]) / K[..., None, 1, 1],
        ],
        axis=-1,
    )
    P = np.concatenate([rig.R, rig.t[..., None]], axis=-1)
    pts = np.swapaxes(xn, 1, 2).reshape(b * j, v, 2)
    Pn = np.broadcast_to(P[:, None], (b, j, v, 3, 4)).reshape(b * j, v, 3, 4)
    X, _ = triangulate_dlt(pts, Pn, np.swapaxes(conf, 1, 2).reshape(b * j, v))
    X = X.reshape(b, j, 3)
    reproj, _ = project_batch(rig, np.nan_to_num(X))
    reproj[np.broadcast_to(np.isnan(X)[:, None, :, 0], reproj.shape[:-1])] = np.nan
    return np.linalg.norm(noisy - reproj, axis=-1) / h[..., None]


def test_error_statistics_match_real_detector() -> None:
    """The calibration's measurement (4-view DLT residuals) on random rigs matches the real OpenPose numbers."""
    rng, joints, rig, pixels, depth = _random_scene(3, 3000, 4)
    noisy, conf, det = _corrupt(rng, joints, rig, pixels, depth)
    r = _dlt_residuals(noisy, conf, rig, det.height_px)
    body = r[:, :, BODY]
    body = body[np.isfinite(body)]
    real = REAL_OPENPOSE_STATS
    assert np.median(body) == pytest.approx(real["body_median"], rel=0.2)
    assert np.quantile(body, 0.9) == pytest.approx(real["body_p90"], rel=0.25)
    assert 0.3 * real["body_gt10"] < np.mean(body > 0.1) < 3.0 * real["body_gt10"]
    # The model's own error (against the truth) is larger than what the triangulation leaves.
    true = np.linalg.norm(noisy - pixels, axis=-1) / det.height_px[..., None]
    true = true[:, :, BODY][np.isfinite(true[:, :, BODY])]
    assert np.median(body) < np.median(true) < 2.0 * np.median(body)


def test_relative_error_does_not_depend_on_distance() -> None:
    rng = np.random.default_rng(4)
    joints = _poses(rng, 1500)
    stats = []
    for dist in (3.0, 6.0):
        rig = _fixed_rig([(dist, 0.0, 1.2)], f=1500.0, b=1500)
        pixels, depth = project_batch(rig, joints)
        noisy, _conf, det = _corrupt(rng, joints, rig, pixels, depth)
        rel = np.linalg.norm(noisy - pixels, axis=-1)[:, :, BODY] / det.height_px[..., None]
        stats.append(np.nanmedian(rel))
    assert stats[0] == pytest.approx(stats[1], rel=0.1)


def test_per_joint_spread_follows_coco_sigmas() -> None:
    cfg = dataclasses.replace(ErrorModelConfig(), view_shift=0.0, outlier_prob=0.0, pixel_floor_px=0.0)
    rng, joints, rig, pixels, depth = _random_scene(5, 2000, 2)
    noisy, _conf, det = _corrupt(rng, joints, rig, pixels, depth, cfg)
    rel = np.linalg.norm(noisy - pixels, axis=-1) / det.height_px[..., None]
    visible = ~det.occluded & (det.face_hidden == 0)
    med = np.array([np.nanmedian(rel[..., k][visible[..., k]]) for k in range(17)])
    expected = cfg.spread_scale * joint_spread(cfg.sigma_exponent) * np.sqrt(2 * np.log(2))
    np.testing.assert_allclose(med, expected, rtol=0.15)
    assert med[11] > med[9] > med[0]  # hips > wrists > nose


def test_view_shift_moves_a_view_rigidly() -> None:
    cfg = dataclasses.replace(ErrorModelConfig.noise_free(), view_shift=0.02)
    rng, joints, rig, pixels, depth = _random_scene(6, 300, 3)
    noisy, _conf, det = _corrupt(rng, joints, rig, pixels, depth, cfg)
    offset = noisy - pixels
    rigid = np.nanmax(np.nanstd(offset, axis=2), axis=-1) < 1e-3
    assert rigid.mean() > 0.95  # all but views with keypoints clamped at the image border
    rel = np.nanmean(offset, axis=2) / det.height_px[..., None]
    assert np.nanstd(rel) == pytest.approx(0.02, rel=0.15)
    cfg = dataclasses.replace(ErrorModelConfig.noise_free(), view_shift_deg=0.5)
    noisy, _conf, _ = _corrupt(rng, joints, rig, pixels, depth, cfg)
    angle = np.rad2deg(np.arctan(np.nanmean(noisy - pixels, axis=2) / rig.K[..., [0, 1], [0, 1]]))
    assert np.nanstd(angle) == pytest.approx(0.5, rel=0.15)


def test_swap_rates() -> None:
    cfg = dataclasses.replace(ErrorModelConfig(), body_swap_prob=0.05, limb_swap_prob=0.0)
    rng, joints, rig, pixels, depth = _random_scene(7, 2000, 4)
    _, _, det = _corrupt(rng, joints, rig, pixels, depth, cfg)
    flipped = np.all(det.source == COCO17_FLIP, axis=-1)
    assert flipped.mean() == pytest.approx(0.05, abs=0.01)
    cfg = dataclasses.replace(ErrorModelConfig(), body_swap_prob=0.0, limb_swap_prob=0.04)
    _, _, det = _corrupt(rng, joints, rig, pixels, depth, cfg)
    wrists = (det.source[..., 9] == 10) & (det.source[..., 10] == 9)
    forearm = wrists & (det.source[..., 7] == 8)
    assert forearm.mean() == pytest.approx(0.04, abs=0.01)
    # Wrists swap alone too (their own chain), so wrist swaps are more frequent than forearm swaps.
    assert wrists.mean() > forearm.mean() + 0.02
    # Swapped keypoints report the other side's image position.
    noisy, conf, det = _corrupt(
        rng, joints, rig, pixels, depth, dataclasses.replace(ErrorModelConfig.noise_free(), body_swap_prob=1.0)
    )
    seen = conf > 0
    np.testing.assert_allclose(noisy[seen], pixels[:, :, COCO17_FLIP][seen], atol=1e-9)


def test_default_swaps_are_rare() -> None:
    rng, joints, rig, pixels, depth = _random_scene(8, 3000, 4)
    _, _, det = _corrupt(rng, joints, rig, pixels, depth)
    any_swap = np.any(det.source != np.arange(17), axis=-1)
    assert 0.001 < any_swap.mean() < 0.02


def test_out_of_frame_dropouts() -> None:
    rng = np.random.default_rng(9)
    joints = _poses(rng, 400)
    # A close camera looking at the chest: head and feet fall outside the image.
    rig = _fixed_rig([(1.5, 0.0, 1.2)], target=(0.0, 0.0, 1.2), f=1400.0, wh=(1280, 720), b=400)
    pixels, depth = project_batch(rig, joints)
    noisy, conf, det = _corrupt(rng, joints, rig, pixels, depth)
    margin = ErrorModelConfig().frame_margin * det.height_px[..., None, None]
    wh = rig.image_wh[:, :, None, :]
    outside = np.any((pixels < -margin) | (pixels > wh + margin), axis=-1)
    np.testing.assert_array_equal(det.out_of_frame, outside)
    assert outside.mean() > 0.2
    assert np.all(np.isnan(noisy[outside]))
    slightly_out = ~outside & np.any((pixels < 0) | (pixels > wh), axis=-1)
    assert slightly_out.any()
    assert np.mean(conf[slightly_out] > 0) > 0.9  # within the margin: still detected
    seen = conf > 0
    near = np.all((noisy >= -2 * margin) & (noisy <= wh + 2 * margin), axis=-1)
    assert near[seen].all()  # detections stay close to the image
    within = np.all((noisy >= -margin - 1e-3) & (noisy <= wh + margin + 1e-3), axis=-1)
    assert within[det.outlier].all()  # gross outliers are clamped to the image plus margin


def test_truncation_cuts_one_side_of_the_person() -> None:
    _, _, rig, pixels, _ = _random_scene(4, 600, 2)
    cut = truncate_views(np.random.default_rng(1), pixels, rig.view_mask, 0.5)
    hit = cut.any(-1)
    assert 0.4 < hit.mean() < 0.6  # about the share asked for
    assert not cut.all(-1).any()  # a person is never cut away whole
    kept_share = (~cut[hit]).mean()
    assert 0.3 < kept_share < 0.7  # the cut runs through the person (kept share uniform in 0.15-0.85)
    for b, v in zip(*np.nonzero(hit), strict=True):  # the kept and the cut joints lie on two sides of a line
        sides = []
        for axis in (0, 1):
            lo_cut = pixels[b, v, cut[b, v], axis].max() < pixels[b, v, ~cut[b, v], axis].min()
            hi_cut = pixels[b, v, cut[b, v], axis].min() > pixels[b, v, ~cut[b, v], axis].max()
            sides.append(lo_cut or hi_cut)
        assert any(sides)
    assert not truncate_views(np.random.default_rng(1), pixels, rig.view_mask, 0.0).any()


def test_truncated_keypoints_drop_as_out_of_frame() -> None:
    _, joints, rig, pixels, depth = _random_scene(5, 300, 2)
    plain = _corrupt(np.random.default_rng(2), joints, rig, pixels, depth)
    cut = _corrupt(np.random.default_rng(2), joints, rig, pixels, depth, ErrorModelConfig(truncation_prob=0.5))
    assert cut[2].out_of_frame.sum() > plain[2].out_of_frame.sum() + 300
    assert np.isnan(cut[0][cut[2].out_of_frame]).all() and (cut[1][cut[2].out_of_frame] == 0).all()
    with pytest.raises(ValueError, match="truncation_prob"):
        ErrorModelConfig(truncation_prob=1.5)


def test_face_keypoints_drop_when_turned_away() -> None:
    rng = np.random.default_rng(10)
    joints = _poses(rng, 3000)
    cfg = ErrorModelConfig()
    # View 0 in front of the person (facing +x), view 1 behind.
    rig = _fixed_rig([(4.0, 0.0, 1.6), (-4.0, 0.0, 1.6)], target=(0.0, 0.0, 1.0), b=3000)
    cos = face_visibility_cos(rig, joints)
    assert np.all(cos[:, 0, 0] > 0.8) and np.all(cos[:, 1, 0] < -0.8)
    pixels, depth = project_batch(rig, joints)
    _noisy, conf, det = _corrupt(rng, joints, rig, pixels, depth, cfg)
    front = conf[:, 0, :3] > 0
    assert front.mean() > 1 - 3 * cfg.random_drop_prob - cfg.view_drop_prob - 0.01
    back = conf[:, 1, :3] > 0  # nose and eyes seen from behind
    expected = 1 - cfg.face_hidden_drop_prob * det.face_hidden[:, 1, :3].mean()
    assert back.mean() == pytest.approx(expected, abs=0.03)
    assert np.median(conf[:, 1, :3][back]) < np.median(conf[:, 0, :3][front]) - 0.2
    assert np.all(det.face_hidden[:, :, 5:] == 0)


def test_self_occlusion_side_and_front_views() -> None:
    joints = STANDING[None]
    # Cameras on the person's left (+y) at hip height, and in front (+x).
    rig = _fixed_rig([(0.0, 4.0, 1.1), (4.0, 0.0, 1.1)], target=(0.0, 0.0, 1.0))
    pixels, depth = project_batch(rig, joints)
    occ = self_occlusion(rig, joints, pixels, depth)
    side = set(np.flatnonzero(occ[0, 0]))
    assert {6, 12} <= side  # far (right) shoulder and hip hidden by the torso
    assert not side & {5, 7, 9, 13, 15}  # the near side is visible (the hanging arm may cover the hip)
    assert not occ[0, 1].any()  # front view: nothing hidden
    assert not occ[0, :, :5].any()


def test_confidence_anticorrelated_with_error() -> None:
    rng, joints, rig, pixels, depth = _random_scene(11, 3000, 4)
    noisy, conf, det = _corrupt(rng, joints, rig, pixels, depth)
    err = np.linalg.norm(noisy - pixels, axis=-1) / det.height_px[..., None]
    rel = err / joint_spread(ErrorModelConfig().sigma_exponent)  # per-joint normalised
    seen = (conf > 0)[:, :, BODY]
    c, e = conf[:, :, BODY][seen], rel[:, :, BODY][seen]
    assert spearmanr(c, e).statistic < -0.03  # weak overall, as for real OpenPose (-0.07 measured)
    # Real OpenPose: body scores < 0.3 are rare (0.7 %) and mark gross errors (median 9x the overall).
    low = c < 0.3
    assert 0.003 < low.mean() < 0.015
    assert np.median(e[low]) > 4 * np.median(e)
    out = det.outlier[:, :, BODY][seen]
    assert np.median(c[out]) < np.median(c[~out]) - 0.2
    # Distribution of the scores as measured on real OpenPose (body joints).
    real = REAL_OPENPOSE_STATS
    assert np.median(c) == pytest.approx(real["body_conf_q50"], abs=0.03)
    assert np.quantile(c, 0.1) == pytest.approx(real["body_conf_q10"], abs=0.05)
    assert np.quantile(c, 0.9) == pytest.approx(real["body_conf_q90"], abs=0.03)


def test_seeded_reproducibility() -> None:
    outs = []
    for seed in (12, 12, 13):
        rng, joints, rig, pixels, depth = _random_scene(seed, 50, 3)
        outs.append(_corrupt(rng, joints, rig, pixels, depth, details=False))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])
    assert not np.array_equal(outs[0][1], outs[2][1])


def test_person_height_px_is_focal_times_height_over_depth() -> None:
    rig = _fixed_rig([(5.0, 0.0, 1.0)], target=(0.0, 0.0, 1.0), f=1000.0)
    joints = STANDING[None] - STANDING.mean(axis=0) + np.array([0.0, 0.0, 1.0])
    h = person_height_px(rig, joints, np.array([1.8]))
    assert h[0, 0] == pytest.approx(1000.0 * 1.8 / 5.0)


def test_bad_inputs_raise() -> None:
    rng, joints, rig, pixels, depth = _random_scene(0, 4, 2)
    cfg = ErrorModelConfig()
    with pytest.raises(ValueError, match="pixels_true"):
        corrupt_keypoints(rng, pixels[:, :, :5], depth, rig.image_wh, rig.view_mask, joints, rig, cfg)
    with pytest.raises(ValueError, match="joints_world"):
        corrupt_keypoints(rng, pixels, depth, rig.image_wh, rig.view_mask, joints[:2], rig, cfg)
    with pytest.raises(ValueError, match="outlier_prob"):
        ErrorModelConfig(outlier_prob=1.5)
    with pytest.raises(ValueError, match="face_hidden_cos"):
        ErrorModelConfig(face_hidden_cos=(0.0, 0.0))
