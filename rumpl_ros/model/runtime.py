"""Runtime ``Lifter``: loads the TorchScript export and lifts persons seen by cameras.

The only inputs are calibrated cameras and 2D keypoints; preprocessing (undistort,
world rays, robust triangulation, recentring) is ``model.features``, exactly as
in training.
"""

from __future__ import annotations

import json
import logging
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple, Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rumpl_ros.geometry import Camera
from rumpl_ros.geometry.projection import CameraBatch, pixels_to_normalized_many
from rumpl_ros.skeleton import NUM_JOINTS

from .errors import ModelError, ModelFileError
from .config import FEATURE_VERSION, META_FILE
from .features import POSITION_SCALE_M, LifterInputs, build_inputs
from .network import (
    GEOMETRY_FEATURE_SCALE,
    GEOMETRY_RIDGE,
    rotate_z,
    to_yaw_frame,
    triangulation_geometry,
    yaw_frame,
)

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


def views_to_arrays(persons: Sequence[PersonViews]) -> RayArrays:
    """Undistort every person's keypoints and form world rays, padded to the max view count.

    All keypoints are undistorted in one ``pixels_to_normalized_many`` call over the
    distinct ``Camera`` objects (a camera seen by several persons is one camera
    there); per-camera constants (pose, ``[R | t]``, focal length, distortion) are
    cached across calls while the same camera objects come back. Padding views have
    centre 0, ``[I | 0]``, focal length 1 and no rays.
    """
    lay = _layout(persons)
    p, v = lay.focal_px.shape
    j = NUM_JOINTS
    if lay.direct:  # one person: its views are the cameras, in order
        person = persons[0]
        px = np.asarray(person.pixels, dtype=np.float64).reshape(v, 1, j, 2)
        cf_all = np.asarray(person.confidence, dtype=np.float64).reshape(1, v, j)
        norm = pixels_to_normalized_many(lay.batch, px).reshape(1, v, j, 2)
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
        norm[lay.person_idx, lay.view_idx] = pixels_to_normalized_many(lay.batch, grouped)[lay.camera_idx, lay.rank]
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


class _FastBlock(nn.Module):
    """One pre-norm transformer block of ``network.Block`` for inference, from its trained weights.

    Same arithmetic as ``network.Block`` (weights stored transposed for ``addmm``);
    ``first_row`` computes only the output of token 0 (the VFT fusion token), which is
    all the network reads from its last VFT block.
    """

    def __init__(self, weights: dict[str, Tensor], prefix: str, heads: int, eps: float) -> None:
        super().__init__()

        def get(name: str) -> Tensor:
            return weights[f"{prefix}.{name}"].detach().clone().contiguous()

        self.n1_w, self.n1_b = get("norm1.weight"), get("norm1.bias")
        self.n2_w, self.n2_b = get("norm2.weight"), get("norm2.bias")
        self.qkv_t, self.qkv_b = get("attn.qkv.weight").t().contiguous(), get("attn.qkv.bias")
        self.proj_t, self.proj_b = get("attn.proj.weight").t().contiguous(), get("attn.proj.bias")
        self.fc1_t, self.fc1_b = get("mlp.fc1.weight").t().contiguous(), get("mlp.fc1.bias")
        self.fc2_t, self.fc2_b = get("mlp.fc2.weight").t().contiguous(), get("mlp.fc2.bias")
        self.dim = int(self.n1_w.shape[0])
        self.heads = heads
        self.head_dim = self.dim // heads
        self.eps = eps
        self.scale = 1.0 / math.sqrt(self.head_dim)
        # For ``flat``: the query columns pre-multiplied by the attention scale.
        col_scale = torch.ones(3 * self.dim)
        col_scale[: self.dim] = self.scale
        self.qkv_scaled_t = (self.qkv_t * col_scale).contiguous()
        self.qkv_scaled_b = self.qkv_b * col_scale

    def _linear(self, x: Tensor, w_t: Tensor, b: Tensor) -> Tensor:
        shape = x.shape[:-1] + (w_t.shape[1],)  # noqa: RUF005 (TorchScript has no tuple unpacking)
        return torch.addmm(b, x.reshape(-1, x.shape[-1]), w_t).reshape(shape)

    def _mlp(self, x: Tensor) -> Tensor:
        h = F.layer_norm(x, (self.dim,), self.n2_w, self.n2_b, self.eps)
        return x + self._linear(F.gelu(self._linear(h, self.fc1_t, self.fc1_b)), self.fc2_t, self.fc2_b)

    def _qkv(self, x: Tensor) -> Tensor:
        n, s = x.shape[0], x.shape[1]
        h = F.layer_norm(x, (self.dim,), self.n1_w, self.n1_b, self.eps)
        return self._linear(h, self.qkv_t, self.qkv_b).reshape(n, s, 3, self.heads, self.head_dim)

    def forward(self, x: Tensor, mask_add: Optional[Tensor]) -> Tensor:  # noqa: UP045 (TorchScript)
        """x (N, S, D); mask_add (N, S) 0 / -inf key mask or None (all attend) -> (N, S, D)."""
        n, s = x.shape[0], x.shape[1]
        qkv = self._qkv(x).permute(2, 0, 3, 1, 4)
        att = torch.matmul(qkv[0], qkv[1].transpose(-1, -2)) * self.scale
        if mask_add is not None:
            att = att + mask_add[:, None, None, :]
        out = torch.matmul(torch.softmax(att, dim=-1), qkv[2]).transpose(1, 2).reshape(n, s, self.dim)
        return self._mlp(x + self._linear(out, self.proj_t, self.proj_b))

    def flat(self, x: Tensor, n: int, s: int) -> Tensor:
        """``forward`` without a mask on flattened tokens: x (N * S, D) -> (N * S, D).

        The attention scale is folded into the query weights (float32 rounding apart, the same).
        """
        h = F.layer_norm(x, (self.dim,), self.n1_w, self.n1_b, self.eps)
        qkv = torch.addmm(self.qkv_scaled_b, h, self.qkv_scaled_t).reshape(n, s, 3, self.heads, self.head_dim)
        qkv = qkv.permute(2, 0, 3, 1, 4)
        att = torch.softmax(torch.matmul(qkv[0], qkv[1].transpose(-1, -2)), dim=-1)
        out = torch.matmul(att, qkv[2]).transpose(1, 2).reshape(n * s, self.dim)
        x = x + torch.addmm(self.proj_b, out, self.proj_t)
        h = F.layer_norm(x, (self.dim,), self.n2_w, self.n2_b, self.eps)
        return x + torch.addmm(self.fc2_b, F.gelu(torch.addmm(self.fc1_b, h, self.fc1_t)), self.fc2_t)

    def finish_row(self, x0: Tensor, attended: Tensor) -> Tensor:
        """Rest of the block for one token: x0 (N, D) input, attended (N, D) attention output before ``proj``."""
        return self._mlp(x0 + self._linear(attended, self.proj_t, self.proj_b))

    def first_row(self, x: Tensor, mask_add: Tensor) -> Tensor:
        """Like ``forward`` but only token 0's output: x (N, S, D), mask_add (N, S) -> (N, D)."""
        n = x.shape[0]
        qkv = self._qkv(x)
        att = (qkv[:, 0:1, 0] * qkv[:, :, 1]).sum(-1) * self.scale + mask_add[:, :, None]  # (N, S, H)
        out = (torch.softmax(att, dim=1)[..., None] * qkv[:, :, 2]).sum(1).reshape(n, self.dim)
        return self._mlp(x[:, 0] + self._linear(out, self.proj_t, self.proj_b))


class _FusionBlock(nn.Module):
    """The network's only VFT block, reduced to its fusion-token output.

    With one VFT block the fusion token entering it is the constant learned token,
    so its query, key and value are constants, and the attention score of a view
    token is linear in that token's LayerNorm: ``LN(x) . a_h + c_h`` per head ``h``.
    The fusion output needs no keys and no per-token values either: per head, the
    attention-weighted sum of the view tokens' LayerNorms goes through that head's
    value projection once; the value bias and the fusion token's own value enter
    through the fusion token's attention weight ``a_0`` (the view weights sum to
    ``1 - a_0``), the value bias through the output projection into a constant.
    Same function as ``_FastBlock.first_row`` (float32 rounding apart). Takes the
    view tokens in the export's (person, view, joint) order.
    """

    def __init__(self, block: _FastBlock, fusion: Tensor) -> None:
        super().__init__()
        d, h, dh = block.dim, block.heads, block.head_dim
        self.dim, self.heads, self.head_dim, self.eps = d, h, dh, block.eps
        self.n1_w, self.n1_b = block.n1_w, block.n1_b
        self.n2_w, self.n2_b = block.n2_w, block.n2_b
        self.proj_t = block.proj_t
        self.fc1_t, self.fc1_b = block.fc1_t, block.fc1_b
        self.fc2_t, self.fc2_b = block.fc2_t, block.fc2_b
        w_t, b = block.qkv_t.double(), block.qkv_b.double()  # (D, 3D), (3D,)
        f = F.layer_norm(fusion.reshape(1, d).double(), (d,), self.n1_w.double(), self.n1_b.double(), self.eps)
        q0, k0, v0 = (f @ w_t + b).reshape(3, h, dh)
        wk = w_t[:, d : 2 * d].reshape(d, h, dh)
        self.score_w = (torch.einsum("dhe,he->dh", wk, q0) * block.scale).float().contiguous()  # (D, H)
        self.score_b = (torch.einsum("he,he->h", b[d : 2 * d].reshape(h, dh), q0) * block.scale).float()
        self.self_score = ((q0 * k0).sum(-1) * block.scale).float().reshape(1, 1, 1, h)  # (1, 1, 1, H)
        self.value_t = w_t[:, 2 * d :].reshape(d, h, dh).permute(1, 0, 2).float().contiguous()  # (H, D, dh)
        bv = b[2 * d :]
        self.self_value = (v0 - bv.reshape(h, dh)).float().contiguous()  # (H, dh), weighted by a_0
        # Fusion token (residual) + output projection bias + value bias through the projection.
        self.row_b = (fusion.reshape(d).double() + block.proj_b.double() + bv @ block.proj_t.double()).float()

    def forward(self, views: Tensor, token_mask: Tensor) -> Tensor:
        """views (B * V * J, D) view tokens in (person, view, joint) order; token_mask (B, V, J) -> (B * J, D)."""
        b, v, j = token_mask.shape[0], token_mask.shape[1], token_mask.shape[2]
        d, h = self.dim, self.heads
        ln = F.layer_norm(views, (d,), self.n1_w, self.n1_b, self.eps)  # (B V J, D)
        scores = torch.addmm(self.score_b, ln, self.score_w).reshape(b, v, j, h)
        scores = scores.masked_fill(~token_mask.unsqueeze(-1), float("-inf"))
        att = torch.softmax(torch.cat([self.self_score.expand(b, 1, j, h), scores], 1), dim=1)  # (B, 1+V, J, H)
        w_views = att[:, 1:].permute(0, 2, 3, 1).reshape(b * j, h, v)
        weighted = torch.bmm(w_views, ln.reshape(b, v, j, d).transpose(1, 2).reshape(b * j, v, d))  # (BJ, H, D)
        values = torch.bmm(weighted.transpose(0, 1), self.value_t).transpose(0, 1)  # (BJ, H, dh)
        out = torch.addcmul(values, att[:, 0].reshape(b * j, h, 1), self.self_value)
        x = torch.addmm(self.row_b, out.reshape(b * j, d), self.proj_t)  # fusion token after attention
        hid = F.layer_norm(x, (d,), self.n2_w, self.n2_b, self.eps)
        return torch.addmm(x, F.gelu(torch.addmm(self.fc1_b, hid, self.fc1_t)), self.fc2_t) + self.fc2_b


class _FastLifter(nn.Module):
    """``network.RumplLifter`` for inference, rebuilt from an export's weights and config.

    Same inputs, output and arithmetic as the exported module, minus work whose result
    is never read and with input-independent products folded at load: the last VFT
    block runs for the fusion token only (with one VFT block, see ``_FusionBlock``),
    masked view tokens are not zeroed (nothing attends to them), the ray and
    confidence embeddings are one matrix product, the joint embedding and the start
    embedding's bias are one constant, the PFT runs on flattened tokens without its
    all-true mask, and attention is plain matmul + softmax (no SDPA dispatch for 5- or
    17-token sequences). ``Lifter`` checks it against the export at load and falls
    back to the export on any mismatch.
    """

    def __init__(self, weights: dict[str, Tensor], config: dict[str, Any]) -> None:
        super().__init__()
        d, heads, eps = int(config["dim"]), int(config["heads"]), float(config["ln_eps"])
        vft_depth, pft_depth = int(config["vft_depth"]), int(config["pft_depth"])

        def get(name: str) -> Tensor:
            return weights[name].detach().clone().contiguous()

        ray_w = get("ray_embed.weight")  # (D/2, F)
        embed = torch.zeros(ray_w.shape[1] + 1, d)
        embed[:-1, : d // 2] = ray_w.t()
        embed[-1:, d // 2 :] = get("conf_embed.weight").t()
        self.embed_t = embed
        self.embed_b = torch.cat([get("ray_embed.bias"), get("conf_embed.bias")])
        self.fusion = get("fusion_token").reshape(1, 1, d)
        self.vft = nn.ModuleList([_FastBlock(weights, f"vft.{i}", heads, eps) for i in range(vft_depth - 1)])
        self.vft_last = _FastBlock(weights, f"vft.{vft_depth - 1}", heads, eps)
        self.single_vft = vft_depth == 1
        # Built for every depth (TorchScript compiles both branches of ``forward``); used only with one VFT block.
        self.fusion_block = _FusionBlock(self.vft_last, get("fusion_token"))
        self.pft = nn.ModuleList([_FastBlock(weights, f"pft.{i}", heads, eps) for i in range(pft_depth)])
        self.vft_norm_w, self.vft_norm_b = get("vft_norm.weight"), get("vft_norm.bias")
        self.pft_norm_w, self.pft_norm_b = get("pft_norm.weight"), get("pft_norm.bias")
        self.head_norm_w, self.head_norm_b = get("head_norm.weight"), get("head_norm.bias")
        init_t = get("init_embed.weight").t().contiguous()
        init_t[:3] *= float(config.get("init_input_scale", 1.0))  # the start's input scale, folded
        self.init_t = init_t
        self.joint_b = (get("joint_embed").reshape(-1, d) + get("init_embed.bias")).unsqueeze(0)  # (1, J, D)
        self.head_w, self.head_b = get("head_weight"), get("head_bias")
        # Optional parts (network.RumplLifter): a head of its own for triangulated joints and the
        # pose-prior refiner. TorchScript compiles both branches, so absent parts are empty tensors.
        self.split_head = bool(config.get("split_head", False))
        empty = torch.zeros(0)
        self.head_tri_w = get("head_tri_weight") if self.split_head else empty
        self.head_tri_b = get("head_tri_bias") if self.split_head else empty
        self.use_prior = int(config.get("prior_width", 0)) > 0
        names = ("fc1.weight", "fc1.bias", "fc2.weight", "fc2.bias", "out.weight", "out.bias")
        prior = [get(f"prior.{n}") if self.use_prior else empty for n in names]
        self.prior_w1, self.prior_b1, self.prior_w2, self.prior_b2, self.prior_w3, self.prior_b3 = (
            w.t().contiguous() if w.dim() == 2 else w for w in prior
        )
        # With ``prior_geometry`` the refiner also reads each triangulated joint's
        # ``network.triangulation_geometry`` (7 values, times ``GEOMETRY_FEATURE_SCALE``).
        self.prior_geometry = self.use_prior and bool(config.get("prior_geometry", False))
        self.geometry_scale = GEOMETRY_FEATURE_SCALE
        self.geometry_ridge = GEOMETRY_RIDGE
        # With ``prior_yaw`` it works in the person's horizontal frame (``network.yaw_frame``).
        self.prior_yaw = self.use_prior and bool(config.get("prior_yaw", False))
        self.scale_tri = float(config["correction_scale_tri"])
        self.prior_cap = float(config.get("prior_max_correction_m", 0.0)) / POSITION_SCALE_M  # network units
        self.dim = d
        self.eps = eps
        self.scale_other = float(config["correction_scale_other"])
        self.scale_step = float(config["correction_scale_tri"]) - self.scale_other

    def forward(
        self, ray_features: Tensor, confidence: Tensor, token_mask: Tensor, init_joints: Tensor, init_state: Tensor
    ) -> Tensor:
        """Inputs and output as ``network.RumplLifter.forward``."""
        b, v, j = ray_features.shape[0], ray_features.shape[1], ray_features.shape[2]
        d = self.dim
        # View tokens. The export zeroes masked tokens; they are never attended to (keys masked,
        # their own rows unused), so that product is left out here.
        x = torch.cat([ray_features, confidence.unsqueeze(-1)], -1)
        if self.single_vft:  # tokens in (person, view, joint) order, as given
            views = torch.addmm(self.embed_b, x.reshape(b * v * j, -1), self.embed_t)
            fused = self.fusion_block(views, token_mask)
        else:  # (person, joint) sequences of view tokens
            x = x.permute(0, 2, 1, 3).reshape(b * j * v, -1)
            views = torch.addmm(self.embed_b, x, self.embed_t).reshape(b * j, v, d)
            view_add = torch.zeros(b * j, v).masked_fill_(~token_mask.permute(0, 2, 1).reshape(b * j, v), float("-inf"))
            seq = torch.cat([self.fusion.expand(b * j, 1, d), views], 1)
            mask_add = torch.cat([torch.zeros(b * j, 1), view_add], 1)
            for blk in self.vft:
                seq = blk(seq, mask_add)
            fused = self.vft_last.first_row(seq, mask_add)
        fused = F.layer_norm(fused, (d,), self.vft_norm_w, self.vft_norm_b, self.eps)
        x = torch.addmm(fused, torch.cat([init_joints, init_state], -1).reshape(b * j, -1), self.init_t)
        x = (x.reshape(b, j, d) + self.joint_b).reshape(b * j, d)
        for blk in self.pft:
            x = blk.flat(x, b, j)
        x = F.layer_norm(x, (d,), self.pft_norm_w, self.pft_norm_b, self.eps)
        x = F.layer_norm(x, (d,), self.head_norm_w, self.head_norm_b, self.eps).reshape(b, j, d, 1)
        delta = (x * self.head_w).sum(2) + self.head_b  # (B, J, 3): each joint's own linear head
        tri = init_state[..., 0:1]
        if self.split_head:
            delta = torch.lerp(delta, (x * self.head_tri_w).sum(2) + self.head_tri_b, tri)
        scale = tri * self.scale_step + self.scale_other  # triangulated or not
        out = torch.addcmul(init_joints, delta, scale)
        if self.use_prior:  # network.PosePrior: whole-body MLP on the triangulated start
            present = token_mask.to(confidence.dtype)
            start, rays, frame = init_joints, ray_features, torch.zeros(0)
            if self.prior_yaw:  # in the person's frame; the correction is turned back below
                frame = yaw_frame(init_joints, init_state[..., 0])
                start, rays = to_yaw_frame(init_joints, ray_features, frame, self.prior_geometry)
            parts = [(start * tri).reshape(b, 3 * j), tri.reshape(b, j),
                     (confidence * present).sum(1), present.sum(1)]
            if self.prior_geometry:
                geo = triangulation_geometry(rays, confidence, token_mask, self.geometry_ridge)
                parts.append((geo * (tri * self.geometry_scale)).reshape(b, 7 * j))
            feats = torch.cat(parts, -1)
            hid = F.gelu(torch.addmm(self.prior_b1, feats, self.prior_w1))
            hid = F.gelu(torch.addmm(self.prior_b2, hid, self.prior_w2))
            corr = torch.addmm(self.prior_b3, hid, self.prior_w3).reshape(b, j, 3) * (tri * self.scale_tri)
            if self.prior_yaw:
                corr = rotate_z(corr, frame, inverse=True)
            if self.prior_cap > 0.0:
                length = torch.linalg.vector_norm(corr, dim=-1, keepdim=True)
                corr = corr * torch.clamp(self.prior_cap / length.clamp_min(1e-12), max=1.0)
            out = out + corr
        return out


def _probe_inputs(max_views: int, seed: int = 0) -> tuple[Tensor, ...]:
    """Random network inputs (3 persons, 1..max_views views, some tokens masked) to compare two modules."""
    g = torch.Generator().manual_seed(seed)
    b, j = 3, NUM_JOINTS
    v = max(1, max_views)
    feats = torch.randn(b, v, j, 14, generator=g)
    conf = torch.rand(b, v, j, generator=g)
    mask = torch.rand(b, v, j, generator=g) > 0.2
    mask[1, v // 2 :] = False  # a person with fewer views (padding)
    mask[2, :, 5] = False  # a joint no view sees
    init = torch.randn(b, j, 3, generator=g) * 0.1
    state = (torch.rand(b, j, 2, generator=g) > 0.5).float()
    return feats, conf, mask, init, state


def _fast_module(module: torch.jit.ScriptModule, meta: dict[str, Any]) -> _FastLifter | None:
    """The export rebuilt as an eager ``_FastLifter``, or None where it does not reproduce it.

    The rebuilt module must agree with the export to 1e-6 network units (4 micrometres)
    on random probe inputs (``_matches``); anything else (another architecture, missing
    weights) keeps the export.
    """
    config = meta.get("model_config")
    if not isinstance(config, dict) or int(config.get("ray_features", 14)) != 14:
        return None
    try:
        fast = _FastLifter(dict(module.state_dict()), config).eval()
        if not _matches(fast, module, atol=1e-6):
            log.warning("fast lifter network does not reproduce the export; using the export as is")
            return None
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        log.warning("fast lifter network unavailable (%s); using the export as is", str(exc).splitlines()[0])
        return None
    return fast


def _matches(candidate: Any, module: torch.jit.ScriptModule, atol: float) -> bool:
    """``candidate`` (a module, or an ``OnnxNetwork`` on numpy) gives the export's outputs to ``atol`` on probes."""
    with torch.inference_mode():
        for views in (1, 2, 5):
            probe = _probe_inputs(views, seed=views)
            want = module(*probe)
            if isinstance(candidate, nn.Module):
                got = candidate(*probe)
            else:
                got = torch.from_numpy(np.asarray(candidate(*(t.numpy() for t in probe))))
            if got.shape != want.shape or not torch.allclose(got, want, rtol=0.0, atol=atol):
                return False
    return True


def _script(fast: _FastLifter, module: torch.jit.ScriptModule) -> torch.jit.ScriptModule | None:
    """``fast`` scripted and frozen, or None where that does not reproduce the export to 1e-6."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        scripted = torch.jit.freeze(torch.jit.script(fast))
    if not _matches(scripted, module, atol=1e-6):
        log.warning("scripted fast lifter network does not reproduce the export; using the export as is")
        return None
    return scripted


#: ``Lifter`` network backends (``backend=``).
BACKENDS = ("auto", "native", "onnxruntime", "torchscript")
#: The native and ONNX Runtime networks must give the export's outputs to this, network units
#: (40 micrometres; their float32 rounding differs from TorchScript's by about 3e-7).
BACKEND_TOLERANCE = 1e-5
#: The native kernel with the refiner's P x P layer in binary16 (``half_refiner``) must give the export's
#: outputs to this, network units (100 micrometres). Its rounding grows with the refiner's correction: the
#: shipped model (corrections bounded at 2.0 m) differs from its float32 kernel by at most 52 micrometres on
#: 6,000 synthetic test persons (docs/model.md "Binary16 refiner weights").
HALF_REFINER_TOLERANCE = 2.5e-5


def _native_module(fast: _FastLifter, module: torch.jit.ScriptModule, half: bool = True) -> tuple[Any, str]:
    """(``NativeNetwork``, "") of the fast network (the C kernel ``native/lift_net.c``), or (None, why not).

    With ``half``, the kernel first runs the refiner's second layer from binary16 weights
    (``half_refiner``, faster); where that does not reproduce the export to ``HALF_REFINER_TOLERANCE`` (a
    refiner whose corrections are metres on the probes, so their rounding is large too), every weight stays
    float32 and must reproduce it to ``BACKEND_TOLERANCE``.
    """
    from rumpl_ros.native import network as native_network

    missing = native_network.network_missing()
    if missing is not None:
        return None, missing
    try:
        net = native_network.NativeNetwork(fast, half_refiner=half)
        if net.half_refiner:
            checked, why = _checked(net, module, HALF_REFINER_TOLERANCE)
            if checked is not None:
                return checked, ""
            log.info("native network: the refiner's binary16 weights do not reproduce the export (%s); "
                     "running it in float32", why)
            net = native_network.NativeNetwork(fast, half_refiner=False)
        return _checked(net, module)
    except (RuntimeError, ValueError) as exc:
        return None, str(exc)


def _checked(net: Any, module: torch.jit.ScriptModule, atol: float = BACKEND_TOLERANCE) -> tuple[Any, str]:
    """(``net``, "") where it gives the export's outputs to ``atol`` (network units), else (None, why not)."""
    if not _matches(net, module, atol=atol):
        return None, f"its outputs differ from the export by more than {atol} network units"
    return net, ""


#: ONNX graphs already converted in this process, by (model file, modification time, size).
_ONNX_GRAPHS: dict[tuple[str, int, int], bytes] = {}


def _onnx_module(
    fast: _FastLifter, module: torch.jit.ScriptModule, threads: int, key: tuple[str, int, int]
) -> tuple[Any, str]:
    """(``OnnxNetwork``, "") of the fast network, or (None, why not).

    The conversion (about a second) is done once per model file and process (``key``);
    the session is checked against the export every time.
    """
    from . import onnx_network

    missing = onnx_network.onnx_runtime_missing()
    if missing is not None:
        return None, missing
    try:
        graph = _ONNX_GRAPHS.get(key)
        if graph is None:
            graph = onnx_network.onnx_graph(fast)
            if len(_ONNX_GRAPHS) >= 8:
                _ONNX_GRAPHS.pop(next(iter(_ONNX_GRAPHS)))
            _ONNX_GRAPHS[key] = graph
        net = onnx_network.OnnxNetwork(graph, threads)
    except Exception as exc:  # (the exporter and ORT raise many types; the export still works)
        return None, f"conversion failed ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
    return _checked(net, module)


class Lifter:
    """Load a RUMPL TorchScript export and lift batches of persons on the CPU.

    Args:
        model_path: the ``.ts`` file (default: the shipped model).
        threads: torch intra-op threads (``torch.set_num_threads``; also ONNX Runtime's);
            0 keeps the libraries' defaults. The C kernel runs on the calling thread.
        fast: run the network through ``_FastLifter`` rebuilt from the export's weights
            (checked against the export at load; the export itself where it differs).
            False: the export as is, on TorchScript (``backend`` is then ignored).
        backend: what runs the fast network: ``"native"`` (the C kernel
            ``rumpl_ros/native/lift_net.c``, built at install), ``"onnxruntime"`` (converted
            at load, see ``model.onnx_network``), ``"torchscript"``, or ``"auto"``: the first
            of these three that is available and reproduces the export, the reasons for
            the others logged. Naming one that cannot be used is an error.
        native_half: on the native backend, run the refiner's P x P layer from binary16
            weights where that reproduces the export (faster; docs/model.md "Network
            backends"); False keeps every weight in float32.

    Attributes:
        fast_path: True when the rebuilt fast network is in use (on any backend).
        backend: what runs the network: ``"native"``, ``"onnxruntime"``, ``"torchscript-fast"``
            or ``"torchscript"`` (the export as is).

    Raises:
        ModelFileError: missing or unreadable file, or not a RUMPL export.
        ModelError: ``backend="native"`` or ``"onnxruntime"`` where that cannot run this model.
        ValueError: unknown ``backend``.
    """

    def __init__(
        self,
        model_path: str | Path | None = None,
        *,
        threads: int = 1,
        fast: bool = True,
        backend: str = "auto",
        native_half: bool = True,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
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
        module = module.eval()
        fast_module = _fast_module(module, meta) if fast else None
        self.fast_path = fast_module is not None
        self._net: Any = None  # the numpy network (C kernel or ONNX Runtime), where one is used
        self._module: torch.jit.ScriptModule | None = None  # the TorchScript network, where that is used
        self.backend = "torchscript"
        wanted = {"auto": ("native", "onnxruntime"), "native": ("native",), "onnxruntime": ("onnxruntime",)}
        labels = {"native": "C kernel", "onnxruntime": "ONNX Runtime"}
        reasons = []
        for name in wanted.get(backend, ()):
            if fast_module is None:
                reasons.append(f"{labels[name]}: the fast network is not available")
                break
            if name == "native":
                self._net, why = _native_module(fast_module, module, native_half)
            else:
                stat = path.stat()
                key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
                self._net, why = _onnx_module(fast_module, module, threads, key)
            if self._net is not None:
                self.backend = name
                break
            reasons.append(f"{labels[name]}: {why}")
        if self._net is None and backend in ("native", "onnxruntime"):
            raise ModelError(f"{path}: cannot run the network on {backend}: {'; '.join(reasons)}")
        if reasons:
            log.info("lifter network on %s (%s)", "ONNX Runtime" if self._net else "TorchScript", "; ".join(reasons))
        if self._net is None:
            self._module = _script(fast_module, module) if fast_module is not None else None
            if self._module is not None:
                self.backend = "torchscript-fast"
            else:
                self.fast_path = False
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
            self.lift_inputs(build_inputs(*arrays))

    def lift_inputs(self, inp: LifterInputs) -> np.ndarray:
        """Network forward on prepared inputs: (B, J, 3) world metres (NaN where unobserved)."""
        if inp.ray_features.shape[0] == 0:
            return np.zeros((0, NUM_JOINTS, 3))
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
        world = out.astype(np.float64) * POSITION_SCALE_M + inp.centre_world[:, None, :]
        return np.where(inp.observed[..., None], world, np.nan)

    def lift_arrays(self, arrays: RayArrays) -> LiftResult:
        """Lift padded ray arrays (see ``views_to_arrays``)."""
        p = arrays.ray_dirs.shape[0]
        if p == 0 or arrays.ray_dirs.shape[1] == 0:
            return _no_lift(p)
        inp = build_inputs(*arrays)
        joints = self.lift_inputs(inp)
        valid = inp.observed & np.all(np.isfinite(joints), axis=-1)
        joints = np.where(valid[..., None], joints, np.nan)
        nviews = arrays.joint_mask.sum(axis=1)
        conf = joint_confidence(arrays.confidence, arrays.joint_mask)
        conf = np.where(valid, conf, 0.0)
        return LiftResult(joints, conf, valid, inp.triangulated_world, nviews)

    def lift(self, persons: Sequence[PersonViews]) -> LiftResult:
        """Lift P persons, each with its own cameras, in one batched network call (P = 0: empty arrays)."""
        if not persons:
            return _no_lift(0)
        if any(len(x.cameras) == 0 for x in persons):
            raise ModelError("every person needs at least one view")
        return self.lift_arrays(views_to_arrays(persons))


def _no_lift(p: int) -> LiftResult:
    """``LiftResult`` of ``p`` persons with nothing lifted (NaN joints, all invalid)."""
    empty = np.zeros((p, NUM_JOINTS))
    nan3 = np.full((p, NUM_JOINTS, 3), np.nan)
    return LiftResult(nan3, empty, empty.astype(bool), nan3.copy(), empty.astype(int))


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
