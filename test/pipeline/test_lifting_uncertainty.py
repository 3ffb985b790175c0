"""The lifter's per-joint covariance through the pipeline: lifted, tracked, smoothed, never NaN where valid."""

from __future__ import annotations

import numpy as np
import pytest
from test_lifting_multi import _with_fresh_noise
from test_multi_association import _scene  # test/pipeline is on sys.path (plain module, like synth_helpers)
from uncertainty_helpers import export_uncertainty_model

from rumpl_ros.model.runtime import Lifter
from rumpl_ros.pipeline.lifting import LiftingPipeline, PipelineConfig
from rumpl_ros.pipeline.smoothing import OneEuroConfig
from rumpl_ros.pipeline.tracking import TrackerConfig


@pytest.fixture(scope="module")
def lifters(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Lifter]:
    root = tmp_path_factory.mktemp("m")
    return {"head": Lifter(export_uncertainty_model(root / "head.ts")),
            "plain": Lifter(export_uncertainty_model(root / "plain.ts", uncertainty_width=0))}


def _assert_covariances(skeleton) -> None:
    cov = skeleton.covariance_world_m2
    assert cov is not None and cov.shape == (17, 3, 3)
    valid = skeleton.valid
    assert np.isfinite(cov[valid]).all() and np.isnan(cov[~valid]).all()
    np.testing.assert_allclose(cov[valid], np.swapaxes(cov[valid], -1, -2))
    lam = np.linalg.eigvalsh(cov[valid])
    assert (lam > 0).all()
    assert np.sqrt(lam.max(axis=-1)).min() > 1e-3 and np.sqrt(lam.max(axis=-1)).max() < 2.0  # mm .. m


def test_covariance_is_carried_through_tracking_and_smoothing(lifters: dict[str, Lifter]) -> None:
    rng = np.random.default_rng(31)
    scene = _scene(3, 4, rng)
    lifter = lifters["head"]
    config = PipelineConfig(multi_person=True, tracking=TrackerConfig(min_hits=2), smoothing=OneEuroConfig())
    pipe = LiftingPipeline(lifter, scene.cameras, config)
    raw = LiftingPipeline(lifter, scene.cameras, PipelineConfig(multi_person=True))
    for k in range(4):
        views = _with_fresh_noise(scene, rng)
        frame, plain = pipe.process(k * 33_333_333, views), raw.process(k * 33_333_333, views)
        assert len(frame.skeletons) == len(plain.skeletons) == 3
        for s in frame.skeletons:
            _assert_covariances(s)
        # the tracked and smoothed skeletons keep the lifter's covariance of this set (matched by position)
        for s in frame.skeletons:
            near = min(plain.skeletons, key=lambda p: float(np.nanmean(np.linalg.norm(
                p.joints_world_m - s.joints_world_m, axis=-1))))
            np.testing.assert_array_equal(s.covariance_world_m2, near.covariance_world_m2)
    assert {s.person_id for s in frame.skeletons} == {0, 1, 2}
    assert pipe.counters["unusable_covariances"] == 0


def test_no_covariance_without_an_uncertainty_head(lifters: dict[str, Lifter]) -> None:
    scene = _scene(2, 3, np.random.default_rng(32))
    frame = LiftingPipeline(lifters["plain"], scene.cameras, PipelineConfig(multi_person=True)).process(0, scene.views)
    assert frame.skeletons and all(s.covariance_world_m2 is None for s in frame.skeletons)


def test_an_unusable_covariance_is_unknown_and_counted(lifters: dict[str, Lifter], monkeypatch) -> None:
    scene = _scene(1, 3, np.random.default_rng(33))
    lifter = lifters["head"]
    lift = lifter.lift_arrays

    def broken(arrays, q=None):
        res = lift(arrays, q)
        cov = res.covariance_world_m2.copy()
        cov[:, 0] = np.nan  # a valid joint without a covariance
        cov[:, 1] = -np.eye(3) * 1e-4  # negative definite
        return res._replace(covariance_world_m2=cov)

    monkeypatch.setattr(lifter, "lift_arrays", broken)
    pipe = LiftingPipeline(lifter, scene.cameras, PipelineConfig(multi_person=True))
    (sk,) = pipe.process(0, scene.views).skeletons
    assert sk.valid[0] and sk.valid[1]
    assert np.isnan(sk.covariance_world_m2[:2]).all() and np.isfinite(sk.covariance_world_m2[2:][sk.valid[2:]]).all()
    assert pipe.counters["unusable_covariances"] == 2
