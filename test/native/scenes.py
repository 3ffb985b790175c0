"""Seeded ``build_inputs`` arrays for the native-kernel tests (runtime conventions, built directly).

A *scene* is the 7 arrays ``build_inputs`` takes (``RayArrays`` order): B persons, each
seen by its own number of views (padded to V with views of centre 0, ``[I | 0]``, focal
length 1 and no rays, as ``views_to_arrays`` pads), J joints. Rays are formed as the
runtime forms them: ``d = R^T [x, y, 1] / |.|`` from the normalised points, mask =
finite point and confidence > 0, confidence clipped to 1 under the mask.
``rays_from_views`` forms the same arrays from ``PersonViews`` and a ``normalize``
function (``preprocessing.select(kind).normalize``), for end-to-end checks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from rumpl_ros.geometry.projection import CameraBatch

Scene = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-to-optical rotation of a camera at ``eye`` looking at ``target`` (z forward, y down, world z up)."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def ring(v: int, rng: np.random.Generator, radius: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """``v`` cameras around the origin: rotations (v, 3, 3) and centres (v, 3), world metres."""
    rots, centres = [], []
    for i in range(v):
        az = 2 * np.pi * i / max(v, 1) + rng.uniform(-0.3, 0.3)
        eye = np.array([radius * np.cos(az), radius * np.sin(az), rng.uniform(1.0, 3.0)])
        rots.append(look_at(eye, np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.2, 3)))
        centres.append(eye)
    return np.array(rots), np.array(centres)


def assemble(
    rots: list[np.ndarray], centres: list[np.ndarray], norm: list[np.ndarray], conf: list[np.ndarray], v_pad: int
) -> Scene:
    """Pad per-person views (rotations (n, 3, 3), centres (n, 3), points (n, J, 2), confidences (n, J)) to V."""
    b, j = len(norm), norm[0].shape[1]
    R = np.tile(np.eye(3), (b, v_pad, 1, 1))
    C = np.zeros((b, v_pad, 3))
    pn = np.full((b, v_pad, j, 2), np.nan)
    cf = np.zeros((b, v_pad, j))
    for i in range(b):
        n = len(norm[i])
        R[i, :n], C[i, :n], pn[i, :n], cf[i, :n] = rots[i], centres[i], norm[i], conf[i]
    t = -np.einsum("bvij,bvj->bvi", R, C)
    proj = np.concatenate([R, t[..., None]], axis=-1)
    focal = np.ones((b, v_pad))
    focal[:, :] = 1000.0
    d = np.einsum("bvjk,bvkl->bvjl", np.concatenate([pn, np.ones((b, v_pad, j, 1))], axis=-1), R)
    with np.errstate(invalid="ignore"):
        dirs = d / np.linalg.norm(d, axis=-1, keepdims=True)
    mask = np.isfinite(pn).all(axis=-1) & np.isfinite(cf) & (cf > 0)
    dirs = np.where(mask[..., None], dirs, 0.0)
    conf_m = np.where(mask, np.minimum(cf, 1.0), 0.0)
    pn = np.where(mask[..., None], pn, np.nan)
    return dirs, C, conf_m, mask, pn, proj, focal


def rays_from_views(persons: Sequence, normalize: Callable[[CameraBatch, np.ndarray], np.ndarray]) -> Scene:
    """The scene of ``PersonViews`` (cameras, raw pixels, confidences), undistorted by ``normalize``.

    Each person's pixels are undistorted in one ``normalize`` call over its own cameras;
    then as :func:`assemble`, with the cameras' rotations, centres and focal lengths
    (mean of fx and fy).
    """
    rots, centres, norm, conf = [], [], [], []
    for person in persons:
        cams = list(person.cameras)
        px = np.asarray(person.pixels, dtype=np.float64)
        xy = normalize(CameraBatch(cams), px.reshape(len(cams), 1, *px.shape[1:]))
        rots.append(np.stack([c.R for c in cams]))
        centres.append(np.stack([c.centre_world for c in cams]))
        norm.append(xy.reshape(px.shape))
        conf.append(np.asarray(person.confidence, dtype=np.float64))
    out = assemble(rots, centres, norm, conf, max(len(p.cameras) for p in persons))
    focal = np.ones(out[6].shape)
    for i, person in enumerate(persons):
        focal[i, : len(person.cameras)] = [0.5 * (c.K[0, 0] + c.K[1, 1]) for c in person.cameras]
    return (*out[:6], focal)


def project(rots: np.ndarray, centres: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Normalised image points (n, J, 2) of world points (J, 3) in cameras (n): NaN behind a camera."""
    cam = np.einsum("vij,vpj->vpi", rots, pts[None] - centres[:, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = cam[..., :2] / cam[..., 2:3]
    return xy


def person(
    rots: np.ndarray,
    centres: np.ndarray,
    rng: np.random.Generator,
    j: int = 17,
    *,
    noise: float = 0.003,
    damage: float = 0.0,
    outliers: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A person of ``j`` joints near (0, 0, 1) m: normalised points (n, J, 2) and confidences (n, J).

    ``damage``: fraction of NaN points, zero and below-threshold confidences; ``outliers``:
    fraction of (view, joint) points moved by 0.01-0.2 (normalised, tens to hundreds of pixels).
    """
    n = len(rots)
    pts = rng.normal(0, 0.3, (j, 3)) + np.array([rng.normal(0, 0.3), rng.normal(0, 0.3), 1.0])
    xy = project(rots, centres, pts) + rng.normal(0, noise, (n, j, 2))
    conf = rng.uniform(0.35, 1.0, (n, j))
    if damage:
        xy[rng.random((n, j)) < damage] = np.nan
        conf[rng.random((n, j)) < damage] = 0.0
        low = rng.random((n, j)) < damage
        conf[low] = rng.uniform(0.0, 0.3, low.sum())
        conf[rng.random((n, j)) < damage / 2] = 0.3  # exactly at the threshold: usable
    if outliers:
        hit = rng.random((n, j)) < outliers
        xy[hit] += rng.uniform(0.01, 0.2, (hit.sum(), 2)) * rng.choice([-1.0, 1.0], (hit.sum(), 2))
    return xy, conf


def scene(rng: np.random.Generator, views: list[int], j: int = 17, **person_kw: float) -> Scene:
    """One batch: person ``i`` seen by ``views[i]`` cameras of its own ring (padded to ``max(views)``)."""
    rots, centres, norm, conf = [], [], [], []
    for n in views:
        R, C = ring(n, rng)
        xy, cf = person(R, C, rng, j, **person_kw)
        rots.append(R)
        centres.append(C)
        norm.append(xy)
        conf.append(cf)
    return assemble(rots, centres, norm, conf, max(views))


def garbage(rng: np.random.Generator, b: int, v: int, j: int) -> Scene:
    """Unstructured arrays: random poses and points (many behind cameras), confidences around the threshold."""
    rots = []
    for _ in range(b * v):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        rots.append(q * np.sign(np.diag(r)))
    R = np.array(rots).reshape(b, v, 3, 3)
    C = rng.normal(0, 2.0, (b, v, 3))
    norm = rng.normal(0, 0.6, (b, v, j, 2))
    conf = rng.choice([0.0, 0.1, 0.29999999, 0.3, 0.5, 0.9, 1.0, np.nan], (b, v, j))
    norm[rng.random((b, v, j)) < 0.1] = np.nan
    return assemble(list(R), list(C), list(norm), list(conf), v)
