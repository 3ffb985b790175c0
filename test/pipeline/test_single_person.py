"""Single-person mode (the default) with several people in view: one person, the same in every view."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_multi_association import _detect, _people, _rig, _scene  # test/pipeline is on sys.path

from rumpl_ros.geometry import Camera
from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.model_file import export_model
from rumpl_ros.model.network import RumplLifter
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.pipeline.association import Association, associate_single, best_person
from rumpl_ros.pipeline.lifting import LiftingPipeline
from rumpl_ros.types import Detections2D, SkeletonFrame


@pytest.fixture(scope="module")
def zero_lifter(tmp_path_factory: pytest.TempPathFactory) -> Lifter:
    """A lifter whose correction head is zero: its output is the robust triangulation."""
    m = RumplLifter(LifterConfig(dim=32, heads=4, vft_depth=1, pft_depth=1))
    with torch.no_grad():
        m.head_weight.zero_()
        m.head_bias.zero_()
    return Lifter(export_model(m, tmp_path_factory.mktemp("m") / "zero.ts"))


def _crowd(num_people: int, num_cameras: int, rng: np.random.Generator
           ) -> tuple[dict[str, Camera], dict[str, Detections2D], np.ndarray]:
    """Cameras, one set's detections (people in a random order per view) and the (P, 17, 3) true joints."""
    cams = _rig(num_cameras, rng)
    joints = _people(num_people, rng)
    px, conf = _detect(cams, joints, rng)
    views = {}
    for v, cam in enumerate(cams):
        order = rng.permutation(num_people)
        views[cam.name] = Detections2D(0, "", px[order, v], conf[order, v], camera=cam.name)
    return {c.name: c for c in cams}, views, joints


def _error_to_nearest_person_m(frame: SkeletonFrame, truth: np.ndarray) -> float:
    """Largest joint error of the frame's skeletons, each against the true person nearest to it, metres."""
    worst = 0.0
    for s in frame.skeletons:
        err = np.linalg.norm(s.joints_world_m[None, s.valid] - truth[:, s.valid], axis=-1)  # (P, valid joints)
        worst = max(worst, float(err.max(axis=1).min()))
    return worst


def test_default_settings_never_make_a_skeleton_of_different_people(zero_lifter: Lifter) -> None:
    rng = np.random.default_rng(41)
    errors, mixed_before = [], []
    for _ in range(12):
        cameras, views, truth = _crowd(3, 4, rng)
        frame = LiftingPipeline(zero_lifter, cameras).process(0, views)
        assert len(frame.skeletons) == 1
        errors.append(_error_to_nearest_person_m(frame, truth))
        old = LiftingPipeline(zero_lifter, cameras, associate=lambda v: associate_single(v, min_keypoints=3))
        mixed_before.append(_error_to_nearest_person_m(old.process(0, views), truth))
    assert max(errors) < 0.3, errors
    assert max(mixed_before) > 0.3  # the per-view most confident person mixes people in these scenes


def test_the_person_seen_by_the_most_cameras_wins_over_a_more_confident_one(zero_lifter: Lifter) -> None:
    scene = _scene(2, 4, np.random.default_rng(42), seen_by={1: [0, 1]})
    views = {}
    for c, det in scene.views.items():  # person 1 (two views) twice as confident as person 0 (four views)
        scale = np.array([1.0 if scene.truth.get((c, i)) == 1 else 0.5 for i in range(det.num_persons)])
        views[c] = Detections2D(0, "", det.pixels, det.confidence * scale[:, None], camera=c)
    pipe = LiftingPipeline(zero_lifter, scene.cameras)
    records = []
    pipe.observer = records.append
    frame = pipe.process(0, views)
    assert len(frame.skeletons) == 1
    (members,) = records[0].members
    assert len(members) == 4 and {scene.truth[(c, i)] for c, i in members.items()} == {0}
    assert pipe.counters["persons_not_lifted_single_person"] == 1
    assert pipe.counters["sets_limited"] == 0  # a policy, not a cut


def test_best_person_breaks_view_ties_by_summed_confidence() -> None:
    det = Detections2D(0, "", np.zeros((2, 17, 2)), np.array([[0.5] * 17, [0.6] * 17]))
    views = {"a": det, "b": det}
    low, high = Association({"a": 0, "b": 0}), Association({"a": 1, "b": 1})
    assert best_person([low, high], views) == [high]
    assert best_person([Association({"a": 1}), low], views) == [low]
    assert best_person([], views) == []
