"""``multi_association._refine`` (the single-detection moves after clustering) in floating point gives the
groups of the integer formulation it replaced, on random problems and on the problems that real association
of synthetic crowds hands it."""

from __future__ import annotations

import numpy as np
import pytest
from test_multi_association import _scene

from rumpl_ros.pipeline import multi_association
from rumpl_ros.pipeline.multi_association import _refine, associate_multi


def _refine_int64_reference(label: np.ndarray, cam_of: np.ndarray, known: np.ndarray, bad: np.ndarray,
                            gain: np.ndarray) -> np.ndarray:
    """The former formulation: veto and link counts as int64 matrix products (the reference)."""
    n = label.size
    label = label.copy()
    eye = np.arange(n)
    for _ in range(2 * n):
        member = label[None, :] == eye[:, None]
        score = gain @ member.T
        veto = (bad.astype(np.int64) @ member.T) > 0
        link = (known.astype(np.int64) @ member.T) > 0
        cams = np.zeros((n, int(cam_of.max()) + 1), dtype=bool)
        cams[label, cam_of] = True
        clash = cams[:, cam_of].T
        own = label[:, None] == eye[None, :]
        empty = ~member.any(axis=1)
        allowed = (~veto & link & ~clash & ~own) | (empty[None, :] & ~own)
        current = score[eye, label]
        delta = np.where(allowed, score - current[:, None], np.inf)
        i, k = divmod(int(np.argmin(delta)), n)
        if not delta[i, k] < -1e-12:
            break
        label[i] = k
    return label


def _random_problem(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    cameras = int(rng.integers(2, 8))
    n = int(rng.integers(2, 40))
    cam_of = rng.integers(0, cameras, n)
    cost = rng.uniform(0.0, 0.4, (n, n))
    cost = (cost + cost.T) / 2
    known = (rng.uniform(size=(n, n)) < 0.8) & (cam_of[:, None] != cam_of[None, :])
    known = known & known.T
    gate_m = 0.15
    bad = known & (cost > gate_m)
    gain = np.where(known, cost - gate_m, 0.0)
    label = np.arange(n)
    for _ in range(n // 2):  # a few random merges, as the clustering leaves them
        i, j = rng.integers(0, n, 2)
        label[label == label[j]] = label[i]
    return label, cam_of, known, bad, gain


def test_float_refine_equals_the_integer_formulation_on_random_problems() -> None:
    rng = np.random.default_rng(25)
    moved = 0
    for _ in range(300):
        label, cam_of, known, bad, gain = _random_problem(rng)
        want = _refine_int64_reference(label, cam_of, known, bad, gain)
        got = _refine(label, cam_of, known, bad, gain)
        np.testing.assert_array_equal(got, want)
        moved += int((want != label).any())
    assert moved > 50  # the problems do make it move detections


@pytest.mark.parametrize(("num_people", "num_cameras"), [(3, 4), (6, 5), (8, 8)])
def test_association_groups_unchanged_on_synthetic_crowds(num_people: int, num_cameras: int,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[np.ndarray, np.ndarray]] = []

    def recording_refine(label, cam_of, known, bad, gain, max_moves=0):  # a spy around the real function
        got = _refine(label, cam_of, known, bad, gain, max_moves)
        seen.append((got, _refine_int64_reference(label, cam_of, known, bad, gain)))
        return got

    monkeypatch.setattr(multi_association, "_refine", recording_refine)
    rng = np.random.default_rng(10 * num_people + num_cameras)
    for _ in range(8):
        scene = _scene(num_people, num_cameras, rng, phantoms_in=(0, 1))
        associate_multi(scene.views, scene.cameras)
    assert seen
    for got, want in seen:
        np.testing.assert_array_equal(got, want)
