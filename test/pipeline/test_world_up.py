"""The lifter does not depend on which way the world frame's axes point (``world_up``).

One synthetic recording expressed in four world frames (z up, camera 0's optical frame, y up,
a tilted and offset frame: only the cameras' poses change, the 2D keypoints stay) goes through
the real ``LiftingPipeline`` with the shipped lifter: with ``world_up`` estimated (``auto``) the
skeletons are the same up to the frame change, frame by frame; a configured ``world_up`` of
``(0, 0, 1)`` gives exactly the z-up results of a lift without any frame change.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from rumpl_ros import resources
from rumpl_ros.bag.synthetic import SyntheticBagConfig, synthesize_scene
from rumpl_ros.geometry import Camera
from rumpl_ros.geometry.world_up import (
    WorldUpConfig,
    WorldUpEstimator,
    parse_world_up,
    rig_image_up,
    rotation_to_z_up,
)
from rumpl_ros.model.runtime import Lifter, PersonViews
from rumpl_ros.pipeline.lifting import LiftingPipeline, PipelineConfig
from rumpl_ros.types import Detections2D


def _axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    k = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * kx + (1 - math.cos(angle_rad)) * kx @ kx


def _frames(cams: tuple[Camera, ...]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Named world frames as ``(R, t)`` with ``p_new = R p_old + t``."""
    first = sorted(cams, key=lambda c: c.name)[0]
    return {
        "zup": (np.eye(3), np.zeros(3)),
        "camera0": (first.R, first.t),  # the world is camera 0's optical frame (x right, y down, z forward)
        "yup": (np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]), np.zeros(3)),
        "tilted": (_axis_angle([0.3, -0.8, 0.5], math.radians(25.0)), np.array([1.5, -0.7, 0.4])),
    }


def _reframed(cam: Camera, rot: np.ndarray, t: np.ndarray) -> Camera:
    """``cam`` with its pose in the frame ``p_new = rot p_old + t`` (intrinsics and images unchanged)."""
    r_new = cam.R @ rot.T
    return Camera(cam.name, cam.K, cam.D, cam.image_size, R=r_new, t=cam.t - r_new @ t,
                  distortion_model=cam.distortion_model, frame_id=cam.frame_id)


@pytest.fixture(scope="module")
def lifter() -> Lifter:
    try:
        return Lifter(resources.default_model_path())
    except resources.ResourceNotFoundError:
        pytest.skip("no shipped model")


@pytest.fixture(scope="module")
def scene():
    return synthesize_scene(SyntheticBagConfig(frames=120, cameras=3, seed=4, motion="builtin"))


def _run(lifter: Lifter, scene, cams: dict[str, Camera], world_up=None, skip: int = 0) -> tuple[list, LiftingPipeline]:
    """Skeleton joints (world metres, NaN where invalid) of every frame, and the pipeline."""
    pipe = LiftingPipeline(lifter, cams, PipelineConfig(world_up=world_up))
    out = []
    for f in range(len(scene.frame_stamps_ns)):
        views = {}
        for v, cam in enumerate(scene.cameras):
            conf = scene.confidence[f, v][None] * (f >= skip)
            views[cam.name] = Detections2D(int(scene.frame_stamps_ns[f]), cam.frame_id, scene.pixels[f, v][None], conf)
        frame = pipe.process(int(scene.frame_stamps_ns[f]), views)
        out.append(np.stack([np.where(s.valid[:, None], s.joints_world_m, np.nan) for s in frame.skeletons])
                   if frame.skeletons else np.zeros((0, 17, 3)))
    return out, pipe


def test_skeletons_are_the_same_in_every_world_frame(lifter: Lifter, scene) -> None:
    base = {c.name: c for c in scene.cameras}
    ref, ref_pipe = _run(lifter, scene, base)
    assert sum(len(f) for f in ref) > 100
    for name, (rot, t) in _frames(scene.cameras).items():
        got, pipe = _run(lifter, scene, {c.name: _reframed(c, rot, t) for c in scene.cameras})
        for a, b in zip(ref, got, strict=True):
            assert a.shape == b.shape, name
            back = (b - t) @ rot  # p_old = rot^T (p_new - t)
            np.testing.assert_array_equal(np.isnan(a), np.isnan(back), err_msg=name)
            np.testing.assert_allclose(back, a, rtol=0, atol=1e-3, err_msg=name)  # 1 mm, every joint
        up_ref, up = ref_pipe.world_up.status(), pipe.world_up.status()
        assert up.source == up_ref.source
        np.testing.assert_allclose(up.up, rot @ up_ref.up, atol=1e-9, err_msg=name)


def test_auto_finds_up_from_people_with_the_calibrated_2d_errors(lifter: Lifter, scene) -> None:
    """The synthetic scene's keypoints carry the calibrated detector error model; its world is z up."""
    _, pipe = _run(lifter, scene, {c.name: c for c in scene.cameras})
    st = pipe.world_up.status()
    assert st.source == "people" and st.settled and st.samples == 120
    assert math.degrees(math.acos(st.up @ np.array([0.0, 0.0, 1.0]))) < 8.0
    assert math.degrees(math.acos(st.people_up @ np.array([0.0, 0.0, 1.0]))) < 8.0


def test_configured_z_up_reproduces_the_lift_without_a_frame_change(lifter: Lifter, scene) -> None:
    cams = {c.name: c for c in scene.cameras}
    got, pipe = _run(lifter, scene, cams, world_up=(0.0, 0.0, 1.0))
    np.testing.assert_array_equal(pipe.world_up.world_to_lifter(), np.eye(3))
    for f in (0, 50, 119):
        persons = [PersonViews(list(scene.cameras), scene.pixels[f], scene.confidence[f])]
        want = lifter.lift(persons)
        np.testing.assert_array_equal(got[f][0], np.where(want.valid[0][:, None], want.joints_world_m[0], np.nan))


def test_configured_y_up_in_a_y_up_world_matches_z_up(lifter: Lifter, scene) -> None:
    rot, t = _frames(scene.cameras)["yup"]
    ref, _ = _run(lifter, scene, {c.name: c for c in scene.cameras}, world_up=(0.0, 0.0, 1.0))
    got, _ = _run(lifter, scene, {c.name: _reframed(c, rot, t) for c in scene.cameras}, world_up=(0.0, 1.0, 0.0))
    for a, b in zip(ref, got, strict=True):
        np.testing.assert_allclose(b @ rot, a, rtol=0, atol=1e-4)


def test_a_recording_whose_first_seconds_have_no_person(lifter: Lifter, scene,
                                                         caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="rumpl.pipeline"):
        out, pipe = _run(lifter, scene, {c.name: c for c in scene.cameras}, skip=60)
    assert all(len(f) == 0 for f in out[:60]) and all(len(f) == 1 for f in out[60:])
    st = pipe.world_up.status()
    assert st.source == "people" and st.samples == 60
    assert "from cameras" in caplog.text and "from people" in caplog.text
    for f in out[60:]:
        assert np.isfinite(f[~np.isnan(f)]).all()


def test_a_configured_up_that_the_people_contradict_is_warned_about(lifter: Lifter, scene,
                                                                    caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="rumpl.pipeline"):
        _, pipe = _run(lifter, scene, {c.name: c for c in scene.cameras}, world_up=(0.0, 1.0, 0.0))
    assert pipe.world_up.status().disagreement_deg > 60
    assert "disagrees by" in caplog.text and caplog.text.count("disagrees by") == 1


# ---------------------------------------------------------------------- the estimator alone


def test_parse_world_up() -> None:
    assert parse_world_up("auto") is None and parse_world_up(None) is None and parse_world_up("") is None
    np.testing.assert_allclose(parse_world_up("0, 0, 2"), [0, 0, 1])
    np.testing.assert_allclose(parse_world_up([0, -3, 0]), [0, -1, 0])
    for bad in ("up", "0,0", "0,0,0", "nan,0,1"):
        with pytest.raises(ValueError, match="world_up"):
            parse_world_up(bad)


@pytest.mark.parametrize("up", [(0, 0, 1), (0, 0, -1), (0, 1, 0), (0.3, -0.2, 0.9), (1, 0, 0)])
def test_rotation_to_z_up(up: tuple[float, float, float]) -> None:
    u = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    q = rotation_to_z_up(u)
    np.testing.assert_allclose(q @ u, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(q) == pytest.approx(1.0)
    if up == (0, 0, 1):
        np.testing.assert_array_equal(q, np.eye(3))


def test_the_rig_estimate_is_the_cameras_image_up(scene) -> None:
    up = rig_image_up(scene.cameras)
    assert up is not None and up @ np.array([0.0, 0.0, 1.0]) > math.cos(math.radians(25))
    est = WorldUpEstimator()
    est.set_cameras(scene.cameras)
    assert est.status().source == "cameras" and not est.status().settled
    np.testing.assert_allclose(est.up, up)


def test_estimator_is_equivariant_and_ignores_ghosts() -> None:
    rng = np.random.default_rng(0)
    joints = _standing_people(rng, 200)
    rot = _axis_angle([0.2, 0.9, -0.3], 1.1)
    a, b = WorldUpEstimator(WorldUpConfig(rig_weight=0)), WorldUpEstimator(WorldUpConfig(rig_weight=0))
    a.add_skeletons(joints)
    b.add_skeletons(joints @ rot.T)
    np.testing.assert_allclose(b.up, rot @ a.up, atol=1e-9)
    giant = joints[:1] * 5.0  # a torso over 1.2 m: not a person
    assert a.add_skeletons(giant) == 0


def _standing_people(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 17, 3) rough upright skeletons (z up) facing random directions, leaning forward up to 25 degrees."""
    base = np.zeros((17, 3))
    base[[5, 6], :] = [[0.0, 0.18, 1.45], [0.0, -0.18, 1.45]]  # shoulders (left +y)
    base[[11, 12], :] = [[0.0, 0.1, 0.95], [0.0, -0.1, 0.95]]  # hips
    out = []
    for _ in range(n):
        lean = _axis_angle([0, 1, 0], math.radians(rng.uniform(0, 25)))  # forward, about the left-right axis
        yaw = _axis_angle([0, 0, 1], rng.uniform(-math.pi, math.pi))
        out.append((base - base[11]) @ (yaw @ lean).T + rng.normal(0, 0.02, (17, 3)))
    return np.asarray(out)


def test_a_forward_lean_does_not_tilt_the_estimate() -> None:
    """People leaning forward: the torso directions alone are 12 degrees off on average; across axes fix it."""
    rng = np.random.default_rng(1)
    est = WorldUpEstimator(WorldUpConfig(rig_weight=0))
    est.add_skeletons(_standing_people(rng, 300))
    st = est.status()
    assert st.settled and st.source == "people"
    assert math.degrees(math.acos(st.up @ np.array([0.0, 0.0, 1.0]))) < 2.0


@pytest.mark.parametrize(("up", "solves"), [(None, 20), (np.array([0.0, 0.0, 1.0]), 4)])
def test_the_people_estimate_is_solved_less_often_where_it_only_checks_a_configured_up(
        up: np.ndarray | None, solves: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """600 people kept, 6 added per set: ``auto`` solves again once 5 % are new, a configured up once 25 % are."""
    rng = np.random.default_rng(2)
    est = WorldUpEstimator(WorldUpConfig(up=up, rig_weight=0))
    est.add_skeletons(_standing_people(rng, 600))
    calls = []
    solve = est._solve
    monkeypatch.setattr(est, "_solve", lambda: calls.append(1) or solve())
    for _ in range(100):  # 600 more directions
        est.add_skeletons(_standing_people(rng, 6))
    assert len(calls) == solves
    assert est.status().people_up @ np.array([0.0, 0.0, 1.0]) > 0.99
