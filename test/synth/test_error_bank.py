"""Error bank: fitting from MHP-format shards, reproducibility, the sampler against the bank's statistics.

The shards here are built by the test with known errors (Gaussian residuals of a
known spread, wrist swaps, missed views, worse occluded keypoints), so the fit
can be checked against the truth; the shipped bank is checked for its format.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from synth_helpers import STANDING

from rumpl_ros.mhp.shards import shard_path, write_shard
from rumpl_ros.synth.dataset import SyntheticBatchGenerator
from rumpl_ros.synth.error_bank import (
    AZIMUTH_BINS,
    BankErrorModel,
    BankSamplerConfig,
    default_bank_path,
    fit_error_bank,
    load_error_bank,
    save_error_bank,
    view_bins,
)
from rumpl_ros.synth.noise import person_height_m, person_height_px, self_occlusion
from rumpl_ros.synth.scene import SceneConfig, place_person, project_batch, sample_placement, sample_rig
from rumpl_ros.training.train import load_train_config

SIGMA = 0.01  # per-axis residual std, fraction of the person height
SWAP = 0.10  # share of views with the wrists crossed
MISS = 0.05  # share of views without a detection
OCCLUDED_FACTOR = 3.0
RAYLEIGH_MEDIAN = np.sqrt(2 * np.log(2))  # median of |N(0, I_2)|


def _scene(rng: np.random.Generator, poses: int, views: int):
    joints = STANDING[None] + rng.normal(0.0, 0.02, (poses, 17, 3))
    yaw, offset = sample_placement(rng, SceneConfig(), poses)
    joints = place_person(joints, yaw, offset)
    rig = sample_rig(rng, SceneConfig(), np.full(poses, views), joints.mean(axis=1))
    return joints, rig


def _fake_shard(path: Path, seed: int, poses: int = 150, views: int = 4) -> Path:
    """A shard in the MHP format whose detections carry known errors."""
    rng = np.random.default_rng(seed)
    joints, rig = _scene(rng, poses, views)
    px, depth = project_batch(rig, joints)
    h = person_height_px(rig, joints, person_height_m(joints))
    occ = self_occlusion(rig, joints, px, depth)
    scale = SIGMA * np.where(occ, OCCLUDED_FACTOR, 1.0) * h[..., None]
    det = px + rng.normal(size=px.shape) * scale[..., None]
    swap = rng.random((poses, views)) < SWAP
    det[swap, 9], det[swap, 10] = det[swap, 10].copy(), det[swap, 9].copy()
    n = poses * views
    detected = rng.random(n) >= MISS
    residual = (det - px).reshape(n, 17, 2)
    residual[~detected] = np.nan
    arrays = {
        "joints_world": joints.astype(np.float32),
        "phenotype": np.full((poses, 6), 0.5, dtype=np.float16),
        "trial": np.full(poses, "00_00"),
        "frame": np.zeros(poses, dtype=np.int32),
        "pose_index": np.repeat(np.arange(poses, dtype=np.int32), views),
        "K4": np.stack([rig.K[..., 0, 0], rig.K[..., 1, 1], rig.K[..., 0, 2], rig.K[..., 1, 2]], -1)
        .reshape(n, 4)
        .astype(np.float32),
        "R": rig.R.reshape(n, 3, 3).astype(np.float32),
        "t": rig.t.reshape(n, 3).astype(np.float32),
        "image_wh": rig.image_wh.reshape(n, 2).astype(np.int16),
        "detected": detected,
        "in_image": np.ones(n, dtype=bool),
        "residual_px": residual.astype(np.float16),
        "confidence": np.where(detected[:, None], rng.uniform(0.5, 1.0, (n, 17)), 0.0).astype(np.float16),
        "mesh_occluded": np.zeros(n, dtype=np.uint32),
        "crop": np.zeros((n, 3), dtype=np.float32),
    }
    return write_shard(path, arrays, seed=seed, shard=0, meta={"config": {"test": True}, "versions": {}})


@pytest.fixture(scope="module")
def shards(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("shards")
    return [_fake_shard(shard_path(root, k), seed=100 + k) for k in range(3)]


@pytest.fixture(scope="module")
def bank(shards: list[Path]):
    return fit_error_bank(shards, seed=0)


def test_view_bins_front_side_back_and_high() -> None:
    joints = STANDING[None]  # facing +x, left +y, pelvis near (0, 0, 0.92)
    cams = np.array([[[4.0, 0.0, 1.0], [0.0, 4.0, 1.0], [-4.0, 0.0, 1.0], [0.0, -4.0, 1.0], [4.0, 0.0, 3.5]]])
    bins, az, el = view_bins(joints[:, None], cams)
    assert bins[0].tolist() == [0, 2, 4, 6, AZIMUTH_BINS]
    np.testing.assert_allclose(az[0, :2], [0.0, 90.0], atol=1.0)
    assert el[0, 4] > 15.0 > el[0, 0]


def test_fit_recovers_the_known_errors(bank) -> None:
    s = bank.stats
    assert s["detection_rate"] == pytest.approx(1 - MISS, abs=0.03)
    # Visible keypoints: a 2D Gaussian of per-axis std SIGMA has median |r| = 1.177 SIGMA.
    assert s["visible_median"] == pytest.approx(RAYLEIGH_MEDIAN * SIGMA, rel=0.08)
    assert s["occluded_median"] / s["visible_median"] == pytest.approx(OCCLUDED_FACTOR, rel=0.15)
    rates = s["pair_swap_rate"]
    assert rates["left_wrist/right_wrist"] == pytest.approx(SWAP, abs=0.03)
    assert rates["left_ankle/right_ankle"] < 0.01
    # Swapped wrists are stored against the other side's truth: their residuals are ordinary.
    swapped = bank.swap[:, 4]
    assert swapped.any()
    wrist = np.linalg.norm(bank.residual[swapped][:, [9, 10]].astype(np.float64), axis=-1)
    assert np.median(wrist) < 3 * SIGMA * OCCLUDED_FACTOR


def test_fit_is_reproducible_from_a_seed(shards: list[Path]) -> None:
    a = fit_error_bank(shards, seed=7, max_views=500)
    b = fit_error_bank(shards, seed=7, max_views=500)
    c = fit_error_bank(shards, seed=8, max_views=500)
    assert a.num_views == 500
    for name in ("residual", "confidence", "swap", "view_bin", "occluded", "detect_rate", "bias"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.stats == b.stats
    assert not np.array_equal(a.residual, c.residual)  # another subsample
    assert a.stats == c.stats  # the statistics use every view


def test_save_and_load_round_trip(bank, tmp_path: Path) -> None:
    path = save_error_bank(bank, tmp_path / "bank.npz")
    back = load_error_bank(path)
    np.testing.assert_array_equal(back.residual, bank.residual)
    assert back.stats == bank.stats
    assert back.provenance["shards"] == bank.provenance["shards"]


def _measure_sampler(model: BankErrorModel, seed: int, poses: int = 400, views: int = 4):
    rng = np.random.default_rng(seed)
    joints, rig = _scene(rng, poses, views)
    px, depth = project_batch(rig, joints)
    pixels, conf = model.corrupt(rng, px, depth, rig.image_wh, rig.view_mask, joints, rig)
    h = person_height_px(rig, joints, person_height_m(joints))
    err = np.linalg.norm(pixels - px, axis=-1) / h[..., None]
    occ = self_occlusion(rig, joints, px, depth)
    return joints, rig, px, pixels, conf, err, occ


def test_sampler_matches_the_bank(bank) -> None:
    model = BankErrorModel(bank, BankSamplerConfig(remove_bias=False, confidence="detector", hidden_face="bank"))
    _, _, px, pixels, conf, err, occ = _measure_sampler(model, seed=1)
    seen = np.any(np.isfinite(pixels[..., 0]), axis=-1)  # views with the person detected
    assert np.mean(seen) == pytest.approx(1 - MISS, abs=0.03)
    e = err[..., 5:]
    o = occ[..., 5:]
    ok = np.isfinite(e)
    assert np.median(e[ok & ~o]) == pytest.approx(bank.stats["visible_median"], rel=0.1)
    assert np.median(e[ok & o]) / np.median(e[ok & ~o]) == pytest.approx(OCCLUDED_FACTOR, rel=0.2)
    # Wrist swaps at the bank's rate: the reported left wrist sits at the true right wrist.
    p = pixels[seen]
    t = px[seen]
    gap = np.linalg.norm(t[:, 9] - t[:, 10], axis=-1)
    crossed = np.linalg.norm(p[:, 9] - t[:, 10], axis=-1) < np.linalg.norm(p[:, 9] - t[:, 9], axis=-1)
    apart = np.isfinite(p[:, 9, 0]) & (gap > 0.2 * np.median(gap))
    assert np.mean(crossed[apart]) == pytest.approx(bank.stats["pair_swap_rate"]["left_wrist/right_wrist"], abs=0.03)
    # Confidences come from the bank: same distribution.
    reported = conf > 0
    assert np.median(conf[reported]) == pytest.approx(np.median(bank.confidence.astype(np.float64)), abs=0.02)
    assert np.all(conf[~seen] == 0)
    assert np.array_equal(reported, np.isfinite(pixels[..., 0]))


def test_openpose_confidence_mapping_keeps_the_order(bank) -> None:
    raw = BankErrorModel(bank, BankSamplerConfig(confidence="detector", hidden_face="bank"))
    mapped = BankErrorModel(bank, BankSamplerConfig(confidence="openpose", hidden_face="bank"))
    _, _, _, _, c_raw, _, _ = _measure_sampler(raw, seed=2)
    _, _, _, _, c_map, _, _ = _measure_sampler(mapped, seed=2)
    ok = c_raw > 0
    assert np.array_equal(ok, c_map > 0)
    # Real OpenPose body scores: median 0.646, q10 0.536, q90 0.697 (docs/synthetic-data.md).
    assert np.median(c_map[ok]) == pytest.approx(0.646, abs=0.01)
    assert np.quantile(c_map[ok], 0.1) == pytest.approx(0.536, abs=0.015)
    assert np.quantile(c_map[ok], 0.9) == pytest.approx(0.697, abs=0.015)
    # Monotone: a higher raw confidence never maps lower (beyond tie-breaking within equal raw values).
    order = np.argsort(c_raw[ok], kind="stable")
    steps = np.diff(c_map[ok][order])
    raw_steps = np.diff(c_raw[ok][order])
    assert np.all(steps[raw_steps > 1e-3] >= -1e-9)


def test_view_shift_moves_whole_views(bank) -> None:
    plain = BankErrorModel(bank, BankSamplerConfig(remove_bias=False))
    shifted = BankErrorModel(bank, BankSamplerConfig(remove_bias=False, view_shift=0.03))

    def common(model: BankErrorModel) -> float:
        _, rig, px, pixels, _, _, _ = _measure_sampler(model, seed=9, poses=200)
        joints = _scene(np.random.default_rng(9), 200, 4)[0]
        h = person_height_px(rig, joints, person_height_m(joints))
        seen = np.any(np.isfinite(pixels[..., 0]), axis=-1)
        mean_offset = np.nanmedian((pixels - px)[seen], axis=1) / h[seen][:, None]  # per-view shift
        return float(np.std(mean_offset))

    a, b = common(plain), common(shifted)
    assert b == pytest.approx(np.hypot(a, 0.03), rel=0.15)


def test_hidden_faces_follow_the_hand_made_model(bank) -> None:
    from rumpl_ros.synth.noise import face_visibility_cos

    keep = BankErrorModel(bank, BankSamplerConfig(hidden_face="bank", confidence="detector"))
    hide = BankErrorModel(bank, BankSamplerConfig(hidden_face="handmade", confidence="detector"))
    joints, rig, _, p_keep, c_keep, _, _ = _measure_sampler(keep, seed=11)
    _, _, _, p_hide, c_hide, _, _ = _measure_sampler(hide, seed=11)
    cos = face_visibility_cos(rig, joints)  # (B, V, 5)
    seen = np.isfinite(p_keep[..., :5, 0])
    front, back = seen & (cos > 0.3), seen & (cos < -0.7)
    assert front.sum() > 100 and back.sum() > 100
    kept = np.isfinite(p_hide[..., :5, 0])
    assert kept[front].mean() > 0.98  # faces towards the camera stay
    assert 0.25 < kept[back].mean() < 0.65  # turned away: dropped with probability up to 0.60
    both = back & kept
    assert np.median(c_hide[..., :5][both]) < 0.5 * np.median(c_keep[..., :5][both])


def test_sampler_is_seeded(bank) -> None:
    model = BankErrorModel(bank)
    a = _measure_sampler(model, seed=3, poses=20)
    b = _measure_sampler(model, seed=3, poses=20)
    np.testing.assert_array_equal(a[3], b[3])
    np.testing.assert_array_equal(a[4], b[4])


def test_sampler_drops_out_of_frame_and_padded_views(bank) -> None:
    model = BankErrorModel(bank)
    rng = np.random.default_rng(4)
    joints, rig = _scene(rng, 30, 3)
    rig = rig._replace(view_mask=rig.view_mask & (np.arange(3) < 2))
    px, depth = project_batch(rig, joints)
    px[:, 0, 15] = [-1e4, 10.0]  # far left of every first image
    pixels, conf = model.corrupt(rng, px, depth, rig.image_wh, rig.view_mask, joints, rig)
    assert np.all(np.isnan(pixels[:, 2])) and np.all(conf[:, 2] == 0)
    assert np.all(np.isnan(pixels[:, 0, 15])) and np.all(conf[:, 0, 15] == 0)


def test_generator_with_the_bank(bank) -> None:
    poses = STANDING[None] + np.random.default_rng(0).normal(0, 0.02, (50, 17, 3))
    gen = SyntheticBatchGenerator(poses, noise_cfg=BankErrorModel(bank))
    batch = gen.sample(np.random.default_rng(5), 64, (1, 4))
    assert batch.pixels.shape[0] == 64
    assert np.array_equal(batch.joint_mask, np.isfinite(batch.pixels[..., 0]) & (batch.confidence > 0))
    assert batch.joint_mask.mean() > 0.5
    assert not batch.joint_mask[~batch.view_mask].any()


def test_train_config_accepts_the_noise_model(tmp_path: Path) -> None:
    path = tmp_path / "train.yaml"
    path.write_text("noise_model: bank\nnoise_bank: some/bank.npz\n")
    cfg = load_train_config(path)
    assert (cfg.noise_model, cfg.noise_bank) == ("bank", "some/bank.npz")
    path.write_text("steps: 3\n")
    assert load_train_config(path).noise_model == "handmade"


def test_shipped_bank() -> None:
    path = default_bank_path()
    assert path.stat().st_size < 5e6
    shipped = load_error_bank(path)
    assert shipped.num_views >= 1000
    assert {"shards", "generator", "versions", "detector"} <= set(shipped.provenance)
    assert 0.005 < shipped.stats["all_median"] < 0.05
    assert 0.9 < shipped.stats["detection_rate"] <= 1.0
    joints, rig = _scene(np.random.default_rng(6), 16, 2)
    px, depth = project_batch(rig, joints)
    pixels, conf = BankErrorModel(path).corrupt(
        np.random.default_rng(6), px, depth, rig.image_wh, rig.view_mask, joints, rig
    )
    assert np.isfinite(pixels).mean() > 0.8
    assert np.all((conf >= 0) & (conf <= 1))
