"""The numpy rasteriser (no extra needed)."""

from __future__ import annotations

import numpy as np

from rumpl_ros.mhp import raster


def test_rasteriser_depth_order() -> None:
    # Two overlapping squares at 2 m and 4 m: the nearer one wins where they overlap.
    verts = np.array(
        [[-1, -1, 2], [1, -1, 2], [1, 1, 2], [-1, 1, 2], [0, 0, 4], [4, 0, 4], [4, 4, 4], [0, 4, 4]], dtype=float
    )
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    K = np.array([[20.0, 0, 32], [0, 20.0, 32], [0, 0, 1]])
    px, z = raster.project_vertices(verts, K)
    frags = raster.rasterize(px, z, faces, 64, 64)
    # Culling keeps one winding: the two windings together cover everything the unculled pass does.
    front = raster.rasterize(px, z, faces, 64, 64, cull=-1).mask
    back = raster.rasterize(px, z, faces, 64, 64, cull=1).mask
    assert np.array_equal(front | back, frags.mask)
    assert frags.depth[32, 32] == np.float32(2.0)  # overlap: nearer square
    assert frags.depth[40, 40] == np.float32(2.0)
    assert np.isclose(frags.depth[45, 48], 4.0)  # only the far square
    assert frags.face[2, 2] == -1 and np.isinf(frags.depth[2, 2])
    # The near square covers the pixel centres 22..42 in both axes.
    assert abs(int(np.sum(frags.depth == np.float32(2.0))) - 21 * 21) <= 42
