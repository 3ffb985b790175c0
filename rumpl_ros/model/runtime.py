"""Runtime ``Lifter``: loads a RUMPL model file and lifts persons seen by cameras.

The only inputs are calibrated cameras and 2D keypoints; preprocessing (undistort,
world rays, robust triangulation, recentring) is ``model.features``, exactly as
in training. The network runs on ONNX Runtime (``model.onnx_network``) or, where that
cannot run, on the TorchScript file itself; both are the one ``network.RumplLifter``.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from rumpl_ros.geometry import Camera
from rumpl_ros.geometry.projection import CameraBatch
from rumpl_ros.skeleton import NUM_JOINTS

from . import onnx_network
from .errors import ModelError
from .features import POSITION_SCALE_M, LifterInputs
from .model_file import load_model_file
from .network import COVARIANCE_UNIT_M
from .preprocessing import Preprocessing, select

__all__ = ["BACKENDS", "LiftResult", "Lifter", "PersonViews", "covariance_matrices", "load_model_file",
           "views_to_arrays"]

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
        covariance_world_m2: (P, 17, 3, 3) covariance of each joint's error, world axes,
            square metres (NaN where not valid); None where the model has no uncertainty
            head (``LifterConfig.uncertainty_width``).
    """

    joints_world_m: np.ndarray
    confidence: np.ndarray
    valid: np.ndarray
    triangulated_world_m: np.ndarray
    num_views: np.ndarray
    covariance_world_m2: np.ndarray | None = None


class RayArrays(NamedTuple):
    """Padded arrays for ``features.build_inputs`` (P persons, V = max views)."""

    ray_dirs: np.ndarray
    cam_centres: np.ndarray
    confidence: np.ndarray
    joint_mask: np.ndarray
    points_norm: np.ndarray
    projections: np.ndarray
    focal_px: np.ndarray


class _Layout(NamedTuple):
    """Where each person's views go, and the padded per-view constants, for one arrangement of cameras.

    Built once per distinct tuple of per-person camera lists and reused while the
    cameras stay the same objects (the entry holds them, so their ids stay unique).
    """

    cameras: tuple[tuple[Camera, ...], ...]  # each person's cameras (held: keeps their ids unique)
    batch: CameraBatch  # the distinct cameras
    person_idx: np.ndarray  # (S,) person of each observed (person, view) slot
    view_idx: np.ndarray  # (S,) view of each slot
    camera_idx: np.ndarray  # (S,) camera of each slot (index into batch.cameras)
    rank: np.ndarray  # (S,) position of the slot among its camera's slots
    per_camera: int  # most slots of one camera
    rotations: np.ndarray  # (P, V, 3, 3) world-to-optical rotation (identity for padding)
    rot_xy: np.ndarray  # (P, V, 2, 3) its first two rows (world direction of [x, y, 1] is x R0 + y R1 + R2)
    rot_z: np.ndarray  # (P, V, 1, 3) its third row
    centres: np.ndarray  # (P, V, 3) camera centres, world metres (0 for padding)
    projections: np.ndarray  # (P, V, 3, 4) [R | t] ([I | 0] for padding)
    focal_px: np.ndarray  # (P, V) mean focal length, pixels (1 for padding)
    direct: bool  # one person, each view its own camera: the slots are the views in order (no regrouping)


_LAYOUTS: dict[tuple[tuple[int, ...], ...], _Layout] = {}
_LAYOUT_CACHE_SIZE = 64


def _build_layout(cameras: tuple[tuple[Camera, ...], ...]) -> _Layout:
    """The ``_Layout`` of P persons seen by the given cameras (views padded to the most)."""
    p = len(cameras)
    v = max((len(c) for c in cameras), default=0)
    index: dict[int, int] = {}
    distinct: list[Camera] = []
    slot_cam = np.full((p, v), -1, dtype=np.intp)
    for i, cams in enumerate(cameras):
        for k, cam in enumerate(cams):
            if id(cam) not in index:
                index[id(cam)] = len(distinct)
                distinct.append(cam)
            slot_cam[i, k] = index[id(cam)]
    ii, kk = np.nonzero(slot_cam >= 0)
    cc = slot_cam[ii, kk]
    counts = np.bincount(cc, minlength=len(distinct))
    rank = np.empty_like(cc)
    rank[np.argsort(cc, kind="stable")] = np.arange(len(cc)) - np.repeat(np.cumsum(counts) - counts, counts)
    # Row -1 of each table is the padding view.
    rot = np.stack([*(c.R for c in distinct), np.eye(3)])
    centre = np.stack([*(c.centre_world for c in distinct), np.zeros(3)])
    proj = np.stack([*(c.projection_matrix for c in distinct), np.eye(3, 4)])
    focal = np.array([*(0.5 * (c.K[0, 0] + c.K[1, 1]) for c in distinct), 1.0])
    rotations = rot[slot_cam]
    layout = _Layout(
        cameras, CameraBatch(distinct), ii, kk, cc, rank, int(counts.max(initial=0)),
        rotations, np.ascontiguousarray(rotations[..., :2, :]), np.ascontiguousarray(rotations[..., 2:3, :]),
        centre[slot_cam], proj[slot_cam], focal[slot_cam], p == 1 and len(distinct) == v,
    )  # fmt: skip
    for arr in layout[2:]:
        if isinstance(arr, np.ndarray):
            arr.setflags(write=False)
    return layout


def _layout(persons: Sequence[PersonViews]) -> _Layout:
    """Cached ``_Layout`` for these persons' camera lists (keyed by camera identity)."""
    key = tuple(tuple(map(id, x.cameras)) for x in persons)
    hit = _LAYOUTS.get(key)
    if hit is None:
        hit = _build_layout(tuple(tuple(x.cameras) for x in persons))
        if len(_LAYOUTS) >= _LAYOUT_CACHE_SIZE:
            _LAYOUTS.pop(next(iter(_LAYOUTS)))
        _LAYOUTS[key] = hit
    return hit


def views_to_arrays(persons: Sequence[PersonViews], prep: Preprocessing | None = None) -> RayArrays:
    """Undistort every person's keypoints and form world rays, padded to the max view count.

    All keypoints are undistorted in one ``prep.normalize`` call (``preprocessing.select()``
    by default; ``projection.pixels_to_normalized_many``'s values) over the
    distinct ``Camera`` objects (a camera seen by several persons is one camera
    there); per-camera constants (pose, ``[R | t]``, focal length, distortion) are
    cached across calls while the same camera objects come back. Padding views have
    centre 0, ``[I | 0]``, focal length 1 and no rays.
    """
    normalize = (prep or select()).normalize
    lay = _layout(persons)
    p, v = lay.focal_px.shape
    j = NUM_JOINTS
    if lay.direct:  # one person: its views are the cameras, in order
        person = persons[0]
        px = np.asarray(person.pixels, dtype=np.float64).reshape(v, 1, j, 2)
        cf_all = np.asarray(person.confidence, dtype=np.float64).reshape(1, v, j)
        norm = normalize(lay.batch, px).reshape(1, v, j, 2)
    else:
        px_all = np.full((p, v, j, 2), np.nan)
        cf_all = np.zeros((p, v, j))
        for i, person in enumerate(persons):
            n = len(person.cameras)
            px_all[i, :n] = np.asarray(person.pixels, dtype=np.float64).reshape(n, j, 2)
            cf_all[i, :n] = np.asarray(person.confidence, dtype=np.float64).reshape(n, j)
        grouped = np.full((len(lay.batch.cameras), lay.per_camera, j, 2), np.nan)
        grouped[lay.camera_idx, lay.rank] = px_all[lay.person_idx, lay.view_idx]
        norm = np.full((p, v, j, 2), np.nan)
        norm[lay.person_idx, lay.view_idx] = normalize(lay.batch, grouped)[lay.camera_idx, lay.rank]
    d = np.matmul(norm, lay.rot_xy) + lay.rot_z  # (P, V, J, 3): R.T @ [x, y, 1] per ray
    with np.errstate(invalid="ignore"):
        dirs_raw = d / np.sqrt((d * d).sum(axis=-1, keepdims=True))
    mask = np.isfinite(norm[..., 0]) & np.isfinite(norm[..., 1]) & np.isfinite(cf_all) & (cf_all > 0)
    mask3 = mask[..., None]
    dirs = np.where(mask3, dirs_raw, 0.0)
    if not np.isfinite(dirs).all():  # only on overflow: keep nan_to_num's values
        dirs = np.where(mask3, np.nan_to_num(dirs_raw), 0.0)
    conf = np.where(mask, np.minimum(cf_all, 1.0), 0.0)  # (confidences under the mask are > 0)
    norm = np.where(mask3, norm, np.nan)
    return RayArrays(dirs, lay.centres.copy(), conf, mask, norm, lay.projections.copy(), lay.focal_px.copy())


#: ``Lifter`` network backends (``backend=``).
BACKENDS = ("auto", "onnxruntime", "torchscript")
#: ONNX Runtime and TorchScript must give the same outputs to this, network units (40 micrometres;
#: their float32 rounding differs by about 1e-7).
BACKEND_TOLERANCE = 1e-5

#: ONNX graphs converted at load in this process, by the SHA-256 of their TorchScript file.
_CONVERTED: dict[str, bytes] = {}


def _onnx_network(path: Path, module: torch.jit.ScriptModule, meta: dict[str, Any], threads: int) -> tuple[Any, str]:
    """(``OnnxNetwork``, where its graph came from) for a model file, or (None, why not).

    The graph is the ``.onnx`` file beside ``path`` where it was made from this very file
    (``onnx_network.SOURCE_KEY``); else it is converted from the TorchScript file's weights
    (once per file content and process) and checked against the TorchScript module on probe inputs.
    """
    missing = onnx_network.onnx_runtime_missing()
    if missing is not None:
        return None, missing
    sha = onnx_network.file_sha256(path)
    beside = path.with_suffix(".onnx")
    if beside.is_file():
        try:
            net = onnx_network.OnnxNetwork(beside.read_bytes(), threads)
        except Exception as exc:  # (ORT raises several types for an unreadable graph)
            log.warning("%s is not a readable ONNX graph (%s); converting the model at load", beside, _first_line(exc))
        else:
            if net.source_sha256 == sha:
                return net, str(beside)
            log.warning("%s was not exported from %s (re-export both with `rumpl export`); converting at load",
                        beside, path.name)
    graph = _CONVERTED.get(sha)
    if graph is None:
        missing = onnx_network.onnx_export_missing()
        if missing is not None:
            return None, f"no {beside.name} made from this model file, and {missing}"
        try:
            graph = onnx_network.graph_from_torchscript(module, meta, sha)
        except Exception as exc:  # (the exporter raises many types; TorchScript still works)
            return None, f"conversion failed ({type(exc).__name__}: {_first_line(exc)})"
    net = onnx_network.OnnxNetwork(graph, threads)
    if not _agrees(net, module):
        return None, f"the converted graph does not reproduce {path.name} to {BACKEND_TOLERANCE} network units"
    if len(_CONVERTED) >= 8:
        _CONVERTED.pop(next(iter(_CONVERTED)))
    _CONVERTED[sha] = graph
    return net, "converted at load"


def _agrees(net: Any, module: torch.jit.ScriptModule) -> bool:
    """``net`` (numpy in and out) gives ``module``'s outputs to ``BACKEND_TOLERANCE`` on probe inputs."""
    probe = onnx_network.example_inputs(persons=3, views=3, seed=1)
    with torch.inference_mode():
        want = module(*probe).numpy()
    return onnx_network.output_difference(net(*(t.numpy() for t in probe)), want) <= BACKEND_TOLERANCE


def _first_line(exc: Exception) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


class Lifter:
    """Load a RUMPL model file and lift batches of persons on the CPU.

    Args:
        model_path: the TorchScript ``.ts`` file (default: the shipped model). Its ONNX
            graph ``.onnx`` beside it is used where it was exported from this file.
        threads: intra-op threads of ONNX Runtime and torch (``torch.set_num_threads``);
            0 keeps the libraries' defaults.
        backend: what runs the network: ``"onnxruntime"``, ``"torchscript"`` (the
            model file as is), or ``"auto"``: ONNX Runtime where it can run this model
            (installed, and a graph beside the file or convertible at load), else
            TorchScript, with the reason logged. Naming one that cannot run is an error.
        preprocessing: how undistortion, triangulation and the ray features run
            (``preprocessing.select``): ``"auto"`` (the C kernels where built, else numpy),
            ``"native"`` or ``"numpy"``.

    Attributes:
        backend: what runs the network: ``"onnxruntime"`` or ``"torchscript"``.
        prep: the preprocessing in use (``prep.name``: ``"native"`` or ``"numpy"``).
        graph_source: where the ONNX graph came from (its file, or "converted at load"; "" on TorchScript).

    Raises:
        ModelFileError: missing or unreadable file, or not a RUMPL export.
        ModelError: ``backend="onnxruntime"`` where that cannot run this model.
        ValueError: unknown ``backend`` or ``preprocessing``.
    """

    def __init__(
        self,
        model_path: str | Path | None = None,
        *,
        threads: int = 1,
        backend: str = "auto",
        preprocessing: str = "auto",
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.prep = select(preprocessing)
        if model_path is None:
            from rumpl_ros.resources import default_model_path  # deferred: only for the default

            model_path = default_model_path()
        path = Path(model_path)
        module, meta = load_model_file(path)
        if threads > 0:
            torch.set_num_threads(threads)
        self.path = path
        self.meta = meta
        self._has_uncertainty = int((meta.get("model_config") or {}).get("uncertainty_width", 0)) > 0
        self._net: Any = None  # the ONNX Runtime network, where it is used
        self._module: torch.jit.ScriptModule | None = None  # the TorchScript network, where that is used
        self.backend = "torchscript"
        self.graph_source = ""
        if backend != "torchscript":
            self._net, why = _onnx_network(path, module, meta, threads)
            if self._net is None and backend == "onnxruntime":
                raise ModelError(f"{path}: cannot run the network on ONNX Runtime: {why}")
            if self._net is None:
                log.info("lifter network on TorchScript (ONNX Runtime: %s)", why)
            else:
                self.backend, self.graph_source = "onnxruntime", why
        if self._net is None:
            with warnings.catch_warnings():  # freeze/optimize_for_inference are deprecated but still fastest
                warnings.simplefilter("ignore", DeprecationWarning)
                self._module = torch.jit.optimize_for_inference(torch.jit.freeze(module))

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
            arrays = RayArrays(
                dirs,
                centres,
                np.full((1, v, NUM_JOINTS), 0.9),
                np.ones((1, v, NUM_JOINTS), bool),
                norm,
                proj,
                np.full((1, v), 1000.0),
            )
            self.lift_inputs(self.prep.build_inputs(*arrays))

    @property
    def has_uncertainty(self) -> bool:
        """Whether the model predicts each joint's covariance (``LiftResult.covariance_world_m2``)."""
        return self._has_uncertainty

    def lift_inputs(self, inp: LifterInputs) -> np.ndarray:
        """Network forward on prepared inputs: (B, J, 3) world metres (NaN where unobserved)."""
        return self.network_outputs(inp)[0]

    def network_outputs(self, inp: LifterInputs) -> tuple[np.ndarray, np.ndarray | None]:
        """Network forward on prepared inputs: joints (B, J, 3) world metres and their
        covariance (B, J, 3, 3) square metres in the input axes (None without an uncertainty
        head); NaN where unobserved."""
        if inp.ray_features.shape[0] == 0:
            empty = np.zeros((0, NUM_JOINTS, 3))
            return empty, (np.zeros((0, NUM_JOINTS, 3, 3)) if self.has_uncertainty else None)
        if self._net is not None:
            out = self._net(inp.ray_features, inp.confidence, inp.token_mask, inp.init_joints, inp.init_state)
        else:
            with torch.inference_mode():
                out = self._module(
                    torch.from_numpy(inp.ray_features),
                    torch.from_numpy(inp.confidence),
                    torch.from_numpy(inp.token_mask),
                    torch.from_numpy(inp.init_joints),
                    torch.from_numpy(inp.init_state),
                ).numpy()
        world = out[..., :3].astype(np.float64) * POSITION_SCALE_M + inp.centre_world[:, None, :]
        seen = inp.observed[..., None]
        cov = None
        if out.shape[-1] >= 9:
            cov = np.where(seen[..., None], covariance_matrices(out[..., 3:9]), np.nan)
        return np.where(seen, world, np.nan), cov

    def lift_arrays(self, arrays: RayArrays, world_to_lifter: np.ndarray | None = None) -> LiftResult:
        """Lift padded ray arrays (see ``views_to_arrays``).

        Args:
            arrays: rays, centres and projections in the world frame.
            world_to_lifter: (3, 3) rotation ``Q`` into the lifter's gravity-aligned frame
                (``p_lifter = Q p_world``, ``geometry.world_up``); None: the world frame is z up.
                The arrays are turned into that frame before the preprocessing and the network,
                and the joints turned back, so the result is in the world frame either way.
        """
        p = arrays.ray_dirs.shape[0]
        if p == 0 or arrays.ray_dirs.shape[1] == 0:
            return _no_lift(p, self.has_uncertainty)
        if world_to_lifter is not None:
            arrays = _turned(arrays, np.asarray(world_to_lifter, dtype=np.float64))
        inp = self.prep.build_inputs(*arrays)
        joints, cov = self.network_outputs(inp)
        valid = inp.observed & np.all(np.isfinite(joints), axis=-1)
        if cov is not None:
            cov = np.where(valid[..., None, None], cov, np.nan)
        joints = np.where(valid[..., None], joints, np.nan)
        triangulated = inp.triangulated_world
        if world_to_lifter is not None:  # back to the world frame: p_world = Q^T p_lifter
            q = np.asarray(world_to_lifter, dtype=np.float64)
            joints, triangulated = joints @ q, triangulated @ q
            if cov is not None:  # Sigma_world = Q^T Sigma_lifter Q
                cov = q.T @ cov @ q
        nviews = arrays.joint_mask.sum(axis=1)
        conf = joint_confidence(arrays.confidence, arrays.joint_mask)
        conf = np.where(valid, conf, 0.0)
        return LiftResult(joints, conf, valid, triangulated, nviews, cov)

    def lift(self, persons: Sequence[PersonViews], world_to_lifter: np.ndarray | None = None) -> LiftResult:
        """Lift P persons, each with its own cameras, in one batched network call (P = 0: empty arrays).

        ``world_to_lifter``: as in ``lift_arrays``.
        """
        if not persons:
            return _no_lift(0, self.has_uncertainty)
        if any(len(x.cameras) == 0 for x in persons):
            raise ModelError("every person needs at least one view")
        return self.lift_arrays(views_to_arrays(persons, self.prep), world_to_lifter)


def _turned(arrays: RayArrays, q: np.ndarray) -> RayArrays:
    """``arrays`` expressed in the frame ``p' = q p``: directions and centres turned, projections ``[R q^T | t]``."""
    proj = arrays.projections.copy()
    proj[..., :3] = proj[..., :3] @ q.T
    return arrays._replace(ray_dirs=arrays.ray_dirs @ q.T, cam_centres=arrays.cam_centres @ q.T, projections=proj)


#: Positions of ``xx, yy, zz, xy, xz, yz`` that fill a row-major 3 x 3 symmetric matrix.
_UPPER_TO_MATRIX = np.array([0, 3, 4, 3, 1, 5, 4, 5, 2])


def covariance_matrices(upper_cm2: np.ndarray) -> np.ndarray:
    """(..., 3, 3) square metres from the network's (..., 6) ``xx, yy, zz, xy, xz, yz`` in cm^2."""
    u = np.asarray(upper_cm2, dtype=np.float64)[..., _UPPER_TO_MATRIX] * COVARIANCE_UNIT_M**2
    return u.reshape(*u.shape[:-1], 3, 3)


def _no_lift(p: int, uncertainty: bool = False) -> LiftResult:
    """``LiftResult`` of ``p`` persons with nothing lifted (NaN joints, all invalid)."""
    empty = np.zeros((p, NUM_JOINTS))
    nan3 = np.full((p, NUM_JOINTS, 3), np.nan)
    cov = np.full((p, NUM_JOINTS, 3, 3), np.nan) if uncertainty else None
    return LiftResult(nan3, empty, empty.astype(bool), nan3.copy(), empty.astype(int), cov)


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
    two = (top[:, 0] + top[:, 1]) / 2 if c.shape[1] >= 2 else top[:, 0]  # (as ``mean``)
    return np.clip(np.where(n >= 2, two, 0.5 * top[:, 0]), 0.0, 1.0)
