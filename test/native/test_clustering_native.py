"""The clustering kernel (``native.clustering``, ``preprocessing.select("native").merge_clusters``) against
the numpy reference ``multi_association._merge_clusters``.

Seeded random (state, link) built by ``_cluster`` itself (random pair costs with NaN unknowns,
inf same-camera vetoes, costs over the gate, track-hint bonuses, equal costs on purpose, N from
1 to 80): the same labels and the same ``state`` and ``link`` afterwards, bit for bit. Inputs the
kernel declines (a NaN link, arrays it cannot update in place, N = 0) go to the reference inside
the ``select`` wrapper. Then the associations of synthetic crowds (the soak scene's generator,
8 cameras x 6 people, and smaller ones) are the same with the kernel and with the reference.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from rumpl_ros.bag.synthetic import SyntheticBagConfig, builtin_motion, synthesize_scene
from rumpl_ros.model import preprocessing
from rumpl_ros.model.errors import ModelError
from rumpl_ros.native import clustering as native_clustering
from rumpl_ros.pipeline import multi_association
from rumpl_ros.pipeline.multi_association import MultiViewAssociator, _merge_clusters, associate_multi
from rumpl_ros.types import Detections2D

NEEDS_KERNEL = False  # (test/native/conftest.py: this module skips on its own kernel instead)
pytestmark = pytest.mark.skipif(
    not native_clustering.available(),
    reason=f"the clustering kernel is not built here: {native_clustering.unavailable_reason()}",
)

GATE_M = 0.25


def _random_costs(rng: np.random.Generator, n: int, ties: bool) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """(names, gate_cost, rank_cost) of n detections as ``_group`` passes them to ``_cluster``."""
    k = int(rng.integers(2, 9))
    cam = np.concatenate([np.arange(min(k, n)), rng.integers(0, k, max(n - k, 0))])[:n]
    rng.shuffle(cam)
    # ties: few distinct values, so many equal costs and equal means
    cost = rng.integers(0, 6, (n, n)) * 0.05 if ties else rng.uniform(0.0, 0.4, (n, n))
    cost = np.triu(cost, 1)
    cost = cost + cost.T
    unknown = np.triu(rng.random((n, n)) < rng.uniform(0.0, 0.4), 1)
    cost[unknown | unknown.T] = np.nan
    veto = np.triu(rng.random((n, n)) < 0.05, 1)  # pairs vetoed by the ghost check
    cost[veto | veto.T] = 1e3
    cost[cam[:, None] == cam[None, :]] = np.inf
    cost[np.diag_indices(n)] = np.nan
    hint = np.triu(rng.random((n, n)) < 0.2, 1)
    hint = (hint | hint.T) & np.isfinite(cost)
    rank = np.where(hint, np.maximum(cost - 0.02, 0.0), cost)
    return tuple(f"cam{c}" for c in cam), cost, rank


def _cluster_inputs(names: tuple[str, ...], gate: np.ndarray, rank: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (state, link) that ``_cluster`` hands to its merges."""
    seen: list[tuple[np.ndarray, np.ndarray]] = []

    def spy(state: np.ndarray, link: np.ndarray) -> np.ndarray:
        seen.append((state.copy(), link.copy()))
        return _merge_clusters(state, link)

    real = preprocessing.select
    prep = real("numpy")._replace(merge_clusters=spy)
    multi_association.preprocessing.select = lambda kind="auto": prep
    try:
        multi_association._cluster(names, gate, rank, GATE_M)
    finally:
        multi_association.preprocessing.select = real
    assert len(seen) == 1
    return seen[0]


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


def _run_both(state: np.ndarray, link: np.ndarray) -> None:
    """Kernel and reference on copies of (state, link): same labels, same arrays afterwards, bit for bit."""
    s_ref, l_ref, s_ker, l_ker = state.copy(), link.copy(), state.copy(), link.copy()
    with np.errstate(invalid="ignore"):
        want = _merge_clusters(s_ref, l_ref)
    got = native_clustering.merge_clusters(s_ker, l_ker)
    assert got is not None and got.dtype == np.int64
    np.testing.assert_array_equal(got, want)
    assert _bits(s_ker) == _bits(s_ref)
    assert _bits(l_ker) == _bits(l_ref)


@pytest.mark.parametrize("seed", range(40))
def test_kernel_equals_the_reference_on_random_sets(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.choice([1, 2, 3, 5, 12, 30, 46, 64, 80]))
    state, link = _cluster_inputs(*_random_costs(rng, n, ties=seed % 2 == 0))
    _run_both(state, link)
    got = preprocessing.select("native").merge_clusters(state.copy(), link.copy())
    np.testing.assert_array_equal(got, _merge_clusters(state.copy(), link.copy()))


def test_merges_happen_and_ties_are_taken_in_row_major_order() -> None:
    rng = np.random.default_rng(100)
    names, gate, rank = _random_costs(rng, 46, ties=True)
    state, link = _cluster_inputs(names, gate, rank)
    want = _merge_clusters(state.copy(), link.copy())
    assert 1 < len(set(want.tolist())) < 46  # some merges, not all
    _run_both(state, link)
    # every pair linked at the same cost: the merge order is the row-major order alone
    n = 20
    names = tuple(f"cam{d}" for d in range(n))
    same = np.full((n, n), 0.1)
    same[np.diag_indices(n)] = np.nan
    _run_both(*_cluster_inputs(names, same, same))


def test_negative_and_zero_costs() -> None:
    rng = np.random.default_rng(7)
    names, gate, rank = _random_costs(rng, 30, ties=False)
    rank = np.where(np.isfinite(rank), rank - 0.2, rank)  # negative and -0.0 means
    rank[np.isclose(rank, 0.0)] = -0.0
    _run_both(*_cluster_inputs(names, gate, rank))


@pytest.mark.parametrize("case", ["nan link", "float32", "non-contiguous", "read-only"])
def test_inputs_the_kernel_declines_go_to_the_reference(case: str) -> None:
    state, link = _cluster_inputs(*_random_costs(np.random.default_rng(3), 24, ties=True))
    finite = np.argwhere(np.isfinite(link))
    if case == "nan link":
        a, b = finite[len(finite) // 2]
        link[a, b] = link[b, a] = np.nan
    elif case == "float32":
        state, link = state.astype(np.float32), link.astype(np.float32)
    elif case == "non-contiguous":
        state, link = np.asfortranarray(state), np.asfortranarray(link)
    else:
        state.flags.writeable = link.flags.writeable = False
    assert native_clustering.merge_clusters(state, link) is None
    if case == "read-only":
        with pytest.raises(ValueError):
            preprocessing.select("native").merge_clusters(state, link)
        return
    s_ref, l_ref = state.copy(order="A"), link.copy(order="A")
    s_got, l_got = state.copy(order="A"), link.copy(order="A")
    with np.errstate(invalid="ignore", divide="ignore"):
        want = _merge_clusters(s_ref, l_ref)
        got = preprocessing.select("native").merge_clusters(s_got, l_got)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(s_got, s_ref)
    np.testing.assert_array_equal(l_got, l_ref)


def test_no_clusters_fail_as_the_reference() -> None:
    empty_state, empty_link = np.zeros((0, 0, 3)), np.zeros((0, 0))
    assert native_clustering.merge_clusters(empty_state, empty_link) is None
    with pytest.raises(ValueError):
        _merge_clusters(empty_state.copy(), empty_link.copy())
    with pytest.raises(ValueError):
        preprocessing.select("native").merge_clusters(empty_state, empty_link)


# --------------------------------------------------------------------------- associations


def _crowd_sets(cameras: int, people: int, seed: int, frames: int) -> tuple[dict, list[dict[str, Detections2D]]]:
    """Camera name -> camera and ``frames`` detection sets of the soak scene's generator (built-in motion)."""
    cfg = SyntheticBagConfig(frames=frames, cameras=cameras, people=people, seed=seed)
    scene = synthesize_scene(cfg, motions=[builtin_motion(frames + 10)])
    cams = {c.name: c for c in scene.cameras}
    sets = [{c.name: Detections2D(0, "", scene.people_pixels[f, v], scene.people_confidence[f, v], camera=c.name)
             for v, c in enumerate(scene.cameras)} for f in range(frames)]
    return cams, sets


def _with_merges(monkeypatch: pytest.MonkeyPatch, kind: str, run: object) -> tuple[object, int]:
    """``run()`` with the cluster merges of ``kind`` (everything else as ``select("auto")``); its result and calls."""
    chosen = preprocessing.select(kind)
    calls: list[int] = []

    def merge_clusters(state: np.ndarray, link: np.ndarray) -> np.ndarray:
        calls.append(1)
        return chosen.merge_clusters(state, link)

    prep = preprocessing.select("auto")._replace(merge_clusters=merge_clusters)
    monkeypatch.setattr(multi_association.preprocessing, "select", lambda kind="auto": prep)
    try:
        out = run()
    finally:
        monkeypatch.undo()
    return out, len(calls)


@pytest.mark.parametrize(("cameras", "people", "seed"), [(8, 6, 0), (5, 4, 1), (3, 6, 2), (6, 2, 3), (7, 6, 4)])
def test_associations_are_the_same_with_the_kernel(monkeypatch: pytest.MonkeyPatch, cameras: int, people: int,
                                                   seed: int) -> None:
    cams, sets = _crowd_sets(cameras, people, seed, frames=6)

    def tracked() -> list:
        associator = MultiViewAssociator(cams)
        return [associator.associate(views) for views in sets]

    def single() -> list:
        return [associate_multi(views, cams) for views in sets]

    for run in (tracked, single):
        native, calls = _with_merges(monkeypatch, "native", run)
        numpy, numpy_calls = _with_merges(monkeypatch, "numpy", run)
        assert native == numpy
        assert calls == numpy_calls >= len(sets)
        assert sum(len(a) for a in native) > 0


# --------------------------------------------------------------------------- selection


def test_selection_of_the_merges(monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    assert preprocessing.select("numpy").merge_clusters is _merge_clusters
    assert preprocessing.select("native").merge_clusters is preprocessing._native_merge_clusters
    if preprocessing.select("auto").name == "native":
        assert preprocessing.select("auto").merge_clusters is preprocessing._native_merge_clusters
    monkeypatch.setattr(preprocessing, "_SELECTED", {})
    monkeypatch.setattr(native_clustering, "available", lambda: False)
    monkeypatch.setattr(native_clustering, "unavailable_reason", lambda: "no compiler here")
    with pytest.raises(ModelError, match="clustering kernel: no compiler here"):
        preprocessing.select("native")
    with caplog.at_level(logging.INFO, logger="rumpl.preprocessing"):
        auto = preprocessing.select("auto")
    assert auto.name == "numpy" and auto.merge_clusters is _merge_clusters
    assert auto.pair_costs is preprocessing._native_pair_costs or not preprocessing._pair_costs.available()
    assert "clustering kernel: no compiler here" in auto.reason
    assert any("clustering kernel: no compiler here" in r.message for r in caplog.records)
