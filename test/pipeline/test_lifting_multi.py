"""LiftingPipeline with multi-person association, tracking and smoothing (zero-correction lifter)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_multi_association import _scene  # test/pipeline is on sys.path (plain module, like synth_helpers)

from rumpl_ros.geometry import project_points_world
from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.model_file import export_model
from rumpl_ros.model.network import RumplLifter
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.pipeline.lifting import LiftingPipeline, PipelineConfig
from rumpl_ros.pipeline.smoothing import OneEuroConfig
from rumpl_ros.pipeline.tracking import TrackerConfig
from rumpl_ros.types import Detections2D


@pytest.fixture(scope="module")
def zero_lifter(tmp_path_factory: pytest.TempPathFactory) -> Lifter:
    """A lifter whose correction head is zero: its output is the robust triangulation."""
    m = RumplLifter(LifterConfig(dim=32, heads=4, vft_depth=1, pft_depth=1))
    with torch.no_grad():
        m.head_weight.zero_()
        m.head_bias.zero_()
    return Lifter(export_model(m, tmp_path_factory.mktemp("m") / "zero.ts"))


def _with_fresh_noise(scene, rng: np.random.Generator) -> dict[str, Detections2D]:
    """The scene's detections with 1 px of new noise (the people stand still)."""
    return {c: Detections2D(d.stamp_ns, d.frame_id, d.pixels + rng.normal(0, 1.0, d.pixels.shape), d.confidence,
                            d.track_ids, c) for c, d in scene.views.items()}


def test_everyone_is_lifted_in_one_call_and_keeps_an_id(zero_lifter: Lifter, monkeypatch) -> None:
    rng = np.random.default_rng(21)
    scene = _scene(3, 4, rng)
    config = PipelineConfig(multi_person=True, tracking=TrackerConfig(min_hits=2), smoothing=OneEuroConfig())
    pipe = LiftingPipeline(zero_lifter, scene.cameras, config)
    calls = []
    lift = zero_lifter.lift_arrays
    monkeypatch.setattr(zero_lifter, "lift_arrays",
                        lambda arrays, q=None: calls.append(len(arrays.ray_dirs)) or lift(arrays, q))
    frames = [pipe.process(k * 33_333_333, _with_fresh_noise(scene, rng)) for k in range(6)]
    assert calls == [3] * 6
    assert [s.person_id for s in frames[0].skeletons] == [-1, -1, -1]
    ids = [sorted(s.person_id for s in f.skeletons) for f in frames[1:]]
    assert ids == [[0, 1, 2]] * 5
    centres = {s.person_id: np.nanmean(s.joints_world_m, axis=0) for s in frames[1].skeletons}
    for s in frames[-1].skeletons:
        assert np.linalg.norm(np.nanmean(s.joints_world_m, axis=0) - centres[s.person_id]) < 0.1


def test_single_person_default_is_unchanged(zero_lifter: Lifter) -> None:
    scene = _scene(3, 4, np.random.default_rng(22))
    frame = LiftingPipeline(zero_lifter, scene.cameras).process(0, scene.views)
    assert len(frame.skeletons) <= 1
    assert all(s.person_id == -1 for s in frame.skeletons)


def test_observer_sees_each_sets_detections_and_which_people_became_which_skeleton(zero_lifter: Lifter) -> None:
    scene = _scene(3, 4, np.random.default_rng(23))
    pipe = LiftingPipeline(zero_lifter, scene.cameras, PipelineConfig(multi_person=True, tracking=TrackerConfig()))
    records = []
    pipe.observer = records.append
    views = dict(scene.views)
    views["ghost_cam"] = scene.views["cam0"]  # uncalibrated: not in the record
    frame = pipe.process(5, views)
    (rec,) = records
    assert rec.stamp_ns == 5 and set(rec.views) == set(scene.cameras)
    assert len(rec.members) == len(frame.skeletons) == 3 and set(map(frozenset, map(dict.items, rec.associations))) \
        == set(map(frozenset, map(dict.items, rec.members)))
    for members, skeleton in zip(rec.members, frame.skeletons, strict=True):
        people = {scene.truth[(c, i)] for c, i in members.items()}
        assert len(people) == 1 and -1 not in people  # each skeleton's members are one true person
        for cam, i in members.items():  # ... and that person is the skeleton: it reprojects onto its detections
            px = project_points_world(scene.cameras[cam], skeleton.joints_world_m)[0]
            err = np.nanmedian(np.linalg.norm(rec.views[cam].pixels - px[None], axis=-1), axis=-1)
            assert int(np.nanargmin(err)) == i and err[i] < 20.0


def test_shared_rays_give_the_lifter_the_arrays_it_would_build_itself(zero_lifter: Lifter) -> None:
    """The pipeline undistorts each view once; the lifter's inputs equal ``views_to_arrays`` of the same people."""
    from rumpl_ros.model.runtime import PersonViews, views_to_arrays
    from rumpl_ros.pipeline.multi_association import view_rays

    scene = _scene(4, 5, np.random.default_rng(24), seen_by={1: [0, 3]})
    pipe = LiftingPipeline(zero_lifter, scene.cameras, PipelineConfig(multi_person=True))
    records = []
    pipe.observer = records.append
    frame = pipe.process(0, scene.views)
    (rec,) = records
    groups = list(rec.members)
    assert len(groups) == 4 and sorted(len(g) for g in groups)[0] == 2  # padded: 2 to 5 views
    rays = {c: view_rays(scene.cameras[c], d) for c, d in rec.views.items()}
    mine = pipe._ray_arrays(groups, rec.views, rays)
    persons = [PersonViews([scene.cameras[c] for c in sorted(g)],
                           np.stack([rec.views[c].pixels[g[c]] for c in sorted(g)]),
                           np.stack([rec.views[c].confidence[g[c]] for c in sorted(g)])) for g in groups]
    theirs = views_to_arrays(persons)
    for name in theirs._fields:
        np.testing.assert_array_equal(getattr(mine, name), getattr(theirs, name), err_msg=name)
    direct = zero_lifter.lift(persons, pipe.world_up.world_to_lifter())  # in the lifter's frame, as the pipeline
    for k, skeleton in enumerate(frame.skeletons):
        np.testing.assert_allclose(skeleton.joints_world_m, direct.joints_world_m[k], atol=1e-9)
