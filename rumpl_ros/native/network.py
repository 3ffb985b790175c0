"""ctypes wrapper of the C kernel ``lift_net.c``: the lifter network in one call.

The kernel runs ``model.runtime._FastLifter`` (one VFT block, any PFT depth, optional
split head and pose-prior refiner, with or without its geometry inputs and yaw frame) in float32 with
its weights, person by person, with no per-operation overhead. It is built by
``setup.py`` as the optional extension ``rumpl_ros.native._lift_net`` (loaded with
``ctypes``; nothing of it is imported as a Python module). ``model.runtime.Lifter`` uses
it only where it reproduces the TorchScript export on probe inputs
(``backend="native"``; ``"auto"`` prefers it).

Inputs and output are those of ``network.RumplLifter.forward`` as numpy arrays (network
units: recentred world frame divided by ``features.POSITION_SCALE_M``).
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from ._loader import address, open_kernel

__all__ = ["ABI", "EXTENSION", "ISA_NAMES", "NativeNetwork", "network_missing", "use_isa"]

#: Module name of the built kernel.
EXTENSION = "rumpl_ros.native._lift_net"
#: Signature version the wrapper expects (``RUMPL_LIFT_NET_ABI`` in ``lift_net.c``).
ABI = 5

_SIZES = ("dim", "heads", "joints", "feats", "hidden", "pft_depth", "split_head", "prior_width", "prior_geometry",
          "prior_half", "prior_yaw")  # fmt: skip
_SCALARS = ("eps", "scale_tri", "scale_other", "prior_cap", "geometry_scale", "geometry_ridge")
_POINTERS = (
    "embed_t", "embed_b",
    "f_n1_w", "f_n1_b", "f_score_w", "f_score_b", "f_self_score", "f_value_t", "f_self_value", "f_row_b",
    "f_proj_t", "f_n2_w", "f_n2_b", "f_fc1_t", "f_fc1_b", "f_fc2_t", "f_fc2_b",
    "vft_norm_w", "vft_norm_b", "init_t", "joint_b", "pft",
    "pft_norm_w", "pft_norm_b", "head_norm_w", "head_norm_b",
    "head_w", "head_b", "head_tri_w", "head_tri_b",
    "prior_w1", "prior_b1", "prior_w2", "prior_b2", "prior_w3", "prior_b3",
)  # fmt: skip
#: Per PFT block, in ``lift_net.c``'s ``B_*`` order: ``_FastBlock`` attribute names.
_BLOCK = ("n1_w", "n1_b", "qkv_scaled_t", "qkv_scaled_b", "proj_t", "proj_b", "n2_w", "n2_b",
          "fc1_t", "fc1_b", "fc2_t", "fc2_b")  # fmt: skip


class _Weights(ctypes.Structure):
    _fields_ = (
        [(n, ctypes.c_int64) for n in _SIZES]
        + [(n, ctypes.c_double) for n in _SCALARS]
        + [(n, ctypes.c_void_p) for n in _POINTERS]
    )


def _load() -> tuple[Any, str]:
    """The loaded kernel (its forward's signature set), or None and why not."""
    lib, why = open_kernel(EXTENSION, "rumpl_lift_net_abi", ABI)
    if lib is None:
        return None, why
    try:
        fn = lib.rumpl_lift_net_forward
    except AttributeError as exc:
        return None, f"cannot load the C network kernel: {exc}"
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64] + [ctypes.c_void_p] * 6
    lib.rumpl_lift_net_use_isa.restype = ctypes.c_int64
    lib.rumpl_lift_net_use_isa.argtypes = [ctypes.c_int64]
    return lib, ""


_LIB, _WHY = _load()


def network_missing() -> str | None:
    """Why the C network kernel cannot be used here, or None if it can."""
    return _WHY if _LIB is None else None


#: The kernel's compiled instruction-set levels (``rumpl_lift_net_use_isa``).
ISA_NAMES = {0: "baseline", 1: "AVX2 + FMA + F16C", 2: "AVX-512"}


def use_isa(level: int | None = None) -> int:
    """Run the kernel's forward compiled for ``level`` (``ISA_NAMES``; None: the best this CPU has).

    A level above what the CPU has gives the best it has. Every level computes the same
    function; this is for tests and benchmarks. Returns the level now in use.

    Raises:
        RuntimeError: the kernel is not available.
    """
    if _LIB is None:
        raise RuntimeError(_WHY)
    return int(_LIB.rumpl_lift_net_use_isa(-1 if level is None else int(level)))


#: Column panel width of ``gemm`` in ``lift_net.c`` (``NB``).
PANEL = 64


def _f32(t: Any) -> np.ndarray:
    """A tensor's values as a C-contiguous float32 numpy array (a copy: the kernel's own)."""
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32).copy()


def pack_panels(w: np.ndarray, dtype: type = np.float32) -> np.ndarray:
    """(K, N) matrix in ``gemm``'s layout: column panels of ``PANEL`` (the last one narrower), each K rows.

    ``dtype`` float16 gives ``gemm_half``'s binary16 panels (rounded to nearest).
    """
    w = np.asarray(w, dtype=np.float32)
    if w.ndim != 2:
        raise ValueError(f"expected a (K, N) matrix, got shape {w.shape}")
    panels = np.concatenate([w[:, n0 : n0 + PANEL].ravel() for n0 in range(0, w.shape[1], PANEL)])
    return np.ascontiguousarray(panels.astype(dtype))


class NativeNetwork:
    """The C kernel with the weights of a ``runtime._FastLifter`` (eager).

    ``half_refiner`` stores the pose-prior refiner's second layer (its ``P x P`` matrix, most
    of the bytes one call reads: 4 MB of 6.5 MB for the shipped model) in IEEE binary16 and
    converts it as it is read: about 0.1 ms less per call at batch 1, where the kernel waits on
    memory. Rounding those weights moves the outputs by at most a few micrometres (measured:
    docs/model.md "Network backends"); ``False`` keeps every weight in float32.

    Raises:
        RuntimeError: the kernel is not available (``network_missing``).
        ValueError: a network the kernel does not run (more than one VFT block, other features).
    """

    def __init__(self, fast: Any, half_refiner: bool = True) -> None:
        lib = _LIB
        if lib is None:
            raise RuntimeError(_WHY)
        if not fast.single_vft:
            raise ValueError("the C network kernel runs networks with one VFT block only")
        self._fn = lib.rumpl_lift_net_forward
        keep: list[Any] = []  # every array the struct points into (alive as long as self)

        def ptr(t: Any, packed: bool = False, dtype: type = np.float32) -> int | None:
            if t is None or t.numel() == 0:
                return None
            arr = _f32(t)
            if packed:  # a (K, N) matrix, or (H, K, N): one per head
                arr = np.concatenate([pack_panels(m) for m in arr]) if arr.ndim == 3 else pack_panels(arr, dtype)
            keep.append(arr)
            return arr.ctypes.data

        fb = fast.fusion_block
        blocks = list(fast.pft)
        table = (ctypes.c_void_p * (len(blocks) * len(_BLOCK)))(
            *[ptr(getattr(blk, name), name.endswith("_t")) for blk in blocks for name in _BLOCK]
        )
        keep.append(table)
        d = int(fast.dim)
        half = bool(half_refiner and fast.use_prior)
        w = _Weights(
            dim=d, heads=int(fb.heads), joints=int(fast.joint_b.shape[1]), feats=int(fast.embed_t.shape[0]) - 1,
            hidden=int(fb.fc1_t.shape[1]), pft_depth=len(blocks), split_head=int(fast.split_head),
            prior_width=int(fast.prior_w1.shape[1]) if fast.use_prior else 0,
            prior_geometry=int(fast.prior_geometry), prior_half=int(half), prior_yaw=int(fast.prior_yaw),
            eps=float(fast.eps), scale_tri=float(fast.scale_tri), scale_other=float(fast.scale_other),
            prior_cap=float(fast.prior_cap),
            geometry_scale=float(fast.geometry_scale), geometry_ridge=float(fast.geometry_ridge),
            embed_t=ptr(fast.embed_t, True), embed_b=ptr(fast.embed_b),
            f_n1_w=ptr(fb.n1_w), f_n1_b=ptr(fb.n1_b), f_score_w=ptr(fb.score_w.t()), f_score_b=ptr(fb.score_b),
            f_self_score=ptr(fb.self_score), f_value_t=ptr(fb.value_t, True), f_self_value=ptr(fb.self_value),
            f_row_b=ptr(fb.row_b), f_proj_t=ptr(fb.proj_t, True), f_n2_w=ptr(fb.n2_w), f_n2_b=ptr(fb.n2_b),
            f_fc1_t=ptr(fb.fc1_t, True), f_fc1_b=ptr(fb.fc1_b), f_fc2_t=ptr(fb.fc2_t, True), f_fc2_b=ptr(fb.fc2_b),
            vft_norm_w=ptr(fast.vft_norm_w), vft_norm_b=ptr(fast.vft_norm_b),
            init_t=ptr(fast.init_t, True), joint_b=ptr(fast.joint_b), pft=ctypes.cast(table, ctypes.c_void_p),
            pft_norm_w=ptr(fast.pft_norm_w), pft_norm_b=ptr(fast.pft_norm_b),
            head_norm_w=ptr(fast.head_norm_w), head_norm_b=ptr(fast.head_norm_b),
            head_w=ptr(fast.head_w), head_b=ptr(fast.head_b),
            head_tri_w=ptr(fast.head_tri_w) if fast.split_head else None,
            head_tri_b=ptr(fast.head_tri_b) if fast.split_head else None,
            prior_w1=ptr(fast.prior_w1, True), prior_b1=ptr(fast.prior_b1),
            prior_w2=ptr(fast.prior_w2, True, np.float16 if half else np.float32),
            prior_b2=ptr(fast.prior_b2), prior_w3=ptr(fast.prior_w3, True), prior_b3=ptr(fast.prior_b3),
        )  # fmt: skip
        self._weights = w
        #: whether the refiner's second layer runs from binary16 weights
        self.half_refiner = half
        self._keep = keep
        self._ref = ctypes.byref(w)
        self.joints = int(w.joints)
        self.feats = int(w.feats)

    def __call__(
        self,
        ray_features: np.ndarray,
        confidence: np.ndarray,
        token_mask: np.ndarray,
        init_joints: np.ndarray,
        init_state: np.ndarray,
    ) -> np.ndarray:
        """(B, J, 3) float32 joints in network units (inputs as ``RumplLifter.forward``, numpy).

        Raises:
            ValueError: shapes that do not fit the network.
        """
        rf = np.ascontiguousarray(ray_features, dtype=np.float32)
        b, v = rf.shape[0], rf.shape[1]
        j, f = self.joints, self.feats
        if rf.shape != (b, v, j, f):
            raise ValueError(f"ray_features: expected (B, V, {j}, {f}), got {rf.shape}")
        cf = np.ascontiguousarray(confidence, dtype=np.float32)
        mk = np.ascontiguousarray(token_mask, dtype=np.bool_)
        ij = np.ascontiguousarray(init_joints, dtype=np.float32)
        st = np.ascontiguousarray(init_state, dtype=np.float32)
        if cf.shape != (b, v, j) or mk.shape != (b, v, j) or ij.shape != (b, j, 3) or st.shape != (b, j, 2):
            raise ValueError(
                f"inputs do not fit ray_features {rf.shape}: confidence {cf.shape}, token_mask {mk.shape}, "
                f"init_joints {ij.shape}, init_state {st.shape}"
            )
        out = np.empty((b, j, 3), dtype=np.float32)
        rc = self._fn(self._ref, b, v, address(rf), address(cf), address(mk), address(ij), address(st), address(out))
        if rc != 0:
            raise RuntimeError(f"C network kernel failed (code {rc}: {'out of memory' if rc == -3 else 'bad sizes'})")
        return out
