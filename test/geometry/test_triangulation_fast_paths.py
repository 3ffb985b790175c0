"""Internals of the robust triangulation rewritten for speed, against plain references."""

from __future__ import annotations

import numpy as np

from rumpl_ros.geometry.triangulation import _hypotheses, _solve_gram, triangulate_robust

from .rigs import body_points, ring_rig


def test_solve_gram_solves_the_normal_equations() -> None:
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(6, 5, 8, 4))
    G = np.einsum("...ki,...kj->...ij", rows, rows)  # (6, 5, 4, 4) sums of row outer products
    G[0, 0, :3, :3] = 1.0  # singular: all rays parallel
    G[1, 2] = 0.0  # no views
    X, ok = _solve_gram(G)
    assert X.shape == (6, 5, 3) and ok.shape == (6, 5)
    assert not ok[0, 0] and not ok[1, 2]
    assert np.isnan(X[0, 0]).all() and np.isnan(X[1, 2]).all()
    want = np.linalg.solve(G[ok][:, :3, :3], -G[ok][:, :3, 3:])[..., 0]
    np.testing.assert_allclose(X[ok], want, rtol=1e-9, atol=1e-12)
    empty_X, empty_ok = _solve_gram(np.zeros((0, 4, 4)))
    assert empty_X.shape == (0, 3) and empty_ok.shape == (0,)


def test_hypothesis_tables() -> None:
    pairs, S, S_t, need = _hypotheses(4)
    assert pairs.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    np.testing.assert_array_equal(S_t, S.T)
    assert S.sum(axis=1).tolist() == [2, 2, 2, 2, 2, 2, 4]
    assert need.tolist() == [2, 2, 2, 2, 2, 2, 3]


def test_zero_weights_are_unusable_without_a_confidence_threshold() -> None:
    cams = ring_rig(4)
    pts = body_points(5, np.random.default_rng(3))
    proj = np.stack([c.projection_matrix for c in cams])
    cam_pts = np.einsum("vij,nj->nvi", proj[:, :, :3], pts) + proj[:, :, 3]
    norm = cam_pts[..., :2] / cam_pts[..., 2:3]
    norm[:, 0] += 0.3  # view 0 is far off ...
    w = np.ones((5, 4))
    w[:, 0] = 0.0  # ... but has weight 0: never used, also with conf_threshold=0
    res = triangulate_robust(norm, proj, w, 1000.0, conf_threshold=0.0)
    assert res.valid.all()
    assert not res.inliers[:, 0].any()
    np.testing.assert_allclose(res.points_world, pts, atol=1e-9)
    assert np.isnan(res.view_error_px[:, 0]).all()
