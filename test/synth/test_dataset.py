"""Synthetic batch generator: the contract the lifter and its training loop consume."""

from __future__ import annotations

import numpy as np
import pytest
from synth_helpers import STANDING

from rumpl_ros.geometry import triangulate_dlt
from rumpl_ros.synth.dataset import Batch, SyntheticBatchGenerator, iterate_eval_set
from rumpl_ros.synth.noise import ErrorModelConfig


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    rng = np.random.default_rng(0)
    return STANDING + rng.normal(0.0, 0.03, (64, 17, 3)) + np.array([5.0, -2.0, 0.0])


def _check_contract(batch: Batch, b: int, v: int) -> None:
    shapes = {
        "joints_world": ((b, 17, 3), np.float32),
        "pixels": ((b, v, 17, 2), np.float32),
        "confidence": ((b, v, 17), np.float32),
        "joint_mask": ((b, v, 17), np.bool_),
        "view_mask": ((b, v), np.bool_),
        "ray_dirs": ((b, v, 17, 3), np.float32),
        "cam_centres": ((b, v, 3), np.float32),
        "points_norm": ((b, v, 17, 2), np.float64),
        "projections": ((b, v, 3, 4), np.float64),
        "image_wh": ((b, v, 2), np.float32),
        "focal_px": ((b, v), np.float32),
    }
    for name, (shape, dtype) in shapes.items():
        arr = getattr(batch, name)
        assert arr.shape == shape, name
        assert arr.dtype == dtype, name
    m = batch.joint_mask
    assert not np.any(m & ~batch.view_mask[..., None])
    np.testing.assert_array_equal(m, np.isfinite(batch.pixels[..., 0]))
    np.testing.assert_array_equal(m, np.isfinite(batch.points_norm[..., 0]))
    np.testing.assert_array_equal(m, batch.confidence > 0)
    assert np.all((batch.confidence >= 0) & (batch.confidence <= 1))
    np.testing.assert_allclose(np.linalg.norm(batch.ray_dirs[m], axis=-1), 1.0, atol=1e-6)
    assert np.all(batch.ray_dirs[~m] == 0)
    # Padded views: no keypoints; their camera fields copy a real camera (valid for batched geometry).
    pad = ~batch.view_mask
    assert np.all(np.isnan(batch.pixels[pad])) and np.all(batch.confidence[pad] == 0)
    assert np.all(batch.ray_dirs[pad] == 0) and not batch.joint_mask[pad].any()
    assert np.all(batch.focal_px > 0) and np.all(batch.image_wh > 0)
    R = batch.projections[..., :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    for name in ("joints_world", "ray_dirs", "cam_centres", "projections", "image_wh", "focal_px"):
        assert np.all(np.isfinite(getattr(batch, name))), name


def test_batch_contract_fixed_views(poses: np.ndarray) -> None:
    gen = SyntheticBatchGenerator(poses)
    batch = gen.sample(np.random.default_rng(1), 32, num_views=4)
    _check_contract(batch, 32, 4)
    assert batch.view_mask.all()
    assert batch.joint_mask.mean() > 0.9


def test_mixed_view_counts_in_one_batch(poses: np.ndarray) -> None:
    gen = SyntheticBatchGenerator(poses)
    batch = gen.sample(np.random.default_rng(2), 200, num_views=(2, 5))
    v = batch.view_mask.shape[1]
    assert v == 5
    _check_contract(batch, 200, v)
    counts = batch.view_mask.sum(axis=1)
    assert counts.min() == 2 and counts.max() == 5 and len(np.unique(counts)) == 4
    np.testing.assert_array_equal(batch.view_mask, np.arange(v)[None] < counts[:, None])


def test_default_view_range(poses: np.ndarray) -> None:
    gen = SyntheticBatchGenerator(poses, min_views=1, max_views=3)
    batch = gen.sample(np.random.default_rng(3), 100)
    assert set(np.unique(batch.view_mask.sum(axis=1))) == {1, 2, 3}


def test_noise_free_rays_pass_through_the_joint(poses: np.ndarray) -> None:
    gen = SyntheticBatchGenerator(poses, noise_cfg=ErrorModelConfig.noise_free())
    batch = gen.sample(np.random.default_rng(4), 64, num_views=(1, 6))
    m = batch.joint_mask
    P = batch.projections
    R, t = P[..., :3], P[..., 3]
    centres = -np.einsum("bvji,bvj->bvi", R, t)
    xn = np.nan_to_num(batch.points_norm)
    p = np.concatenate([xn, np.ones_like(xn[..., :1])], axis=-1)
    d = np.einsum("bvji,bvkj->bvki", R, p)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    # Distance of the (float32) target joint from its float64 ray.
    w = batch.joints_world.astype(np.float64)[:, None] - centres[:, :, None]
    dist = np.linalg.norm(w - np.sum(w * d, axis=-1, keepdims=True) * d, axis=-1)
    assert dist[m].max() < 1e-6
    # The float32 rays of the batch agree with the float64 ones.
    np.testing.assert_allclose(batch.ray_dirs[m], d[m], atol=1e-6)
    np.testing.assert_allclose(batch.cam_centres[batch.view_mask], centres[batch.view_mask], atol=1e-5)


def test_dlt_baseline_runs_on_the_same_inputs(poses: np.ndarray) -> None:
    gen = SyntheticBatchGenerator(poses, noise_cfg=ErrorModelConfig.noise_free())
    batch = gen.sample(np.random.default_rng(5), 40, num_views=(2, 4))
    b, v = batch.view_mask.shape
    pts = np.swapaxes(batch.points_norm, 1, 2).reshape(b * 17, v, 2)
    P = np.broadcast_to(batch.projections[:, None], (b, 17, v, 3, 4)).reshape(b * 17, v, 3, 4)
    w = np.swapaxes(batch.confidence, 1, 2).reshape(b * 17, v).astype(np.float64)
    X, ok = triangulate_dlt(pts, P, w)
    assert ok.mean() > 0.8
    err = np.linalg.norm(X[ok] - batch.joints_world.reshape(-1, 3)[ok], axis=-1)
    assert err.max() < 1e-5


def test_targets_are_placed_in_the_room(poses: np.ndarray) -> None:
    gen = SyntheticBatchGenerator(poses)
    batch = gen.sample(np.random.default_rng(6), 500, num_views=2)
    pelvis = 0.5 * (batch.joints_world[:, 11] + batch.joints_world[:, 12])
    e = gen.scene_cfg.room_half_extent_m
    assert np.all(np.abs(pelvis[:, :2]) <= e + 1e-5)
    assert np.std(pelvis[:, 0]) > 0.4 * e  # spread over the room, not at the mocap position (5, -2)
    # Heights and bone lengths are kept (rigid yaw + shift).
    assert np.allclose(
        np.sort(batch.joints_world[:, 15, 2])[[0, -1]], [poses[:, 15, 2].min(), poses[:, 15, 2].max()], atol=0.2
    )


def test_fresh_rig_for_every_sample(poses: np.ndarray) -> None:
    gen = SyntheticBatchGenerator(poses)
    rng = np.random.default_rng(7)
    a = gen.sample(rng, 100, num_views=3)
    b = gen.sample(rng, 100, num_views=3)
    centres = np.concatenate([a.cam_centres, b.cam_centres]).reshape(-1, 3)
    rel = centres - np.repeat(np.concatenate([a.joints_world, b.joints_world]).mean(axis=1), 3, axis=0)
    assert len(np.unique(np.round(rel, 6), axis=0)) == len(rel)


def test_seeded_reproducibility(poses: np.ndarray) -> None:
    gen = SyntheticBatchGenerator(poses)
    x = gen.sample(np.random.default_rng(8), 16, num_views=(1, 4))
    y = gen.sample(np.random.default_rng(8), 16, num_views=(1, 4))
    z = gen.sample(np.random.default_rng(9), 16, num_views=(1, 4))
    for a, b in zip(x, y, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(x.joints_world, z.joints_world)


def test_augment_is_applied(poses: np.ndarray) -> None:
    seen = []

    def augment(p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        seen.append(p.shape)
        assert isinstance(rng, np.random.Generator)
        out = p.copy()
        out[..., 2] *= 2.0  # a giant
        return out

    gen = SyntheticBatchGenerator(poses, augment=augment)
    batch = gen.sample(np.random.default_rng(10), 8, num_views=2)
    assert seen == [(8, 17, 3)]
    assert batch.joints_world[:, 0, 2].min() > 2.5


def test_eval_set_is_deterministic(poses: np.ndarray) -> None:
    first = list(iterate_eval_set(poses, seed=3, num_views=(2, 3), n=50, batch_size=20))
    again = list(iterate_eval_set(poses, seed=3, num_views=(2, 3), n=50, batch_size=20))
    other = list(iterate_eval_set(poses, seed=4, num_views=(2, 3), n=50, batch_size=20))
    assert [len(b.joints_world) for b in first] == [20, 20, 10]
    for ba, bb in zip(first, again, strict=True):
        _check_contract(ba, len(ba.joints_world), ba.view_mask.shape[1])
        for a, b in zip(ba, bb, strict=True):
            np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0].cam_centres, other[0].cam_centres)
    single = next(iterate_eval_set(poses, seed=3, num_views=4, n=10))
    assert single.view_mask.shape == (10, 4) and single.view_mask.all()


def test_eval_set_uses_each_pose_once_first(poses: np.ndarray) -> None:
    tagged = poses.copy()
    tagged[:, 0, 2] = np.arange(len(poses))  # nose height = pose index (survives the yaw + shift)
    batch = next(iterate_eval_set(tagged, seed=0, num_views=1, n=len(poses), batch_size=len(poses)))
    np.testing.assert_array_equal(np.sort(batch.joints_world[:, 0, 2]), np.arange(len(poses)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"min_views": 0}, "min_views"), ({"min_views": 4, "max_views": 2}, "min_views")],
)
def test_bad_config_raises(poses: np.ndarray, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SyntheticBatchGenerator(poses, **kwargs)


def test_bad_inputs_raise(poses: np.ndarray) -> None:
    with pytest.raises(ValueError, match="poses"):
        SyntheticBatchGenerator(poses[:, :5])
    with pytest.raises(ValueError, match="num_views"):
        SyntheticBatchGenerator(poses).sample(np.random.default_rng(0), 4, num_views=(3, 1))
