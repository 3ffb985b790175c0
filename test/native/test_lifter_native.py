"""End to end: the shipped lifter gives the same joints from the kernels' preprocessing as from the references'.

``preprocessing.select("native")`` against ``select("numpy")`` (undistortion, then the
network inputs, then ``Lifter.lift_inputs``) on persons from real ``Camera`` objects
(distortion, several persons with their own cameras, damaged keypoints, an unseen
person): joints within 1e-6 m, validity, view counts, output confidences and the
triangulation (1e-9 m) equal.
"""

from __future__ import annotations

import numpy as np
import pytest

from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world
from rumpl_ros.model import preprocessing
from rumpl_ros.model.runtime import Lifter, LiftResult, PersonViews, joint_confidence

from . import scenes


def _rig(n: int, rng: np.random.Generator) -> list[Camera]:
    cams = []
    for i in range(n):
        f = rng.uniform(800, 1600)
        K = np.array([[f, 0, 960 + rng.normal(0, 5)], [0, f, 540 + rng.normal(0, 5)], [0, 0, 1]])
        az = 2 * np.pi * i / n + rng.uniform(-0.2, 0.2)
        eye = np.array([4.5 * np.cos(az), 4.5 * np.sin(az), rng.uniform(1.5, 2.8)])
        R = look_at_rotation(eye, np.array([0.0, 0.0, 1.0]))
        D = np.array([-0.1, 0.02, 0.0005, -0.0003, 0.0])
        cams.append(Camera(f"cam{i}", K, D, (1920, 1080), R=R, t=-R @ eye))
    return cams


def _person(cams: list[Camera], rng: np.random.Generator, damaged: bool) -> PersonViews:
    v = len(cams)
    joints = rng.normal(0, 0.3, (17, 3)) + np.array([rng.normal(0, 0.4), rng.normal(0, 0.4), 1.0])
    px = np.stack([project_points_world(c, joints)[0] for c in cams]) + rng.normal(0, 2.0, (v, 17, 2))
    conf = rng.uniform(0.35, 1.0, (v, 17))
    if damaged:
        px[rng.random((v, 17)) < 0.1] = np.nan
        conf[rng.random((v, 17)) < 0.15] = rng.uniform(0.0, 0.3)
        if v >= 3:
            px[0, :5] += rng.normal(0, 120, (5, 2))  # an outlier view
        conf[1:, 9] = 0.0  # one view only
    return PersonViews(cams, px, conf)


@pytest.fixture(scope="module")
def lifter() -> Lifter:
    return Lifter(threads=1)


def _batches() -> list[list[PersonViews]]:
    rng = np.random.default_rng(2027)
    cams = _rig(6, rng)
    unseen = _person(cams[:2], rng, False)
    unseen = unseen._replace(confidence=np.zeros_like(unseen.confidence))
    return [
        [_person(cams[:4], rng, False)],
        [_person(cams[:1], rng, False)],
        [_person(cams[:4], rng, True), _person(cams[2:5], rng, True), _person(cams, rng, False), unseen],
        [_person(cams[i : i + 2], rng, i % 2 == 0) for i in range(5)],
    ]


def _lift(lifter: Lifter, persons: list[PersonViews], prep: preprocessing.Preprocessing) -> LiftResult:
    """``Lifter.lift`` with the preprocessing ``prep`` (``Lifter.lift_arrays``, from its public pieces)."""
    arrays = scenes.rays_from_views(persons, prep.normalize)
    inp = prep.build_inputs(*arrays)
    joints = lifter.lift_inputs(inp)
    valid = inp.observed & np.all(np.isfinite(joints), axis=-1)
    conf = np.where(valid, joint_confidence(arrays[2], arrays[3]), 0.0)
    return LiftResult(np.where(valid[..., None], joints, np.nan), conf, valid, inp.triangulated_world,
                      arrays[3].sum(axis=1))  # fmt: skip


def test_lift_is_the_same_with_and_without_the_kernel(lifter: Lifter, lift_prep_calls: list[int]) -> None:
    calls = lift_prep_calls
    for persons in _batches():
        n = len(calls)
        got = _lift(lifter, persons, preprocessing.select("native"))
        assert len(calls) == n + 1, "the lift did not use the kernel"
        want = _lift(lifter, persons, preprocessing.select("numpy"))
        assert len(calls) == n + 1
        np.testing.assert_array_equal(got.valid, want.valid)
        np.testing.assert_array_equal(got.num_views, want.num_views)
        np.testing.assert_allclose(got.joints_world_m, want.joints_world_m, atol=1e-6, rtol=0, equal_nan=True)
        np.testing.assert_allclose(got.confidence, want.confidence, atol=1e-12, rtol=0)
        np.testing.assert_allclose(
            got.triangulated_world_m, want.triangulated_world_m, atol=1e-9, rtol=1e-9, equal_nan=True
        )
        assert np.isfinite(got.joints_world_m[got.valid]).all()
        runtime = lifter.lift(persons)  # (_lift follows the runtime: same joints, to the rays' rounding)
        np.testing.assert_array_equal(runtime.valid, want.valid)
        np.testing.assert_allclose(runtime.joints_world_m, want.joints_world_m, atol=1e-6, rtol=0, equal_nan=True)
