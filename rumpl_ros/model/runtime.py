"""Runtime ``Lifter``: loads the TorchScript export and lifts persons seen by cameras.

The only inputs are calibrated cameras and 2D keypoints; preprocessing (undistort,
world rays, robust triangulation, recentring) is ``model.features``, exactly as
in training.
"""

from __future__ import annotations

import json
import logging
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from rumpl_ros.geometry import Camera, normalized_to_directions_world, pixels_to_normalized
from rumpl_ros.skeleton import NUM_JOINTS

from .errors import ModelError, ModelFileError
from .export import FEATURE_VERSION, META_FILE
from .features import POSITION_SCALE_M, LifterInputs, build_inputs

__all__ = ["LiftResult", "Lifter", "PersonViews", "views_to_arrays"]

log = logging.getLogger("rumpl.lifter")


class PersonViews(NamedTuple):
    """One person's 2D observations.

    Attributes:
        cameras: the V cameras that see the person.
        pixels: (V, 17, 2) raw pixels, NaN where missing.
        confidence: (V, 17) in [0, 1], 0 where missing.
    """

    cameras: Sequence[Camera]
    pixels: np.ndarray
    confidence: np.ndarray


class LiftResult(NamedTuple):
    """Lifted skeletons of P persons.

    Attributes:
        joints_world_m: (P, 17, 3) world metres; NaN where not valid.
        confidence: (P, 17) in [0, 1]; 0 where not valid.
        valid: (P, 17) bool: seen by at least one view (never invented silently).
        triangulated_world_m: (P, 17, 3) the robust triangulation used as the start (NaN where none).
        num_views: (P, 17) views that observed each joint.
    """

    joints_world_m: np.ndarray
    confidence: np.ndarray
    valid: np.ndarray
    triangulated_world_m: np.ndarray
    num_views: np.ndarray


class RayArrays(NamedTuple):
    """Padded arrays for ``features.build_inputs`` (P persons, V = max views)."""

    ray_dirs: np.ndarray
    cam_centres: np.ndarray
    confidence: np.ndarray
    joint_mask: np.ndarray
    points_norm: np.ndarray
    projections: np.ndarray
    focal_px: np.ndarray


def views_to_arrays(persons: Sequence[PersonViews]) -> RayArrays:
    """Undistort every person's keypoints and form world rays, padded to the max view count.

    The keypoints of all persons seen by the same ``Camera`` object are undistorted in
    one call (a set of P persons and V cameras costs V calls, not P x V).
    """
    p = len(persons)
    v = max((len(x.cameras) for x in persons), default=0)
    j = NUM_JOINTS
    centres = np.zeros((p, v, 3))
    proj = np.zeros((p, v, 3, 4))
    proj[..., :3, :3] = np.eye(3)
    focal = np.ones((p, v))
    px_all = np.full((p, v, j, 2), np.nan)
    cf_all = np.zeros((p, v, j))
    norm = np.full((p, v, j, 2), np.nan)
    dirs_raw = np.zeros((p, v, j, 3))
    groups: dict[int, tuple[Camera, list[tuple[int, int]]]] = {}
    for i, person in enumerate(persons):
        n = len(person.cameras)
        px_all[i, :n] = np.asarray(person.pixels, dtype=np.float64).reshape(n, j, 2)
        cf_all[i, :n] = np.asarray(person.confidence, dtype=np.float64).reshape(n, j)
        for k, cam in enumerate(person.cameras):
            groups.setdefault(id(cam), (cam, []))[1].append((i, k))
            centres[i, k] = cam.centre_world
            proj[i, k] = cam.projection_matrix
            focal[i, k] = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
    for cam, slots in groups.values():
        ii, kk = np.array(slots).T
        xy = pixels_to_normalized(cam, px_all[ii, kk])
        norm[ii, kk] = xy
        dirs_raw[ii, kk] = normalized_to_directions_world(cam, xy)
    mask = np.all(np.isfinite(norm), axis=-1) & np.isfinite(cf_all) & (cf_all > 0)
    dirs = np.where(mask[..., None], np.nan_to_num(dirs_raw), 0.0)
    conf = np.where(mask, np.clip(np.nan_to_num(cf_all), 0.0, 1.0), 0.0)
    norm = np.where(mask[..., None], norm, np.nan)
    return RayArrays(dirs, centres, conf, mask, norm, proj, focal)


class Lifter:
    """Load a RUMPL TorchScript export and lift batches of persons on the CPU.

    Args:
        model_path: the ``.ts`` file (default: the shipped model).
        threads: torch intra-op threads (``torch.set_num_threads``); 0 keeps torch's default.

    Raises:
        ModelFileError: missing or unreadable file, or not a RUMPL export.
    """

    def __init__(self, model_path: str | Path | None = None, *, threads: int = 1) -> None:
        if model_path is None:
            from rumpl_ros.resources import default_model_path  # deferred: only for the default

            model_path = default_model_path()
        path = Path(model_path)
        if not path.is_file():
            raise ModelFileError(f"lifter model not found: {path}")
        extra = {META_FILE: ""}
        try:
            module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        except (RuntimeError, ValueError, OSError) as exc:
            raise ModelFileError(f"{path}: not a TorchScript file ({str(exc).splitlines()[0]})") from None
        try:
            meta = json.loads(extra[META_FILE] or "{}")
        except json.JSONDecodeError:
            meta = {}
        if meta.get("format") != "rumpl_ros.lifter":
            raise ModelFileError(f"{path}: TorchScript file without rumpl_ros metadata ({META_FILE})")
        if meta.get("feature_version") != FEATURE_VERSION or meta.get("position_scale_m") != POSITION_SCALE_M:
            raise ModelFileError(
                f"{path}: feature version {meta.get('feature_version')} / scale {meta.get('position_scale_m')} "
                f"does not match this rumpl_ros (version {FEATURE_VERSION}, scale {POSITION_SCALE_M}); re-export it"
            )
        if threads > 0:
            torch.set_num_threads(threads)
        self.path = path
        self.meta = meta
        with warnings.catch_warnings():  # freeze/optimize_for_inference are deprecated but still the fastest path
            warnings.simplefilter("ignore", DeprecationWarning)
            self._module = torch.jit.optimize_for_inference(torch.jit.freeze(module.eval()))

    def warmup(self, runs: int = 5, max_views: int = 4) -> None:
        """Run a few dummy lifts so that the first real ones are not slow (TorchScript profiling runs)."""
        rng = np.random.default_rng(0)
        for k in range(runs):
            v = 1 + k % max_views
            dirs = rng.normal(size=(1, v, NUM_JOINTS, 3))
            dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
            centres = rng.normal(size=(1, v, 3)) * 3
            norm = rng.normal(size=(1, v, NUM_JOINTS, 2)) * 0.1
            proj = np.tile(np.eye(3, 4), (1, v, 1, 1))
            arrays = RayArrays(dirs, centres, np.full((1, v, NUM_JOINTS), 0.9), np.ones((1, v, NUM_JOINTS), bool),
                               norm, proj, np.full((1, v), 1000.0))
            self.lift_inputs(build_inputs(*arrays))

    def lift_inputs(self, inp: LifterInputs) -> np.ndarray:
        """Network forward on prepared inputs: (B, J, 3) world metres (NaN where unobserved)."""
        if inp.ray_features.shape[0] == 0:
            return np.zeros((0, NUM_JOINTS, 3))
        with torch.inference_mode():
            out = self._module(
                torch.from_numpy(inp.ray_features),
                torch.from_numpy(inp.confidence),
                torch.from_numpy(inp.token_mask),
                torch.from_numpy(inp.init_joints),
                torch.from_numpy(inp.init_state),
            )
        world = out.double().numpy() * POSITION_SCALE_M + inp.centre_world[:, None, :]
        return np.where(inp.observed[..., None], world, np.nan)

    def lift_arrays(self, arrays: RayArrays) -> LiftResult:
        """Lift padded ray arrays (see ``views_to_arrays``)."""
        p = arrays.ray_dirs.shape[0]
        if p == 0 or arrays.ray_dirs.shape[1] == 0:
            empty = np.zeros((p, NUM_JOINTS))
            nan3 = np.full((p, NUM_JOINTS, 3), np.nan)
            return LiftResult(nan3, empty, empty.astype(bool), nan3.copy(), empty.astype(int))
        inp = build_inputs(*arrays)
        joints = self.lift_inputs(inp)
        valid = inp.observed & np.all(np.isfinite(joints), axis=-1)
        joints = np.where(valid[..., None], joints, np.nan)
        nviews = arrays.joint_mask.sum(axis=1)
        conf = joint_confidence(arrays.confidence, arrays.joint_mask)
        conf = np.where(valid, conf, 0.0)
        return LiftResult(joints, conf, valid, inp.triangulated_world, nviews)

    def lift(self, persons: Sequence[PersonViews]) -> LiftResult:
        """Lift P persons, each with its own cameras, in one batched network call."""
        if any(len(x.cameras) == 0 for x in persons):
            raise ModelError("every person needs at least one view")
        return self.lift_arrays(views_to_arrays(persons))


def joint_confidence(confidence: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per-joint output confidence from the views' detector confidences.

    Mean of the two most confident views where two or more see the joint; half the
    single view's confidence where one does (its depth comes from the pose prior).

    Args:
        confidence: (P, V, J); mask: (P, V, J).
    Returns:
        (P, J) in [0, 1].
    """
    c = np.where(mask, confidence, 0.0)
    if c.shape[1] == 0:
        return np.zeros((c.shape[0], c.shape[2]))
    top = -np.sort(-c, axis=1)
    n = mask.sum(axis=1)
    two = top[:, :2].mean(axis=1) if c.shape[1] >= 2 else top[:, 0]
    return np.clip(np.where(n >= 2, two, 0.5 * top[:, 0]), 0.0, 1.0)
