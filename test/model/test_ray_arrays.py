"""``views_to_arrays``: batching persons and caching camera layouts change no value."""

from __future__ import annotations

import numpy as np
from lifter_cases import rig  # test/model is on sys.path (no __init__)

from rumpl_ros.geometry import project_points_world
from rumpl_ros.model import runtime
from rumpl_ros.model.runtime import PersonViews, views_to_arrays


def _person(cams: list, seed: int) -> PersonViews:
    rng = np.random.default_rng(seed)
    joints = rng.normal(0, 0.3, (17, 3)) + np.array([0.0, 0.0, 1.0])
    px = np.stack([project_points_world(c, joints)[0] for c in cams]) + rng.normal(0, 2, (len(cams), 17, 2))
    px[rng.random((len(cams), 17)) < 0.1] = np.nan
    return PersonViews(cams, px, rng.uniform(0.0, 1.0, (len(cams), 17)))


def _assert_same(a: runtime.RayArrays, b: runtime.RayArrays) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_a_batch_equals_each_person_alone() -> None:
    """Persons sharing some cameras, in other orders and counts: each row is that person's own arrays."""
    cams = rig(6, seed=4)
    persons = [_person(cams[:4], 0), _person([cams[5], cams[0]], 1), _person(cams, 2), _person(cams[3:4], 3)]
    batch = views_to_arrays(persons)
    v = batch.ray_dirs.shape[1]
    assert v == 6
    for i, person in enumerate(persons):
        alone = views_to_arrays([person])
        n = len(person.cameras)
        for got, want in zip(batch, alone, strict=True):
            np.testing.assert_allclose(got[i, :n], want[0], rtol=0, atol=1e-12)
        assert not batch.joint_mask[i, n:].any()  # padding views observe nothing
        np.testing.assert_array_equal(batch.projections[i, n:], np.broadcast_to(np.eye(3, 4), (v - n, 3, 4)))
        assert (batch.focal_px[i, n:] == 1.0).all() and (batch.cam_centres[i, n:] == 0.0).all()


def test_cached_layout_and_equal_camera_copies_give_the_same_arrays() -> None:
    cams = rig(4, seed=7)
    persons = [_person(cams, 5), _person(cams[1:], 6)]
    first = views_to_arrays(persons)
    _assert_same(views_to_arrays(persons), first)  # second call: cached layout
    copies = [c.with_pose(c.R, c.t) for c in cams]
    moved = [PersonViews(copies, persons[0].pixels, persons[0].confidence),
             PersonViews(copies[1:], persons[1].pixels, persons[1].confidence)]  # fmt: skip
    _assert_same(views_to_arrays(moved), first)


def test_layout_cache_is_bounded_and_tracks_camera_identity() -> None:
    base = rig(3, seed=9)
    for k in range(runtime._LAYOUT_CACHE_SIZE + 10):
        cams = [c.with_pose(c.R, c.t + np.array([0.01 * k, 0.0, 0.0])) for c in base]
        arrays = views_to_arrays([_person(cams, k)])
        np.testing.assert_allclose(arrays.cam_centres[0], [c.centre_world for c in cams], rtol=0, atol=1e-12)
    assert len(runtime._LAYOUTS) <= runtime._LAYOUT_CACHE_SIZE
