"""The one place that chooses how the lifter's preprocessing runs: C kernels or numpy.

Four steps of every set have an optional C kernel (``rumpl_ros.native``, built by
``setup.py`` where a compiler is found) beside their numpy reference:

- ``normalize``: reference ``geometry.projection.pixels_to_normalized_many`` (numpy and
  OpenCV), kernel ``native.undistort`` (``undistort.c``);
- ``build_inputs``: reference ``model.features.build_inputs`` (numpy), kernel
  ``native.lift_prep`` (``lift_prep.c``);
- ``pair_costs``: the multi-person association's pair costs, reference
  ``pipeline.multi_association._pair_list_costs`` (numpy), kernel ``native.pair_costs``
  (``pair_costs.c``);
- ``merge_clusters``: the association's greedy average-linkage merges, reference
  ``pipeline.multi_association._merge_clusters`` (numpy), kernel ``native.clustering``
  (``clustering.c``).

The kernels give the references' values (undistortion, pair costs and cluster merges bit for bit, the
inputs to rounding; ``test/native``) several to more than ten times faster, which the
lifter's rate and the latency after the last camera's message need. The references
never call a kernel; :func:`select` returns either the references or wrappers of the
kernels that take every input the references take: inputs a kernel does not handle
(``equidistant`` cameras, an explicit ``triangulator``, empty batches, shapes other than
the runtime's, non-finite projection matrices, non-finite or negative keypoint weights, NaN links)
go to the reference inside the wrapper, so a wrapper is a drop-in replacement of its
reference.

Usage (the runtime ``Lifter``, the association, training data, evaluation, replay)::

    prep = preprocessing.select(kind)           # "auto" (default), "native" or "numpy"
    norm = prep.normalize(camera_batch, pixels)  # as pixels_to_normalized_many
    inp = prep.build_inputs(*ray_arrays)         # as features.build_inputs
    cost = prep.pair_costs(centres, cam_of, dirs, weights, ia, ib, min_common, flip)
    label = prep.merge_clusters(state, link)    # as multi_association._merge_clusters
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from rumpl_ros.geometry.camera import Camera
from rumpl_ros.geometry.projection import (
    UNDISTORT_TOL_PX,
    CameraBatch,
    pixels_to_normalized,
    pixels_to_normalized_many,
)
from rumpl_ros.geometry.triangulation import DEFAULT_CONF_THRESHOLD, DEFAULT_REPROJ_THRESHOLD_M
from rumpl_ros.native import clustering as _clustering
from rumpl_ros.native import kernels as _kernels
from rumpl_ros.native import pair_costs as _pair_costs
from rumpl_ros.native import undistort as _undistort

from .errors import ModelError
from .features import (
    OFFSET_SCALE_M,
    POSITION_SCALE_M,
    LifterInputs,
    Triangulator,
    _single_view_centre,
    build_inputs,
)

__all__ = ["PREPROCESSING", "Preprocessing", "select"]

log = logging.getLogger("rumpl.preprocessing")

#: The kinds :func:`select` takes.
PREPROCESSING = ("auto", "native", "numpy")


class Preprocessing(NamedTuple):
    """The preprocessing functions to use, and what they are.

    Attributes:
        name: what runs: ``"native"`` (all four C kernels) or ``"numpy"`` (at least one step
            on its reference; see ``reason``).
        normalize: ``(cameras | CameraBatch, pixels (C, ..., 2)) -> (C, ..., 2)``, the
            signature and values of ``projection.pixels_to_normalized_many``.
        build_inputs: ``(*RayArrays, triangulator=None) -> LifterInputs``, the signature and
            values of ``features.build_inputs``.
        pair_costs: ``(centres, cam_of, dirs, weights, ia, ib, min_common, flip,
            with_variant=False) -> (M,) costs [, (M,) mirrored]``, the signature and values of
            ``multi_association._pair_list_costs`` (world metres).
        merge_clusters: ``(state (N, N, 3), link (N, N)) -> (N,) labels``, both arrays updated
            in place, the signature and values of ``multi_association._merge_clusters``.
        reason: why the kernels are not (all) used; "" when they are.
    """

    name: str
    normalize: Callable[[Sequence[Camera] | CameraBatch, np.ndarray], np.ndarray]
    build_inputs: Callable[..., LifterInputs]
    pair_costs: Callable[..., np.ndarray | tuple[np.ndarray, np.ndarray]]
    merge_clusters: Callable[[np.ndarray, np.ndarray], np.ndarray]
    reason: str


# --------------------------------------------------------------------------- kernel wrappers

_UNDISTORT_MANY = _undistort.MANY  # rumpl_undistort_many (None where the kernel is not built)
_address = _undistort.address

#: Kernel constants of the ``CameraBatch`` objects seen: id -> (batch, params, params address).
#: The entry holds the batch (its id stays unique); the runtime reuses a few batches.
_PARAMS: dict[int, tuple[CameraBatch, np.ndarray, int]] = {}
_PARAMS_CACHE_SIZE = 64


def _batch_params(batch: CameraBatch) -> int:
    """Address of the kernel's per-camera constants of ``batch`` (cached while the batch is reused)."""
    hit = _PARAMS.get(id(batch))
    if hit is not None and hit[0] is batch:
        return hit[2]
    params = _undistort.camera_params(batch.cameras, UNDISTORT_TOL_PX)
    if len(_PARAMS) >= _PARAMS_CACHE_SIZE:
        _PARAMS.clear()
    _PARAMS[id(batch)] = (batch, params, params.ctypes.data)
    return params.ctypes.data


def _native_normalize(cameras: Sequence[Camera] | CameraBatch, pixels: np.ndarray) -> np.ndarray:
    """``pixels_to_normalized_many`` through the undistortion kernel (OpenCV for ``equidistant`` cameras).

    Empty and malformed ``pixels`` go to the reference (its result or its ``ValueError``).
    """
    batch = cameras if isinstance(cameras, CameraBatch) else CameraBatch(cameras)
    px = pixels if isinstance(pixels, np.ndarray) else np.asarray(pixels)
    c = len(batch.cameras)
    if px.ndim < 2 or px.shape[0] != c or px.shape[-1] != 2 or px.size == 0:
        return pixels_to_normalized_many(batch, px)
    src = np.ascontiguousarray(px, dtype=np.float64)
    out = np.empty(src.shape)
    if _UNDISTORT_MANY(c, src.size // (2 * c), _batch_params(batch), _address(src), _address(out)) < 0:
        raise RuntimeError("native undistortion: bad arguments")
    for i in batch.equidistant:
        out[i] = pixels_to_normalized(batch.cameras[i], src[i])
    return out


def _kernel_inputs(
    ray_dirs: np.ndarray,
    cam_centres: np.ndarray,
    confidence: np.ndarray,
    joint_mask: np.ndarray,
    points_norm: np.ndarray,
    projections: np.ndarray,
) -> LifterInputs | None:
    """``build_inputs`` with the default triangulation through the ``lift_prep`` kernel.

    None where the kernel declines the inputs (shapes other than the runtime's, empty
    batches, non-finite projections): the caller then runs the reference.
    """

    def fallback_centre(persons: np.ndarray) -> np.ndarray:  # persons without a triangulated joint (rare)
        mask = np.asarray(joint_mask, dtype=bool)[persons]
        dirs = np.asarray(ray_dirs, dtype=np.float64)[persons]
        if not np.isfinite(dirs).all():
            dirs = np.nan_to_num(dirs)
        dirs = np.where(mask[..., None], dirs, 0.0)
        return _single_view_centre(dirs, np.asarray(cam_centres, dtype=np.float64)[persons], mask)

    try:
        out = _kernels.lift_prep(
            ray_dirs, cam_centres, confidence, joint_mask, points_norm, projections,
            conf_threshold=DEFAULT_CONF_THRESHOLD, reproj_threshold_m=DEFAULT_REPROJ_THRESHOLD_M, min_views=2,
            position_scale_m=POSITION_SCALE_M, offset_scale_m=OFFSET_SCALE_M, centre_fallback=fallback_centre,
        )  # fmt: skip
    except ValueError:  # not the kernel's input form: the reference handles (or rejects) it
        return None
    if out is None:
        return None
    return LifterInputs(
        ray_features=out.ray_features,
        confidence=out.confidence,
        token_mask=out.joint_mask,
        init_joints=out.init_joints,
        init_state=out.init_state,
        centre_world=out.centre_world,
        triangulated_world=out.triangulated_world,
        observed=out.observed,
    )


def _native_build_inputs(
    ray_dirs: np.ndarray,
    cam_centres: np.ndarray,
    confidence: np.ndarray,
    joint_mask: np.ndarray,
    points_norm: np.ndarray,
    projections: np.ndarray,
    focal_px: np.ndarray,
    *,
    triangulator: Triangulator | None = None,
) -> LifterInputs:
    """``features.build_inputs`` through the ``lift_prep`` kernel; the reference where the kernel does not apply.

    The kernel implements the default triangulation (``triangulator=None``); with another
    triangulator, or inputs the kernel declines, the reference runs.
    """
    if triangulator is None:
        fast = _kernel_inputs(ray_dirs, cam_centres, confidence, joint_mask, points_norm, projections)
        if fast is not None:
            return fast
    return build_inputs(
        ray_dirs, cam_centres, confidence, joint_mask, points_norm, projections, focal_px, triangulator=triangulator
    )


def _pair_costs_reference() -> Callable[..., np.ndarray | tuple[np.ndarray, np.ndarray]]:
    """``multi_association._pair_list_costs`` (imported here, at selection time: the pipeline imports this module)."""
    from rumpl_ros.pipeline.multi_association import _pair_list_costs

    return _pair_list_costs


def _native_pair_costs(
    centres: np.ndarray,
    cam_of: np.ndarray,
    dirs: np.ndarray,
    weights: np.ndarray,
    ia: np.ndarray,
    ib: np.ndarray,
    min_common: int,
    flip: np.ndarray | None,
    with_variant: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """``multi_association._pair_list_costs`` through the pair-cost kernel; the reference where the kernel declines.

    The kernel declines non-finite or negative weights, non-finite or huge directions of
    weighted joints and camera centres, more than ``native.pair_costs.MAX_JOINTS`` joints and
    shapes other than the reference's (``native.pair_costs.pair_list_costs``).
    """
    out = _pair_costs.pair_list_costs(centres, cam_of, dirs, weights, ia, ib, min_common, flip, with_variant)
    if out is None:
        return _pair_costs_reference()(centres, cam_of, dirs, weights, ia, ib, min_common, flip, with_variant)
    return out


def _merge_clusters_reference() -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``multi_association._merge_clusters`` (imported here, at selection time: the pipeline imports this module)."""
    from rumpl_ros.pipeline.multi_association import _merge_clusters

    return _merge_clusters


def _native_merge_clusters(state: np.ndarray, link: np.ndarray) -> np.ndarray:
    """``multi_association._merge_clusters`` through the clustering kernel; the reference where the kernel declines.

    The kernel declines a NaN in ``link``, N = 0 and arrays it cannot update in place (not
    float64, not C-contiguous, read-only; ``native.clustering.merge_clusters``).
    """
    out = _clustering.merge_clusters(state, link)
    if out is None:
        return _merge_clusters_reference()(state, link)
    return out


# --------------------------------------------------------------------------- selection

_SELECTED: dict[str, Preprocessing] = {}


def _missing() -> list[str]:
    """Why each kernel that is not available is not ([] when all are)."""
    out = []
    if not _kernels.available():
        out.append(f"lift_prep kernel: {_kernels.unavailable_reason() or 'not available'}")
    if not _undistort.available():
        out.append(f"undistortion kernel: {_undistort.unavailable_reason() or 'not available'}")
    if not _pair_costs.available():
        out.append(f"pair-cost kernel: {_pair_costs.unavailable_reason() or 'not available'}")
    if not _clustering.available():
        out.append(f"clustering kernel: {_clustering.unavailable_reason() or 'not available'}")
    return out


def _choose(kind: str) -> Preprocessing:
    reference_pairs, reference_merges = _pair_costs_reference(), _merge_clusters_reference()
    if kind == "numpy":
        return Preprocessing("numpy", pixels_to_normalized_many, build_inputs, reference_pairs, reference_merges,
                             "numpy preprocessing requested")
    missing = _missing()
    if not missing:
        return Preprocessing("native", _native_normalize, _native_build_inputs, _native_pair_costs,
                             _native_merge_clusters, "")
    reason = "; ".join(missing)
    if kind == "native":
        raise ModelError(f"native preprocessing unavailable ({reason}); build the kernels with pip install -e .")
    undistort_ok, prep_ok = _undistort.available(), _kernels.available()
    normalize = _native_normalize if undistort_ok else pixels_to_normalized_many
    inputs = _native_build_inputs if prep_ok else build_inputs
    pairs = _native_pair_costs if _pair_costs.available() else reference_pairs
    merges = _native_merge_clusters if _clustering.available() else reference_merges
    if undistort_ok != prep_ok:  # one of the lifter's two kernels is missing
        reason += f" (the {'undistortion' if undistort_ok else 'lift_prep'} kernel still runs)"
    log.info("native preprocessing unavailable, using numpy: %s", reason)
    return Preprocessing("numpy", normalize, inputs, pairs, merges, reason)


def select(kind: str = "auto") -> Preprocessing:
    """The preprocessing of ``kind`` (cached: cheap to call at every lift).

    Args:
        kind: ``"native"``: all four C kernels (wrapped: they take every input the
            references take); ``"numpy"``: the reference functions themselves; ``"auto"``:
            ``"native"`` where all kernels are built, else each step on its kernel where that
            one is built and on its reference otherwise, named ``"numpy"`` with the reason
            (the missing kernels; logged once at info level).

    Raises:
        ValueError: an unknown ``kind``.
        ModelError: ``kind="native"`` where a kernel is not available (the message says why).
    """
    hit = _SELECTED.get(kind)
    if hit is not None:
        return hit
    if kind not in PREPROCESSING:
        raise ValueError(f"preprocessing must be one of {PREPROCESSING}, got {kind!r}")
    out = _choose(kind)
    _SELECTED[kind] = out
    return out
