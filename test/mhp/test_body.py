"""Posing the anny body from motion, and its COCO-17 regressor (needs the MHP extra)."""

from __future__ import annotations

import numpy as np
from mhp_helpers import needs_extra

from rumpl_ros.mhp.posing import LIMBS, limb_directions

pytestmark = needs_extra


def _bone_dirs(heads: np.ndarray, labels: tuple[str, ...], a: str, b: str) -> np.ndarray:
    d = heads[:, labels.index(b)] - heads[:, labels.index(a)]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def test_posing_reproduces_the_motions_limb_directions(body, motion_frames: np.ndarray) -> None:
    posed = body.pose(np.full(6, 0.5), motion_frames)
    want = limb_directions(motion_frames)  # (B, 4, 2, 3)
    for k, limb in enumerate(LIMBS):
        upper = _bone_dirs(posed.bone_heads_m, body.bone_labels, limb.upper, limb.lower)
        lower = _bone_dirs(posed.bone_heads_m, body.bone_labels, limb.lower, limb.end)
        assert np.min(np.sum(upper * want[:, k, 0], axis=-1)) > 0.9999, limb.upper
        assert np.min(np.sum(lower * want[:, k, 1], axis=-1)) > 0.9999, limb.lower
    # The regressor's keypoints follow (they sit in the mesh, not on the bones): within ~8 degrees.
    got = limb_directions(posed.coco_m)
    assert np.min(np.sum(got * want, axis=-1)) > np.cos(np.radians(8.0))


def test_torso_keeps_the_rest_pose(body, motion_frames: np.ndarray) -> None:
    phen = np.full(6, 0.5)
    rest = body.rest(phen)
    posed = body.pose(phen, motion_frames)
    torso = [body.bone_labels.index(b) for b in ("Hips", "Spine", "Spine1", "Neck", "Head", "LeftArm", "RightArm")]
    r = rest.heads_m[torso] - rest.heads_m[torso].mean(axis=0)
    for heads in posed.bone_heads_m:
        p = heads[torso] - heads[torso].mean(axis=0)
        # A rigid motion keeps all pairwise distances.
        dr = np.linalg.norm(r[:, None] - r[None], axis=-1)
        dp = np.linalg.norm(p[:, None] - p[None], axis=-1)
        np.testing.assert_allclose(dp, dr, atol=1e-6)


def test_bodies_stand_on_the_floor_and_vary_in_shape(body, motion_frames: np.ndarray) -> None:
    short = body.pose(np.array([0.0, 0.6, 0.5, 0.5, 0.25, 0.5]), motion_frames[:1])
    tall = body.pose(np.array([1.0, 0.6, 0.5, 0.5, 0.85, 0.5]), motion_frames[:1])
    assert abs(short.vertices_m[0, :, 2].min()) < 1e-9
    assert tall.vertices_m[0, :, 2].max() > short.vertices_m[0, :, 2].max() + 0.1


def _winding_number(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalised winding number of each point (1 inside a closed surface, 0 outside)."""
    tri = vertices[faces]  # (F, 3, 3)
    out = np.empty(len(points))
    for i, p in enumerate(points):
        a, b, c = (tri[:, k] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
        den += np.einsum("ij,ij->i", c, a) * lb
        out[i] = np.sum(np.arctan2(num, den)) / (2 * np.pi)
    return np.abs(out)


def test_regressor_points_lie_on_or_inside_the_mesh(body, motion_frames: np.ndarray) -> None:
    posed = body.pose(np.full(6, 0.5), motion_frames[:3])
    for verts, coco in zip(posed.vertices_m, posed.coco_m, strict=True):
        inside = _winding_number(coco, verts, body.faces) > 0.5
        near = np.min(np.linalg.norm(verts[None] - coco[:, None], axis=-1), axis=1) < 0.015
        assert np.all(inside | near), np.flatnonzero(~(inside | near))
        # Body joints are well inside (not on the skin); an outside point far away would fail both.
        assert inside[5:].mean() > 0.9
