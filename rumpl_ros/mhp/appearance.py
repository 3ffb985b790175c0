"""Random appearance of a render: clothing and skin colours, light, simple backgrounds (numpy only).

All colours are RGB in [0, 1] (uint8 for images); light directions are unit
vectors in the camera optical frame (x right, y down, z forward) pointing from
the surface towards the light.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Appearance", "background", "sample_appearance", "vertex_albedo"]

#: Skin tones (RGB, [0, 1]), light to dark.
_SKIN = np.array(
    [[0.96, 0.80, 0.69], [0.90, 0.72, 0.58], [0.78, 0.57, 0.43], [0.60, 0.42, 0.30], [0.42, 0.28, 0.20]]
)

#: Rig bones whose vertices are skin (head and hands); legs wear trousers, the rest a shirt.
SKIN_BONES: tuple[str, ...] = (
    "Neck1",
    "Head",
    "LeftHand",
    "LThumb",
    "LeftFingerBase",
    "LeftHandFinger1",
    "RightHand",
    "RThumb",
    "RightFingerBase",
    "RightHandFinger1",
)
LEG_BONES: tuple[str, ...] = (
    "LHipJoint",
    "LeftUpLeg",
    "LeftLeg",
    "RHipJoint",
    "RightUpLeg",
    "RightLeg",
)
FOOT_BONES: tuple[str, ...] = ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")


class Appearance(NamedTuple):
    """Colours and light of one render.

    Attributes:
        skin, shirt, trousers, shoes: (3,) RGB in [0, 1].
        light_dir_cam: (3,) unit vector towards the light, camera optical frame.
        ambient: ambient share of the light in [0, 1].
        background_kind: 0 flat, 1 wall and floor, 2 stripes, 3 smooth noise.
        background_colours: (2, 3) RGB in [0, 1].
        noise_std: sensor noise std, grey levels (0..255).
    """

    skin: np.ndarray
    shirt: np.ndarray
    trousers: np.ndarray
    shoes: np.ndarray
    light_dir_cam: np.ndarray
    ambient: float
    background_kind: int
    background_colours: np.ndarray
    noise_std: float


def sample_appearance(rng: np.random.Generator) -> Appearance:
    """Random colours (a person in clothes), a light from above-front, a background."""
    skin = _SKIN[rng.integers(len(_SKIN))] * rng.uniform(0.9, 1.05)
    shirt, trousers, shoes = rng.uniform(0.08, 0.95, size=(3, 3))
    trousers = trousers * rng.uniform(0.4, 1.0)  # trousers tend to be darker
    shoes = shoes * 0.4
    # Light: from the camera side, above, randomly left or right.
    d = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-1.0, -0.1), -1.0])
    return Appearance(
        skin=np.clip(skin, 0, 1),
        shirt=shirt,
        trousers=trousers,
        shoes=shoes,
        light_dir_cam=d / np.linalg.norm(d),
        ambient=float(rng.uniform(0.25, 0.5)),
        background_kind=int(rng.integers(4)),
        background_colours=rng.uniform(0.05, 0.95, size=(2, 3)),
        noise_std=float(rng.uniform(0.0, 6.0)),
    )


def vertex_albedo(app: Appearance, dominant_bone: np.ndarray, bone_labels: tuple[str, ...]) -> np.ndarray:
    """(N, 3) per-vertex colour from the vertex's dominant bone (skin, shirt, trousers, shoes)."""
    labels = np.asarray(bone_labels)
    names = labels[dominant_bone]
    out = np.broadcast_to(app.shirt, (len(names), 3)).copy()
    out[np.isin(names, LEG_BONES)] = app.trousers
    out[np.isin(names, FOOT_BONES)] = app.shoes
    out[np.isin(names, SKIN_BONES)] = app.skin
    return out


def background(app: Appearance, rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB background of the requested kind (see :class:`Appearance`)."""
    w, h = int(width), int(height)
    c0, c1 = app.background_colours
    if app.background_kind == 0:
        img = np.broadcast_to(c0, (h, w, 3)).astype(np.float64)
    elif app.background_kind == 1:  # wall above a floor line, vertical shading
        horizon = rng.uniform(0.3, 0.9) * h
        rows = np.arange(h)[:, None, None]
        shade = 0.8 + 0.2 * rows / max(h, 1)
        img = np.where(rows < horizon, c0, c1) * shade
        img = np.broadcast_to(img, (h, w, 3)).astype(np.float64)
    elif app.background_kind == 2:  # stripes at a random angle and period
        ang = rng.uniform(0, np.pi)
        period = rng.uniform(0.05, 0.5) * max(w, h)
        yy, xx = np.mgrid[0:h, 0:w]
        phase = (xx * np.cos(ang) + yy * np.sin(ang)) / period
        t = (np.floor(phase) % 2)[..., None]
        img = c0 * (1 - t) + c1 * t
    else:  # smooth noise: a coarse random grid blown up
        gh, gw = max(2, h // 48), max(2, w // 48)
        grid = rng.random((gh, gw))
        ry = np.linspace(0, gh - 1, h)
        rx = np.linspace(0, gw - 1, w)
        y0 = np.minimum(ry.astype(int), gh - 2)
        x0 = np.minimum(rx.astype(int), gw - 2)
        fy = (ry - y0)[:, None]
        fx = (rx - x0)[None, :]
        g = (
            grid[y0][:, x0] * (1 - fy) * (1 - fx)
            + grid[y0 + 1][:, x0] * fy * (1 - fx)
            + grid[y0][:, x0 + 1] * (1 - fy) * fx
            + grid[y0 + 1][:, x0 + 1] * fy * fx
        )[..., None]
        img = c0 * (1 - g) + c1 * g
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)
