"""Storage of MHP 2D-3D pairs: compact ``.npz`` shards (numpy only, readable without the extra).

One shard holds ``P`` posed bodies, each seen by ``V`` cameras (``n = P * V``
views). Per view it stores the camera and the detector's output relative to
the ground truth's projection, so a view costs about 200 bytes before
compression; the ground truth itself (anny's COCO-17 regressor on the posed
mesh, world metres) is stored once per pose.

Arrays (``n`` views, ``P`` poses):

============== ================ ============================================================
key            shape, dtype     content
============== ================ ============================================================
joints_world   (P, 17, 3) f32   ground truth, world frame (REP-103, z up), metres
phenotype      (P, 6) f16       anny phenotype (gender, age, muscle, weight, height, proportions)
trial          (P,) str         CMU trial ``SS_TT`` of the pose
frame          (P,) i32         frame index in the trial (at ``target_fps``)
pose_index     (n,) i32         pose of each view
K4             (n, 4) f32       fx, fy, cx, cy, pixels (no skew, no distortion)
R              (n, 3, 3) f32    world -> camera optical rotation
t              (n, 3) f32       world -> camera optical translation, metres
image_wh       (n, 2) i16       image width, height, pixels
detected       (n,) bool        MediaPipe found a person in the crop
in_image       (n,) bool        some of the body is inside the image (else no crop was run)
residual_px    (n, 17, 2) f16   detection minus projection of ``joints_world``, pixels; NaN if not detected
confidence     (n, 17) f16      MediaPipe visibility in [0, 1]; 0 if not detected
mesh_occluded  (n,) u32         bit j set: joint j's pixel shows another body part in front of it
crop           (n, 3) f32       crop (u0, v0, side) in full-image pixels
============== ================ ============================================================

Scalars: ``seed``, ``shard``, ``meta`` (JSON: versions, configuration).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

__all__ = ["SHARD_GLOB", "ViewPairs", "load_shards", "read_shard", "shard_path", "write_shard"]

SHARD_GLOB = "shard_*.npz"


class ViewPairs(NamedTuple):
    """Views of one or more shards, flattened (``n`` views, ``P`` poses); see the module table."""

    joints_world: np.ndarray
    phenotype: np.ndarray
    trial: np.ndarray
    frame: np.ndarray
    pose_index: np.ndarray
    K4: np.ndarray
    R: np.ndarray
    t: np.ndarray
    image_wh: np.ndarray
    detected: np.ndarray
    in_image: np.ndarray
    residual_px: np.ndarray
    confidence: np.ndarray
    mesh_occluded: np.ndarray
    crop: np.ndarray

    @property
    def num_views(self) -> int:
        return int(self.pose_index.shape[0])

    def K(self) -> np.ndarray:
        """(n, 3, 3) float64 intrinsics."""
        k = np.zeros((self.num_views, 3, 3))
        k[:, 0, 0], k[:, 1, 1], k[:, 0, 2], k[:, 1, 2] = self.K4.astype(np.float64).T
        k[:, 2, 2] = 1.0
        return k

    def view_joints(self) -> np.ndarray:
        """(n, 17, 3) float64 ground truth of each view's pose, world metres."""
        return self.joints_world[self.pose_index].astype(np.float64)

    def projections(self) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth pixels (n, 17, 2) and optical depths (n, 17) of each view."""
        x = np.einsum("nij,nkj->nki", self.R.astype(np.float64), self.view_joints())
        x += self.t[:, None].astype(np.float64)
        z = x[..., 2]
        k = self.K4.astype(np.float64)
        u = k[:, None, 0] * x[..., 0] / z + k[:, None, 2]
        v = k[:, None, 1] * x[..., 1] / z + k[:, None, 3]
        return np.stack([u, v], axis=-1), z

    def detections(self) -> np.ndarray:
        """(n, 17, 2) float64 detected pixels (projection + residual; NaN if not detected)."""
        px, _ = self.projections()
        return px + self.residual_px.astype(np.float64)


def shard_path(out_dir: str | Path, index: int) -> Path:
    """``<out_dir>/shard_00012.npz``."""
    return Path(out_dir) / f"shard_{int(index):05d}.npz"


def write_shard(
    path: str | Path, arrays: dict[str, np.ndarray], *, seed: int, shard: int, meta: dict[str, Any]
) -> Path:
    """Write a shard atomically (temporary file, then rename), compressed.

    Args:
        path: destination ``.npz``.
        arrays: every key of :class:`ViewPairs`, in the module table's dtypes.
        seed: master seed of the run.
        shard: shard index (its random stream is ``default_rng([seed, shard])``).
        meta: JSON-serialisable provenance.
    """
    missing = sorted(set(ViewPairs._fields) - set(arrays))
    if missing:
        raise ValueError(f"write_shard: missing arrays {missing}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
    np.savez_compressed(
        tmp, seed=np.int64(seed), shard=np.int64(shard), meta=np.str_(json.dumps(meta, sort_keys=True)), **arrays
    )
    os.replace(tmp, path)
    return path


def read_shard(path: str | Path) -> tuple[ViewPairs, dict[str, Any]]:
    """One shard's views and its provenance (``meta`` plus ``seed`` and ``shard``)."""
    with np.load(path, allow_pickle=False) as npz:
        pairs = ViewPairs(**{k: npz[k] for k in ViewPairs._fields})
        meta = json.loads(str(npz["meta"]))
        meta.update(seed=int(npz["seed"]), shard=int(npz["shard"]))
    return pairs, meta


def load_shards(paths: Iterable[str | Path]) -> tuple[ViewPairs, list[dict[str, Any]]]:
    """Concatenate shards (pose indices re-based); returns the views and each shard's provenance."""
    parts, metas = [], []
    offset = 0
    for p in sorted(Path(x) for x in paths):
        pairs, meta = read_shard(p)
        parts.append(pairs._replace(pose_index=pairs.pose_index + offset))
        offset += pairs.joints_world.shape[0]
        metas.append(meta)
    if not parts:
        raise FileNotFoundError("load_shards: no shard given")
    return ViewPairs(*(np.concatenate(cols) for cols in zip(*parts, strict=True))), metas
