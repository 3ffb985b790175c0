"""The pair-cost kernel (``native.pair_costs``, ``preprocessing.select("native").pair_costs``) against
the numpy reference ``multi_association._pair_list_costs``.

Seeded random detection sets with the hard cases (missing joints, zero weights, detections
without any weight, tied weights and distances, parallel rays, rays pointing away from each
other, rays that meet exactly, garbage directions where the weight is 0), with and without the
mirror permutation, with and without the variant flags, several ``min_common``: the costs are
the reference's bit for bit where numpy's products round as the kernel's (its einsum order, a
BLAS with FMA; checked here on the same data), else to 1e-12, with the same NaN pattern and the
same mirror flags. Then the associations of synthetic crowds (the soak scene's generator,
8 cameras x 6 people, and smaller ones) are the same with the kernel and with the reference.
Inputs the kernel declines go to the reference inside the ``select`` wrapper.
"""

from __future__ import annotations

import logging
from fractions import Fraction

import numpy as np
import pytest

from rumpl_ros.bag.synthetic import SyntheticBagConfig, builtin_motion, synthesize_scene
from rumpl_ros.model import preprocessing
from rumpl_ros.model.errors import ModelError
from rumpl_ros.native import pair_costs as native_pair_costs
from rumpl_ros.pipeline import multi_association
from rumpl_ros.pipeline.multi_association import MultiViewAssociator, _pair_list_costs, _pair_tables
from rumpl_ros.skeleton import COCO17_FLIP
from rumpl_ros.types import Detections2D

NEEDS_KERNEL = False  # (test/native/conftest.py: this module skips on its own kernel instead)
pytestmark = pytest.mark.skipif(
    not native_pair_costs.available(),
    reason=f"the pair-cost kernel is not built here: {native_pair_costs.unavailable_reason()}",
)

J = 17
FLIP = np.asarray(COCO17_FLIP)


def _random_set(rng: np.random.Generator, n: int = 40, k: int = 6) -> tuple[np.ndarray, ...]:
    """(centres, cam_of, dirs, weights, ia, ib) of n detections in k cameras with the hard cases."""
    a = np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.uniform(-0.2, 0.2, k)
    centres = np.stack([4.5 * np.cos(a), 4.5 * np.sin(a), rng.uniform(1.5, 2.8, k)], axis=1)
    cam_of = np.concatenate([np.arange(k), rng.integers(0, k, n - k)])
    people = rng.uniform([-2, -2, 0], [2, 2, 1.8], (6, J, 3))  # points the rays aim at
    target = people[rng.integers(0, len(people), n)] + rng.normal(0, 0.03, (n, J, 3))
    exact = rng.random(n) < 0.3  # rays through the exact points: distances 0 (ties)
    target[exact] = people[rng.integers(0, len(people), exact.sum())]
    dirs = target - centres[cam_of][:, None]
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    away = rng.random((n, J)) < 0.05  # pointing away from the room
    dirs[away] *= -1
    weights = rng.choice([0.25, 0.5, 1.0], (n, J)) if rng.random() < 0.5 else rng.uniform(0.05, 1.0, (n, J))
    weights[rng.random((n, J)) < 0.2] = 0.0  # missing joints
    weights[rng.integers(0, n, 2)] = 0.0  # detections without any weight
    ia, ib = np.nonzero(np.triu(cam_of[:, None] != cam_of[None, :], k=1))
    for m in rng.choice(len(ia), 12, replace=False):  # parallel rays: b's joints along a's
        dirs[ib[m], : J // 2] = dirs[ia[m], : J // 2] * rng.choice([1.0, -1.0])
    garbage = weights == 0
    dirs[garbage & (rng.random((n, J)) < 0.5)] = np.nan  # anything where the weight is 0
    dirs[garbage & (rng.random((n, J)) < 0.3)] = 7.0
    return centres, cam_of, dirs, weights, ia, ib


def _fma(a: float, b: float, c: float) -> float:
    return float(Fraction(a) * Fraction(b) + Fraction(c))  # one rounding, as fma()


def _numpy_rounds_as_the_kernel(centres: np.ndarray, cam_of: np.ndarray, dirs: np.ndarray, weights: np.ndarray
                                ) -> bool:
    """Whether the reference's tables of these inputs are the kernel's roundings (``pair_costs.c``)."""
    d = np.where(np.isfinite(dirs), dirs, 0.0)
    t = _pair_tables(centres, cam_of, d, weights, [np.arange(J), FLIP])
    dc = (d[:, None, :, 0] * centres[None, :, None, 0] + d[:, None, :, 2] * centres[None, :, None, 2]
          ) + d[:, None, :, 1] * centres[None, :, None, 1]
    own = dc[np.arange(len(d)), cam_of][:, None]
    if not np.array_equal(t.away, (own - dc).reshape(t.away.shape)):
        return False
    gram = t.dir_dot_dir.reshape(2, len(d), len(d), J)
    rng = np.random.default_rng(0)
    for _ in range(300):
        f, a, b, j = rng.integers(0, 2), *rng.integers(0, len(d), 2), rng.integers(0, J)
        x, y = d[a, j], d[b, (np.arange(J), FLIP)[f][j]]
        if gram[f, a, b, j] != _fma(x[2], y[2], _fma(x[1], y[1], x[0] * y[0])):
            return False
    return True


def _assert_same(got: tuple[np.ndarray, np.ndarray], want: tuple[np.ndarray, np.ndarray], exact: bool) -> None:
    np.testing.assert_array_equal(np.isnan(got[0]), np.isnan(want[0]))
    if exact:
        np.testing.assert_array_equal(got[0], want[0])
    else:
        np.testing.assert_allclose(got[0], want[0], rtol=1e-12, atol=0)
    np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("seed", range(8))
def test_kernel_equals_the_reference_on_random_sets(seed: int) -> None:
    rng = np.random.default_rng(seed)
    centres, cam_of, dirs, weights, ia, ib = _random_set(rng, n=int(rng.integers(12, 50)))
    exact = _numpy_rounds_as_the_kernel(centres, cam_of, dirs, weights)
    for flip in (FLIP, None):
        for min_common in (0, 1, 3, 10):
            want = _pair_list_costs(centres, cam_of, dirs, weights, ia, ib, min_common, flip, with_variant=True)
            got = native_pair_costs.pair_list_costs(centres, cam_of, dirs, weights, ia, ib, min_common, flip, True)
            assert got is not None
            assert got[0].dtype == np.float64 and got[1].dtype == bool and got[0].shape == ia.shape
            _assert_same(got, want, exact)
            assert np.isnan(want[0]).any() and np.isfinite(want[0]).any()
            if flip is not None:
                assert want[1].any() and not want[1].all()
            cost_only = preprocessing.select("native").pair_costs(centres, cam_of, dirs, weights, ia, ib,
                                                                  min_common, flip)
            assert isinstance(cost_only, np.ndarray)
            np.testing.assert_array_equal(cost_only, got[0])


def test_kernel_takes_views_of_other_dtypes_and_orders() -> None:
    centres, cam_of, dirs, weights, ia, ib = _random_set(np.random.default_rng(11))
    want = _pair_list_costs(centres, cam_of, dirs, weights, ia, ib, 3, FLIP, with_variant=True)
    got = native_pair_costs.pair_list_costs(centres.tolist(), cam_of.astype(np.int32), np.asfortranarray(dirs),
                                            np.asfortranarray(weights), ia.astype(np.int32), ib, 3, list(FLIP), True)
    assert got is not None
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_no_pairs() -> None:
    centres, cam_of, dirs, weights, _, _ = _random_set(np.random.default_rng(2))
    none = np.zeros(0, dtype=np.int64)
    cost, mirrored = preprocessing.select("native").pair_costs(centres, cam_of, dirs, weights, none, none, 3, FLIP,
                                                               with_variant=True)
    assert cost.shape == mirrored.shape == (0,)


@pytest.mark.parametrize("case", ["negative weight", "nan weight", "inf centre", "nan direction", "many joints"])
def test_inputs_the_kernel_declines_go_to_the_reference(case: str) -> None:
    centres, cam_of, dirs, weights, ia, ib = _random_set(np.random.default_rng(5))
    flip = FLIP
    weights = weights.copy()
    if case == "negative weight":
        weights[3, 4] = -0.5
    elif case == "nan weight":
        weights[3, 4] = np.nan
    elif case == "inf centre":
        centres = centres.copy()
        centres[1, 2] = np.inf
    elif case == "nan direction":
        weights[3, 4] = 1.0
        dirs = dirs.copy()
        dirs[3, 4] = np.nan
    else:
        dirs, weights = np.tile(dirs, (1, 5, 1)), np.tile(weights, (1, 5))  # 85 joints
        flip = None
    assert native_pair_costs.pair_list_costs(centres, cam_of, dirs, weights, ia, ib, 3, flip) is None
    with np.errstate(invalid="ignore"):
        want = _pair_list_costs(centres, cam_of, dirs, weights, ia, ib, 3, flip, with_variant=True)
        got = preprocessing.select("native").pair_costs(centres, cam_of, dirs, weights, ia, ib, 3, flip,
                                                        with_variant=True)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_bad_indices_are_refused() -> None:
    centres, cam_of, dirs, weights, ia, ib = _random_set(np.random.default_rng(6))
    with pytest.raises(RuntimeError, match="bad arguments"):
        native_pair_costs.pair_list_costs(centres, cam_of, dirs, weights, ia, ia, 3, FLIP)  # same camera
    with pytest.raises(RuntimeError, match="bad arguments"):
        native_pair_costs.pair_list_costs(centres, cam_of, dirs, weights, ia, ib + len(weights), 3, FLIP)


# --------------------------------------------------------------------------- associations


def _crowd_sets(cameras: int, people: int, seed: int, frames: int) -> tuple[dict, list[dict[str, Detections2D]]]:
    """Camera name -> camera and ``frames`` detection sets of the soak scene's generator (built-in motion)."""
    cfg = SyntheticBagConfig(frames=frames, cameras=cameras, people=people, seed=seed)
    scene = synthesize_scene(cfg, motions=[builtin_motion(frames + 10)])
    cams = {c.name: c for c in scene.cameras}
    sets = [{c.name: Detections2D(0, "", scene.people_pixels[f, v], scene.people_confidence[f, v], camera=c.name)
             for v, c in enumerate(scene.cameras)} for f in range(frames)]
    return cams, sets


def _associate_all(monkeypatch: pytest.MonkeyPatch, kind: str, cams: dict, sets: list[dict]) -> list:
    """The associations of the sets, one associator carried through them, with the pair costs of ``kind``."""
    chosen = preprocessing.select(kind)
    calls: list[int] = []

    def pair_costs(*args: object, **kwargs: object) -> object:
        calls.append(1)
        return chosen.pair_costs(*args, **kwargs)

    prep = preprocessing.select("auto")._replace(pair_costs=pair_costs)
    monkeypatch.setattr(multi_association.preprocessing, "select", lambda kind="auto": prep)
    associator = MultiViewAssociator(cams)
    out = [associator.associate(views) for views in sets]
    monkeypatch.undo()
    assert calls
    return out


@pytest.mark.parametrize(("cameras", "people", "seed"), [(8, 6, 0), (5, 4, 1), (3, 6, 2), (6, 2, 3)])
def test_associations_are_the_same_with_the_kernel(monkeypatch: pytest.MonkeyPatch, cameras: int, people: int,
                                                   seed: int) -> None:
    cams, sets = _crowd_sets(cameras, people, seed, frames=6)
    native = _associate_all(monkeypatch, "native", cams, sets)
    numpy = _associate_all(monkeypatch, "numpy", cams, sets)
    assert native == numpy
    assert sum(len(a) for a in native) > 0


def test_pair_costs_of_a_set_are_the_same_with_the_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    cams, sets = _crowd_sets(8, 6, 0, frames=3)
    for views in sets:
        got = {}
        for kind in ("native", "numpy"):
            prep = preprocessing.select(kind)
            monkeypatch.setattr(multi_association.preprocessing, "select", lambda kind="auto", prep=prep: prep)
            got[kind] = multi_association.pair_costs(views, cams)
            monkeypatch.undo()
        np.testing.assert_array_equal(got["native"].cost_m, got["numpy"].cost_m)
        assert got["native"].cameras == got["numpy"].cameras and np.isfinite(got["native"].cost_m).any()


# --------------------------------------------------------------------------- selection


def test_selection_of_the_pair_costs(monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    assert preprocessing.select("numpy").pair_costs is _pair_list_costs
    assert preprocessing.select("native").pair_costs is preprocessing._native_pair_costs
    if preprocessing.select("auto").name == "native":
        assert preprocessing.select("auto").pair_costs is preprocessing._native_pair_costs
    monkeypatch.setattr(preprocessing, "_SELECTED", {})
    monkeypatch.setattr(native_pair_costs, "available", lambda: False)
    monkeypatch.setattr(native_pair_costs, "unavailable_reason", lambda: "no compiler here")
    with pytest.raises(ModelError, match="pair-cost kernel: no compiler here"):
        preprocessing.select("native")
    with caplog.at_level(logging.INFO, logger="rumpl.preprocessing"):
        auto = preprocessing.select("auto")
    assert auto.name == "numpy" and auto.pair_costs is _pair_list_costs
    assert "pair-cost kernel: no compiler here" in auto.reason
    assert any("pair-cost kernel: no compiler here" in r.message for r in caplog.records)
