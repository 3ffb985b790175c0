"""A small numpy z-buffer rasteriser with Lambert shading (no OpenGL, no copied code).

The mesh is given in the camera optical frame (x right, y down, z forward,
metres) and projected with a pinhole ``K`` into an image of ``width x height``
pixels; pixel ``(i, j)`` (column, row) has its centre at ``u = i, v = j`` (the
OpenCV convention of the rest of the package).

Triangles are rasterised in vectorised buckets: every triangle's pixel bounding
box is tested at once against all triangles whose box has the same power-of-two
size, the covered pixels are resolved by depth (nearest wins), and the winning
fragments keep their barycentric coordinates for smooth (Gouraud-normal) Lambert
shading. Barycentrics are affine in the image (not perspective corrected): on
triangles a few pixels wide the difference is invisible.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Fragments", "project_vertices", "rasterize", "shade_lambert", "vertex_normals"]

_NEAR_M = 0.05


class Fragments(NamedTuple):
    """Per-pixel result of :func:`rasterize` (``H x W``).

    Attributes:
        depth: (H, W) float32 optical depth of the nearest surface, metres; ``inf`` where empty.
        face: (H, W) int32 index of the visible triangle, -1 where empty.
        bary: (H, W, 3) float32 barycentric coordinates of the pixel centre in that triangle.
    """

    depth: np.ndarray
    face: np.ndarray
    bary: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool, True where the mesh covers the pixel."""
        return self.face >= 0


def project_vertices(vertices_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of camera-frame points.

    Args:
        vertices_cam: (N, 3) points in the camera optical frame, metres.
        K: (3, 3) intrinsics, pixels.

    Returns:
        pixels: (N, 2) pixel coordinates (NaN for points closer than 5 cm or behind).
        depth: (N,) optical depth z, metres.
    """
    v = np.asarray(vertices_cam, dtype=np.float64)
    z = v[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(z > _NEAR_M, 1.0 / z, np.nan)
    x, y = v[:, 0] * inv, v[:, 1] * inv
    px = np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)
    return px, z


def rasterize(
    pixels: np.ndarray, depth: np.ndarray, faces: np.ndarray, width: int, height: int, cull: int = 0
) -> Fragments:
    """Z-buffer rasterisation of a triangle mesh.

    Args:
        pixels: (N, 2) projected vertices, pixels (NaN: vertex unusable; its triangles are skipped).
        depth: (N,) vertex depths, metres.
        faces: (F, 3) vertex indices of the triangles.
        width: image width, pixels.
        height: image height, pixels.
        cull: back-face culling for a closed mesh with consistent winding: keep only
            triangles whose signed image area ``(b - a) x (c - a)`` (v down) has
            this sign (+1 or -1); 0 keeps every triangle.

    Returns:
        The visible fragment of every pixel.
    """
    w, h = int(width), int(height)
    zbuf = np.full(h * w, np.inf, dtype=np.float32)
    fbuf = np.full(h * w, -1, dtype=np.int32)
    bbuf = np.zeros((h * w, 3), dtype=np.float32)
    # Per-corner arrays (reductions over a length-3 axis are slow in numpy: pairwise ops instead).
    pv = np.asarray(pixels, dtype=np.float64)
    zv = np.asarray(depth, dtype=np.float64)
    ia, ib, ic = faces[:, 0], faces[:, 1], faces[:, 2]
    a, pb, pc = pv[ia], pv[ib], pv[ic]
    e1 = pb - a
    e2 = pc - a
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    with np.errstate(invalid="ignore"):
        ok = (zv[ia] > _NEAR_M) & (zv[ib] > _NEAR_M) & (zv[ic] > _NEAR_M) & (np.abs(det) > 1e-12)
        if cull:
            ok &= det * cull > 0
        lo = np.ceil(np.minimum(np.minimum(a, pb), pc) - 1e-9)
        hi = np.floor(np.maximum(np.maximum(a, pb), pc) + 1e-9)
        ok &= (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] <= w - 1) & (lo[:, 1] <= h - 1)
        ok &= (hi[:, 0] >= lo[:, 0]) & (hi[:, 1] >= lo[:, 1])  # also False for NaN corners
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return Fragments(zbuf.reshape(h, w), fbuf.reshape(h, w), bbuf.reshape(h, w, 3))
    lo = np.clip(lo[idx], 0, [w - 1, h - 1]).astype(np.int64)
    hi = np.clip(hi[idx], 0, [w - 1, h - 1]).astype(np.int64)
    a, e1, e2, det = a[idx], e1[idx], e2[idx], det[idx]
    tz = np.stack([zv[ia[idx]], zv[ib[idx]], zv[ic[idx]]], axis=1)
    size = np.maximum(hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1]) + 1
    bucket = np.ceil(np.log2(np.maximum(size, 1))).astype(np.int64)
    pix_all, z_all, f_all, b_all = [], [], [], []
    for k in np.unique(bucket):
        sel = np.flatnonzero(bucket == k)
        if sel.size == 0:
            continue
        s = 1 << int(k)
        oy, ox = np.divmod(np.arange(s * s), s)
        px = lo[sel, 0, None] + ox[None, :]  # (n, s*s)
        py = lo[sel, 1, None] + oy[None, :]
        dx = px - a[sel, 0, None]
        dy = py - a[sel, 1, None]
        inv = 1.0 / det[sel, None]
        b1 = (dx * e2[sel, 1, None] - dy * e2[sel, 0, None]) * inv
        b2 = (dy * e1[sel, 0, None] - dx * e1[sel, 1, None]) * inv
        b0 = 1.0 - b1 - b2
        eps = -1e-7
        inside = (b0 >= eps) & (b1 >= eps) & (b2 >= eps) & (px <= hi[sel, 0, None]) & (py <= hi[sel, 1, None])
        rows, cols = np.nonzero(inside)
        if rows.size == 0:
            continue
        zz = tz[sel[rows]]
        c0, c1, c2 = b0[rows, cols], b1[rows, cols], b2[rows, cols]
        bb = np.stack([c0, c1, c2], axis=-1)
        pix_all.append(py[rows, cols] * w + px[rows, cols])
        z_all.append(c0 * zz[:, 0] + c1 * zz[:, 1] + c2 * zz[:, 2])
        f_all.append(idx[sel[rows]])
        b_all.append(bb)
    if not pix_all:
        return Fragments(zbuf.reshape(h, w), fbuf.reshape(h, w), bbuf.reshape(h, w, 3))
    pix = np.concatenate(pix_all)
    z = np.concatenate(z_all).astype(np.float32)
    np.minimum.at(zbuf, pix, z)  # nearest depth per pixel
    win = np.flatnonzero(z == zbuf[pix])  # the fragments at that depth (exact ties: any one of them)
    target = pix[win]
    fbuf[target] = np.concatenate(f_all)[win]
    bbuf[target] = np.concatenate(b_all)[win]
    return Fragments(zbuf.reshape(h, w), fbuf.reshape(h, w), bbuf.reshape(h, w, 3))


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N, 3) unit area-weighted vertex normals (sign follows the face winding)."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = len(v)
    vn = np.stack(
        [sum(np.bincount(faces[:, k], weights=fn[:, d], minlength=n) for k in range(3)) for d in range(3)], axis=-1
    )
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)


def shade_lambert(
    frags: Fragments,
    faces: np.ndarray,
    normals_cam: np.ndarray,
    albedo: np.ndarray,
    light_dir_cam: np.ndarray,
    background: np.ndarray,
    ambient: float = 0.35,
) -> np.ndarray:
    """Composite a Lambert-shaded mesh over a background.

    Normals are interpolated per pixel and turned towards the camera (two-sided
    lighting, so the winding does not matter). Intensity
    ``albedo * (ambient + (1 - ambient) * max(0, n . l))``.

    Args:
        frags: output of :func:`rasterize`.
        faces: (F, 3) the triangles given to :func:`rasterize`.
        normals_cam: (N, 3) unit vertex normals in the camera optical frame.
        albedo: (N, 3) vertex colours in [0, 1] (RGB).
        light_dir_cam: (3,) unit direction from the surface towards the light, camera frame.
        background: (H, W, 3) uint8 RGB image under the mesh.
        ambient: ambient share of the light.

    Returns:
        (H, W, 3) uint8 RGB image.
    """
    out = np.array(background, dtype=np.uint8, copy=True)
    mask = frags.mask
    if not mask.any():
        return out
    f = frags.face[mask]
    bary = frags.bary[mask].astype(np.float64)
    tri = faces[f]  # (P, 3)
    n = np.einsum("pk,pkd->pd", bary, normals_cam[tri])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    # Two-sided: the normal faces the viewer (the camera looks along +z, so a visible normal has n_z < 0).
    n *= np.where(n[:, 2:3] > 0, -1.0, 1.0)
    lam = np.clip(n @ np.asarray(light_dir_cam, dtype=np.float64), 0.0, 1.0)
    col = np.einsum("pk,pkd->pd", bary, albedo[tri])
    col *= (ambient + (1.0 - ambient) * lam)[:, None]
    out[mask] = np.clip(col * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return out
