"""Random capture scenes for synthetic training data: person placement and camera rigs.

Everything is vectorised over a batch of ``B`` samples with a padded view axis
``V`` (``view_mask`` marks the real views), and drawn from a caller-owned
``numpy.random.Generator``, so a seed fixes a batch exactly.

Frames and units: world frame REP-103 (x forward, y left, z up), metres. Camera
poses are world-to-camera-optical (``x_cam = R @ X_world + t``, optical frame x
right, y down, z forward), the convention of
:class:`~rumpl_ros.geometry.camera.Camera`. Pixels: ``u`` right, ``v`` down,
origin at the top-left corner. Angles in the config are degrees.

The ranges and why they were chosen are in ``docs/synthetic-data.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..geometry.camera import Camera

__all__ = [
    "Rig",
    "SceneConfig",
    "camera_centres",
    "place_person",
    "project_batch",
    "rig_to_cameras",
    "sample_placement",
    "sample_rig",
]


@dataclass(frozen=True)
class SceneConfig:
    """Ranges of the random scene (uniform unless stated otherwise).

    Attributes:
        room_half_extent_m: the person's pelvis is placed uniformly in
            ``[-e, e]^2`` (x, y) of the room; height is kept from the pose.
        person_yaw_deg: range of the person's rotation about the vertical axis
            through the pelvis (full circle by default).
        camera_height_m: camera centre height above the floor (z = 0).
        camera_distance_m: horizontal distance from the person's pelvis.
        min_azimuth_sep_deg: cameras are kept at least this far apart in azimuth
            around the person (relaxed to ``0.9 * 360 / V`` when ``V`` cameras
            cannot all be that far apart).
        target_jitter_m: the look-at point is the person's body centre plus a
            uniform offset in ``[-j, j]^3``, so the person is not always centred.
        roll_std_deg: camera roll about its optical axis, normal with this
            standard deviation, truncated at ``roll_max_deg``.
        roll_max_deg: truncation of the roll.
        image_sizes: (width, height) choices in pixels, webcam to 4K, landscape
            and portrait.
        image_size_probs: probability of each entry of ``image_sizes``.
        fov_long_side_deg: field of view across the image's longer side (the
            horizontal FOV of a landscape image).
        person_fill: the vertical image extent covered by a ``framing_height_m``
            tall person at the camera's distance is kept in this range by
            narrowing the FOV range per camera (real rigs are set up so the person
            fills a useful part of the frame; above 1 the person is cropped).
        framing_height_m: the body height used for ``person_fill``.
        principal_point_std: standard deviation of the principal point offset
            from the image centre, as a fraction of width / height.
        focal_aspect_std: standard deviation of ``fy / fx - 1``.
    """

    room_half_extent_m: float = 3.0
    person_yaw_deg: tuple[float, float] = (-180.0, 180.0)
    camera_height_m: tuple[float, float] = (0.5, 3.7)
    camera_distance_m: tuple[float, float] = (2.0, 8.0)
    min_azimuth_sep_deg: float = 30.0
    target_jitter_m: float = 0.5
    roll_std_deg: float = 2.5
    roll_max_deg: float = 7.5
    image_sizes: tuple[tuple[int, int], ...] = ((640, 480), (1280, 720), (1920, 1080), (3840, 2160), (1080, 1920))
    image_size_probs: tuple[float, ...] = (0.15, 0.25, 0.35, 0.1, 0.15)
    fov_long_side_deg: tuple[float, float] = (40.0, 100.0)
    person_fill: tuple[float, float] = (0.15, 1.1)
    framing_height_m: float = 1.8
    principal_point_std: float = 0.01
    focal_aspect_std: float = 0.002

    def __post_init__(self) -> None:
        for name in ("person_yaw_deg", "camera_height_m", "camera_distance_m", "fov_long_side_deg", "person_fill"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"SceneConfig.{name}: expected (low, high) with low <= high, got {(lo, hi)}")
        if self.camera_distance_m[0] <= np.sqrt(2) * self.target_jitter_m:
            raise ValueError(
                f"SceneConfig.camera_distance_m must exceed sqrt(2) * target_jitter_m (no camera may look straight "
                f"down), got {self.camera_distance_m} with jitter {self.target_jitter_m}"
            )
        if not (self.fov_long_side_deg[0] > 0 and self.fov_long_side_deg[1] < 180):
            raise ValueError(f"SceneConfig.fov_long_side_deg must lie in (0, 180), got {self.fov_long_side_deg}")
        if len(self.image_sizes) != len(self.image_size_probs) or not self.image_sizes:
            raise ValueError(
                f"SceneConfig: {len(self.image_sizes)} image_sizes but {len(self.image_size_probs)} image_size_probs"
            )
        if min(self.image_size_probs) < 0 or sum(self.image_size_probs) <= 0:
            raise ValueError(f"SceneConfig.image_size_probs must be non-negative, got {self.image_size_probs}")


class Rig(NamedTuple):
    """A batch of camera rigs, padded to ``V`` views.

    Attributes:
        K: (B, V, 3, 3) intrinsics, pixels (no lens distortion).
        R: (B, V, 3, 3) world-to-camera-optical rotations.
        t: (B, V, 3) world-to-camera-optical translations, metres.
        image_wh: (B, V, 2) image width and height, pixels.
        view_mask: (B, V) bool, True for real views; padded views hold a copy of
            a real camera so their arithmetic stays finite, but must be ignored.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    image_wh: np.ndarray
    view_mask: np.ndarray


def sample_placement(rng: np.random.Generator, cfg: SceneConfig, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Random yaw and room position for ``batch_size`` persons.

    Returns:
        yaw_rad: (B,) rotation about the vertical axis, radians.
        offset_xy_m: (B, 2) pelvis position in the room, metres.
    """
    yaw = np.deg2rad(rng.uniform(*cfg.person_yaw_deg, size=batch_size))
    e = cfg.room_half_extent_m
    offset = rng.uniform(-e, e, size=(batch_size, 2))
    return yaw, offset


def place_person(joints_world: np.ndarray, yaw_rad: np.ndarray, offset_xy_m: np.ndarray) -> np.ndarray:
    """Rotate poses about the vertical axis through the pelvis and move the pelvis to ``offset_xy_m``.

    The pelvis is the midpoint of the hips (COCO 11, 12); heights are kept.

    Args:
        joints_world: (B, 17, 3) poses, world metres, z up.
        yaw_rad: (B,) yaw, radians (counter-clockwise seen from above).
        offset_xy_m: (B, 2) new pelvis x, y, metres.

    Returns:
        (B, 17, 3) placed poses.
    """
    joints = np.asarray(joints_world, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3:
        raise ValueError(f"joints_world: expected (B, J, 3), got {joints.shape}")
    pelvis = 0.5 * (joints[:, 11, :2] + joints[:, 12, :2])
    rel = joints[..., :2] - pelvis[:, None, :]
    c, s = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    out = np.empty_like(joints)
    out[..., 0] = c * rel[..., 0] - s * rel[..., 1] + offset_xy_m[:, None, 0]
    out[..., 1] = s * rel[..., 0] + c * rel[..., 1] + offset_xy_m[:, None, 1]
    out[..., 2] = joints[..., 2]
    return out


def _azimuths(rng: np.random.Generator, num_views: np.ndarray, vmax: int, min_sep_rad: float) -> np.ndarray:
    """(B, vmax) azimuths with at least ``min_sep_rad`` between neighbours among the first ``num_views``.

    Uniform over such configurations: gaps = min_sep + Dirichlet(1) share of the
    slack, a random start angle, then a random order of the views.
    """
    b = num_views.shape[0]
    sep = np.minimum(min_sep_rad, 0.9 * 2 * np.pi / np.maximum(num_views, 1))
    valid = np.arange(vmax)[None, :] < num_views[:, None]
    gaps = np.where(valid, rng.exponential(size=(b, vmax)), 0.0)
    gaps /= gaps.sum(axis=1, keepdims=True)
    gaps = sep[:, None] + (2 * np.pi - num_views * sep)[:, None] * gaps
    az = rng.uniform(0, 2 * np.pi, size=(b, 1)) + np.cumsum(gaps, axis=1) - gaps[:, :1]
    # Shuffle the real views so that view order carries no information.
    keys = np.where(valid, rng.random((b, vmax)), 2.0)
    order = np.argsort(keys, axis=1)
    return np.take_along_axis(az, order, axis=1)


def _look_at(eye: np.ndarray, target: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(..., 3, 3) world-to-optical rotations (rows x, y, z); batched ``look_at_rotation``."""
    z = target - eye
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    # x = z cross up (up = world z); cameras never look straight down here (distance >= 2 m).
    x = np.stack([z[..., 1], -z[..., 0], np.zeros_like(z[..., 0])], axis=-1)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    c, s = np.cos(roll)[..., None], np.sin(roll)[..., None]
    x_r = c * x - s * y
    y_r = s * x + c * y
    return np.stack([x_r, y_r, z], axis=-2)


def sample_rig(
    rng: np.random.Generator,
    cfg: SceneConfig,
    num_views: np.ndarray,
    person_centre_world: np.ndarray,
    vmax: int | None = None,
) -> Rig:
    """Sample one fresh camera rig per sample around each person.

    Args:
        rng: random generator.
        cfg: scene ranges.
        num_views: (B,) int, number of real views of each sample (>= 1).
        person_centre_world: (B, 3) body centre of each person, world metres;
            cameras are placed around its vertical axis and look near it.
        vmax: padded view count (default ``num_views.max()``).

    Returns:
        The rig, padded to ``vmax`` views.
    """
    num_views = np.asarray(num_views, dtype=np.int64)
    centre = np.asarray(person_centre_world, dtype=np.float64)
    if num_views.ndim != 1 or centre.shape != (num_views.shape[0], 3):
        raise ValueError(
            f"num_views: expected (B,) and person_centre_world (B, 3), got {num_views.shape} and {centre.shape}"
        )
    if num_views.size and num_views.min() < 1:
        raise ValueError("num_views must be >= 1 for every sample")
    b = num_views.shape[0]
    v = int(num_views.max()) if vmax is None else int(vmax)
    if num_views.size and num_views.max() > v:
        raise ValueError(f"vmax={v} is smaller than the largest num_views {num_views.max()}")
    valid = np.arange(v)[None, :] < num_views[:, None]

    az = _azimuths(rng, num_views, v, np.deg2rad(cfg.min_azimuth_sep_deg))
    dist = rng.uniform(*cfg.camera_distance_m, size=(b, v))
    eye = np.empty((b, v, 3))
    eye[..., 0] = centre[:, None, 0] + dist * np.cos(az)
    eye[..., 1] = centre[:, None, 1] + dist * np.sin(az)
    eye[..., 2] = rng.uniform(*cfg.camera_height_m, size=(b, v))
    target = centre[:, None, :] + rng.uniform(-cfg.target_jitter_m, cfg.target_jitter_m, size=(b, v, 3))
    roll_max = np.deg2rad(cfg.roll_max_deg)
    roll = np.clip(rng.normal(0.0, np.deg2rad(cfg.roll_std_deg), size=(b, v)), -roll_max, roll_max)
    R = _look_at(eye, target, roll)
    t = -np.einsum("bvij,bvj->bvi", R, eye)

    probs = np.asarray(cfg.image_size_probs, dtype=np.float64)
    sizes = np.asarray(cfg.image_sizes, dtype=np.float64)
    wh = sizes[rng.choice(len(sizes), size=(b, v), p=probs / probs.sum())]
    long_side = wh.max(axis=-1)
    # FOV range narrowed per camera so that the person fills cfg.person_fill of the image height.
    range_3d = np.linalg.norm(target - eye, axis=-1)
    half_person = np.tan(np.arctan2(0.5 * cfg.framing_height_m, range_3d))
    ratio = long_side / wh[..., 1]  # tan(fov_long / 2) = ratio * tan(fov_vertical / 2)
    tan_lo = np.maximum(np.tan(np.deg2rad(cfg.fov_long_side_deg[0]) / 2), ratio * half_person / cfg.person_fill[1])
    tan_hi = np.minimum(np.tan(np.deg2rad(cfg.fov_long_side_deg[1]) / 2), ratio * half_person / cfg.person_fill[0])
    tan_hi = np.maximum(tan_hi, tan_lo)
    half_fov = rng.uniform(np.arctan(tan_lo), np.arctan(tan_hi))
    fx = 0.5 * long_side / np.tan(half_fov)
    K = np.zeros((b, v, 3, 3))
    K[..., 0, 0] = fx
    K[..., 1, 1] = fx * (1.0 + rng.normal(0.0, cfg.focal_aspect_std, size=(b, v)))
    K[..., :2, 2] = wh * (0.5 + rng.normal(0.0, cfg.principal_point_std, size=(b, v, 2)))
    K[..., 2, 2] = 1.0

    # Padded views: copies of view 0 (finite arithmetic), masked out.
    pad = ~valid
    if pad.any():
        for arr in (K, R, t, wh):
            arr[pad] = np.broadcast_to(arr[:, :1], arr.shape)[pad]
    return Rig(K=K, R=R, t=t, image_wh=wh, view_mask=valid)


def camera_centres(rig: Rig) -> np.ndarray:
    """(B, V, 3) camera centres in the world, ``C = -R^T t``, metres."""
    return -np.einsum("bvji,bvj->bvi", rig.R, rig.t)


def project_batch(rig: Rig, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into every view of every sample (pinhole, no distortion).

    Args:
        rig: the rigs, (B, V) cameras.
        points_world: (B, J, 3) world points, metres.

    Returns:
        pixels: (B, V, J, 2) pixel coordinates; NaN behind the camera and in padded views.
        depth: (B, V, J) optical z, metres (<= 0 behind the camera).
    """
    pts = np.asarray(points_world, dtype=np.float64)
    b = rig.view_mask.shape[0]
    if pts.ndim != 3 or pts.shape[0] != b or pts.shape[-1] != 3:
        raise ValueError(f"points_world: expected ({b}, J, 3), got {pts.shape}")
    R = rig.R[:, :, None]  # (B, V, 1, 3, 3)
    t = rig.t[:, :, None]  # (B, V, 1, 3)
    X, Y, Z = (pts[:, None, :, k] for k in range(3))  # (B, 1, J)
    x = R[..., 0, 0] * X + R[..., 0, 1] * Y + R[..., 0, 2] * Z + t[..., 0]
    y = R[..., 1, 0] * X + R[..., 1, 1] * Y + R[..., 1, 2] * Z + t[..., 1]
    depth = R[..., 2, 0] * X + R[..., 2, 1] * Y + R[..., 2, 2] * Z + t[..., 2]
    ok = (depth > 1e-9) & rig.view_mask[:, :, None]
    inv = np.divide(1.0, depth, out=np.full_like(depth, np.nan), where=ok)
    x *= inv
    y *= inv
    K = rig.K[:, :, None]
    out = np.empty((*depth.shape, 2))
    out[..., 0] = K[..., 0, 0] * x + K[..., 0, 1] * y + K[..., 0, 2]
    out[..., 1] = K[..., 1, 1] * y + K[..., 1, 2]
    return out, depth


def rig_to_cameras(rig: Rig, b: int) -> list[Camera]:
    """The real views of sample ``b`` as :class:`Camera` objects (names ``synth_0``, ``synth_1``, ...)."""
    cams = []
    for v in np.flatnonzero(rig.view_mask[b]):
        w, h = (round(float(x)) for x in rig.image_wh[b, v])
        cams.append(
            Camera(name=f"synth_{v}", K=rig.K[b, v], D=np.zeros(0), image_size=(w, h), R=rig.R[b, v], t=rig.t[b, v])
        )
    return cams
