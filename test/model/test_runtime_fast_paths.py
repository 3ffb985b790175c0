"""The runtime's fast paths give what its general paths give.

* one person whose views are distinct cameras: ``views_to_arrays`` skips the regrouping
  of slots by camera (``_Layout.direct``); the arrays must be bit-identical to the
  general path's;
* the lift of one person alone equals its lift inside a batch (within 1e-5 m);
* ``build_inputs`` with the default triangulation (shared (V,) focal lengths, no
  re-check of valid points) equals the same triangulation passed explicitly.

Persons with NaN keypoints, zero / NaN confidences, missing joints and views, at 1, 2,
4 and 8 views. The equality with the code before the speed work is
``test_lifter_reference.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from lifter_cases import _person, rig  # test/model is on sys.path (no __init__)

from rumpl_ros import resources
from rumpl_ros.model import runtime
from rumpl_ros.model.features import build_inputs, default_triangulator
from rumpl_ros.model.runtime import Lifter, PersonViews, views_to_arrays

KINDS = ("clean", "damaged", "nan_conf", "unseen", "all_nan")


def _persons(v: int, seed: int) -> list[PersonViews]:
    rng = np.random.default_rng(seed)
    cams = rig(v, seed=v + 40)
    return [_person(cams, rng, kind) for kind in KINDS]


def _general_layout(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``views_to_arrays`` take the general (regrouping) path for every layout."""
    layout = runtime._layout
    monkeypatch.setattr(runtime, "_layout", lambda persons: layout(persons)._replace(direct=False))


@pytest.fixture(scope="module")
def lifter() -> Lifter:
    try:
        path = resources.default_model_path()
    except resources.ResourceNotFoundError:
        pytest.skip("no shipped model")
    return Lifter(path, threads=1)


@pytest.mark.parametrize("v", [1, 2, 4, 8])
def test_one_person_rays_are_those_of_the_general_path(v: int, monkeypatch: pytest.MonkeyPatch) -> None:
    persons = _persons(v, seed=v)
    fast = [views_to_arrays([p]) for p in persons]
    assert all(runtime._layout([p]).direct for p in persons)
    _general_layout(monkeypatch)
    for p, got in zip(persons, fast, strict=True):
        want = views_to_arrays([p])
        for name, a, b in zip(got._fields, got, want, strict=True):
            assert a.shape == b.shape and a.dtype == b.dtype, name
            np.testing.assert_array_equal(a, b, err_msg=name)  # NaN where NaN


def test_a_person_seeing_one_camera_twice_takes_the_general_path() -> None:
    cams = rig(3, seed=7)
    p = _person([cams[0], cams[1], cams[0]], np.random.default_rng(1), "damaged")
    assert not runtime._layout([p]).direct
    arrays = views_to_arrays([p])
    assert arrays.ray_dirs.shape == (1, 3, 17, 3)
    assert arrays.joint_mask[0, 0].any()


@pytest.mark.parametrize("v", [2, 8])
def test_one_person_lifts_as_in_a_batch(v: int, lifter: Lifter) -> None:
    persons = _persons(v, seed=10 + v)
    batch = lifter.lift(persons)
    for i, p in enumerate(persons):
        alone = lifter.lift([p])
        np.testing.assert_array_equal(alone.valid[0], batch.valid[i])
        np.testing.assert_array_equal(alone.num_views[0], batch.num_views[i])
        np.testing.assert_allclose(alone.joints_world_m[0], batch.joints_world_m[i], atol=1e-5, rtol=0)
        np.testing.assert_allclose(alone.confidence[0], batch.confidence[i], atol=1e-12, rtol=0)
        np.testing.assert_allclose(alone.triangulated_world_m[0], batch.triangulated_world_m[i], atol=1e-9, rtol=0)
        assert np.isnan(alone.joints_world_m[0][~alone.valid[0]]).all()


@pytest.mark.parametrize("v", [2, 4, 8])
@pytest.mark.parametrize("batch", [1, 3])
def test_default_triangulation_inputs_equal_the_explicit_triangulator(v: int, batch: int) -> None:
    persons = _persons(v, seed=20 + v)[:batch]
    arrays = views_to_arrays(persons)
    got = build_inputs(*arrays)
    want = build_inputs(*arrays, triangulator=default_triangulator)
    for name, a, b in zip(got._fields, got, want, strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)
