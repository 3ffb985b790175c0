"""The RUMPL lifter network (PyTorch, TorchScript-compatible).

Reads top to bottom as: ray/confidence embedding -> View Fusion Transformer (per
joint, a learned fusion token attends over that joint's view tokens) -> Pose
Fusion Transformer (17 joint tokens + anatomical embeddings) -> per-joint head ->
(optional) pose-prior refiner over the whole triangulated start (``PosePrior``).

Differences from the reference implementation (see docs/model.md):
  * padded views with attention masks: a missing (view, joint) token is masked,
    the fusion token always attends, so a batch mixes persons seen by any number
    of views;
  * inputs are recentred (the model never sees absolute world positions);
  * the head predicts a correction to a starting estimate (the robust
    triangulation where it exists), not absolute coordinates.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .config import LifterConfig
from .features import POSITION_SCALE_M

__all__ = ["Block", "PosePrior", "RumplLifter", "rotate_z", "to_yaw_frame", "upgrade_state_dict", "yaw_frame"]


class Attention(nn.Module):
    """Multi-head self-attention with a boolean key mask (True = attend)."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, dim * 3, bias=True)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor, key_mask: Tensor) -> Tensor:
        n, s, d = x.shape
        qkv = self.qkv(x).reshape(n, s, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        attn_mask = key_mask[:, None, None, :]
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2], attn_mask=attn_mask)
        return self.proj(out.transpose(1, 2).reshape(n, s, d))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class Block(nn.Module):
    """Pre-norm transformer block: attention residual, then MLP residual."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, eps: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x: Tensor, key_mask: Tensor) -> Tensor:
        x = x + self.attn(self.norm1(x), key_mask)
        x = x + self.mlp(self.norm2(x))
        return x


#: Scale of the refiner's geometry inputs (``PosePrior`` with ``geometry``), so they
#: are of the size of its position inputs.
GEOMETRY_FEATURE_SCALE = 0.03
#: Ridge added to the direction matrix before it is inverted (bounds the inverse at 100).
GEOMETRY_RIDGE = 0.01


def triangulation_geometry(ray_features: Tensor, confidence: Tensor, token_mask: Tensor, ridge: float = 0.01) -> Tensor:
    """(B, J, 7) per joint: the triangulation's uncertainty shape (6) and mean ray offset (1).

    With ``w`` the confidence of each present view and ``d`` its unit ray direction
    (``ray_features[..., 0:3]``), ``A = sum w (I - d d^T) / sum w``; the first six values
    are ``C = (A + ridge I)^-1`` (``ridge`` = ``GEOMETRY_RIDGE``) as ``C00, C11, C22, C01, C02, C12`` (the adjugate
    formula, so every backend computes the same thing), each ``sign(c) log1p(|c|)``: large
    along the direction the views leave uncertain (depth, for two close views). The last
    is the confidence-weighted mean of ``|ray_features[..., 9:12]|``, the compressed
    offset of the rays from the starting estimate (how far the views disagree).
    Recentred world axes; unitless.
    """
    w = confidence * token_mask.to(confidence.dtype)  # (B, V, J)
    wsum = w.sum(1)  # (B, J)
    norm = wsum.clamp_min(1e-6)
    dx, dy, dz = ray_features[..., 0], ray_features[..., 1], ray_features[..., 2]

    a = (wsum - (w * dx * dx).sum(1)) / norm + ridge
    d = (wsum - (w * dy * dy).sum(1)) / norm + ridge
    f = (wsum - (w * dz * dz).sum(1)) / norm + ridge
    b = -(w * dx * dy).sum(1) / norm
    c = -(w * dx * dz).sum(1) / norm
    e = -(w * dy * dz).sum(1) / norm
    c00 = d * f - e * e
    c11 = a * f - c * c
    c22 = a * d - b * b
    c01 = c * e - b * f
    c02 = b * e - c * d
    c12 = b * c - a * e
    det = a * c00 + b * c01 + c * c02
    inv = torch.stack([c00, c11, c22, c01, c02, c12], dim=-1) / det.unsqueeze(-1)
    inv = torch.sign(inv) * torch.log1p(torch.abs(inv))
    offset = (w * torch.linalg.vector_norm(ray_features[..., 9:12], dim=-1)).sum(1) / norm
    return torch.cat([inv, offset.unsqueeze(-1)], dim=-1)


#: Shortest horizontal across-body vector (network units, 2.5 mm) that sets the refiner's
#: yaw frame; a person whose hips and shoulders give less keeps the world axes.
YAW_MIN_ACROSS = 0.000625


def yaw_frame(init_joints: Tensor, triangulated: Tensor, min_across: float = YAW_MIN_ACROSS) -> Tensor:
    """(B, 2) ``(cos, sin)`` of the rotation about world z that turns a person's left to +y.

    The across-body vector is left minus right hip plus left minus right shoulder of
    the triangulated start (pairs where both are triangulated), horizontal part; the
    rotation takes its direction to +y, so the person faces +x (REP-103: x forward,
    y left). Persons without such a pair, or whose vector is shorter than
    ``min_across`` (network units), get ``(1, 0)`` (the world axes). No trigonometry: ``cos`` and
    ``sin`` are the vector's normalised components (every backend computes the same).

    Args:
        init_joints: (B, J, 3) recentred starting estimate, network units (COCO order).
        triangulated: (B, J) 1 where the joint has a triangulated start.
    """
    hips = (triangulated[:, 11] * triangulated[:, 12]).unsqueeze(-1) * (init_joints[:, 11, :2] - init_joints[:, 12, :2])
    arms = (triangulated[:, 5] * triangulated[:, 6]).unsqueeze(-1) * (init_joints[:, 5, :2] - init_joints[:, 6, :2])
    across = hips + arms
    length = torch.linalg.vector_norm(across, dim=-1)
    good = length > min_across
    safe = torch.where(good, length, torch.ones_like(length))
    cos = torch.where(good, across[:, 1] / safe, torch.ones_like(length))
    sin = torch.where(good, across[:, 0] / safe, torch.zeros_like(length))
    return torch.stack([cos, sin], dim=-1)


def rotate_z(points: Tensor, frame: Tensor, inverse: bool = False) -> Tensor:
    """``points`` (B, ..., 3) rotated about z by ``frame`` (B, 2) = ``(cos, sin)`` of ``yaw_frame``.

    ``x' = c x - s y``, ``y' = s x + c y`` (world to the person's frame); ``inverse``
    goes back. Works on positions and on directions.
    """
    shape = [frame.shape[0]] + [1] * (points.dim() - 2)
    c = frame[:, 0].reshape(shape)
    s = frame[:, 1].reshape(shape)
    if inverse:
        s = -s
    x, y = points[..., 0], points[..., 1]
    return torch.stack([c * x - s * y, s * x + c * y, points[..., 2]], dim=-1)


def to_yaw_frame(init_joints: Tensor, ray_features: Tensor, frame: Tensor, geometry: bool) -> tuple[Tensor, Tensor]:
    """What the refiner reads, turned into the person's frame (``rotate_z`` by ``frame``).

    The start (B, J, 3) and, where the refiner reads the geometry, the ray directions
    (``ray_features[..., 0:3]``; it reads the offsets 9-11 only by their length). Shared by
    ``PosePrior`` and the runtime's rebuilt network.
    """
    if geometry:
        ray_features = torch.cat([rotate_z(ray_features[..., 0:3], frame), ray_features[..., 3:]], dim=-1)
    return rotate_z(init_joints, frame), ray_features


class PosePrior(nn.Module):
    """Pose-prior refiner: an MLP over a person's whole triangulated start.

    Reads, per person, the recentred triangulated joints (zero where not triangulated),
    the triangulated flags, each joint's confidence sum over the views and its view count,
    with ``geometry`` also each triangulated joint's ``triangulation_geometry`` (times
    ``GEOMETRY_FEATURE_SCALE``, zero for the rest), and returns a correction (in units of
    ``correction_scale_tri``) for the triangulated joints (zero for the rest). The last
    layer starts at zero, so adding a refiner to a trained lifter leaves its outputs
    unchanged until the refiner is trained.

    With ``yaw`` it works in the person's own horizontal frame (``yaw_frame``): the start
    and the rays are turned about world z so that the person faces +x, the correction is
    turned back. The prior then need not learn every facing direction separately (world
    z, gravity, stays what it is).
    """

    __constants__: ClassVar[list[str]] = ["geometry", "geometry_scale", "geometry_ridge", "yaw"]

    def __init__(self, num_joints: int, width: int, geometry: bool = False, yaw: bool = False) -> None:
        super().__init__()
        self.geometry = bool(geometry)
        self.yaw = bool(yaw)
        self.geometry_scale = GEOMETRY_FEATURE_SCALE
        self.geometry_ridge = GEOMETRY_RIDGE
        self.fc1 = nn.Linear((13 if self.geometry else 6) * num_joints, width)
        self.fc2 = nn.Linear(width, width)
        self.out = nn.Linear(width, 3 * num_joints)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def features(
        self, ray_features: Tensor, confidence: Tensor, token_mask: Tensor, init_joints: Tensor, init_state: Tensor
    ) -> Tensor:
        """(B, 6 J) or (B, 13 J) refiner input from the network inputs (see ``RumplLifter.forward``).

        With ``yaw``, in the person's frame (``frame``): positions and ray directions turned.
        """
        return self._features(ray_features, confidence, token_mask, init_joints, init_state,
                              self.frame(init_joints, init_state))

    def _features(
        self,
        ray_features: Tensor,
        confidence: Tensor,
        token_mask: Tensor,
        init_joints: Tensor,
        init_state: Tensor,
        frame: Tensor,
    ) -> Tensor:
        b, j = init_joints.shape[0], init_joints.shape[1]
        tri = init_state[..., 0]
        if self.yaw:
            init_joints, ray_features = to_yaw_frame(init_joints, ray_features, frame, self.geometry)
        present = token_mask.to(confidence.dtype)
        parts = [
            (init_joints * tri.unsqueeze(-1)).reshape(b, 3 * j),
            tri,
            (confidence * present).sum(1),
            present.sum(1),
        ]
        if self.geometry:
            geo = triangulation_geometry(ray_features, confidence, token_mask, self.geometry_ridge)
            parts.append((geo * (tri * self.geometry_scale).unsqueeze(-1)).reshape(b, 7 * j))
        return torch.cat(parts, dim=-1)

    def frame(self, init_joints: Tensor, init_state: Tensor) -> Tensor:
        """(B, 2) the refiner's frame (``yaw_frame``; ``(1, 0)``, the world axes, without ``yaw``)."""
        if self.yaw:
            return yaw_frame(init_joints, init_state[..., 0])
        ones = torch.ones_like(init_joints[:, 0, 0])
        return torch.stack([ones, torch.zeros_like(ones)], dim=-1)

    def correct(self, feats: Tensor, triangulated: Tensor) -> Tensor:
        """(B, J, 3) correction in the refiner's frame, zero where ``triangulated`` (B, J) is 0."""
        b, j = triangulated.shape[0], triangulated.shape[1]
        out = self.out(F.gelu(self.fc2(F.gelu(self.fc1(feats))))).reshape(b, j, 3)
        return out * triangulated.unsqueeze(-1)

    def forward(
        self, ray_features: Tensor, confidence: Tensor, token_mask: Tensor, init_joints: Tensor, init_state: Tensor
    ) -> Tensor:
        """(B, J, 3) correction in the recentred world axes."""
        frame = self.frame(init_joints, init_state)
        corr = self.correct(self._features(ray_features, confidence, token_mask, init_joints, init_state, frame),
                            init_state[..., 0])
        if self.yaw:
            corr = rotate_z(corr, frame, inverse=True)
        return corr


class RumplLifter(nn.Module):
    """Multi-view ray lifter.

    Inputs (recentred world frame, see ``model.features``):
        ray_features: (B, V, J, F) float32 per-(view, joint) geometric features.
        confidence: (B, V, J) float32 detector confidence in [0, 1].
        token_mask: (B, V, J) bool, True where the (view, joint) observation exists.
        init_joints: (B, J, 3) float32 starting estimate, recentred metres.
        init_state: (B, J, 2) float32 flags [triangulated, single-ray guess].

    Output:
        (B, J, 3) float32 joints in network units (recentred, divided by
        ``features.POSITION_SCALE_M``): the starting estimate plus the head's
        correction times ``correction_scale_tri`` (triangulated joints) or
        ``correction_scale_other`` (the rest). With ``split_head`` the two kinds of joint
        have their own heads (``head_tri_*`` for triangulated starts). With ``prior_width``
        > 0 the pose-prior refiner's correction is added to the triangulated joints.
    """

    __constants__: ClassVar[list[str]] = ["split_head", "use_prior"]

    def __init__(self, cfg: LifterConfig) -> None:
        super().__init__()
        d = cfg.dim
        self.config = cfg
        self.num_joints = cfg.num_joints
        self.ray_embed = nn.Linear(cfg.ray_features, d // 2)
        self.conf_embed = nn.Linear(1, d // 2)
        self.fusion_token = nn.Parameter(torch.zeros(1, 1, d))
        self.vft = nn.ModuleList([Block(d, cfg.heads, cfg.mlp_ratio, cfg.ln_eps) for _ in range(cfg.vft_depth)])
        self.vft_norm = nn.LayerNorm(d, eps=cfg.ln_eps)
        self.joint_embed = nn.Parameter(torch.zeros(1, cfg.num_joints, d))
        self.init_embed = nn.Linear(5, d)
        self.pft = nn.ModuleList([Block(d, cfg.heads, cfg.mlp_ratio, cfg.ln_eps) for _ in range(cfg.pft_depth)])
        self.pft_norm = nn.LayerNorm(d, eps=cfg.ln_eps)
        self.head_norm = nn.LayerNorm(d, eps=cfg.ln_eps)
        self.head_weight = nn.Parameter(torch.zeros(cfg.num_joints, d, 3))
        self.head_bias = nn.Parameter(torch.zeros(cfg.num_joints, 3))
        self.split_head = bool(cfg.split_head)
        if self.split_head:
            self.head_tri_weight = nn.Parameter(torch.zeros(cfg.num_joints, d, 3))
            self.head_tri_bias = nn.Parameter(torch.zeros(cfg.num_joints, 3))
        self.use_prior = cfg.prior_width > 0
        self.prior_cap = float(cfg.prior_max_correction_m) / POSITION_SCALE_M  # network units
        if self.use_prior:
            self.prior = PosePrior(cfg.num_joints, cfg.prior_width, cfg.prior_geometry, cfg.prior_yaw)
        self.scale_tri = cfg.correction_scale_tri
        self.scale_other = cfg.correction_scale_other
        self.init_scale = float(cfg.init_input_scale)
        nn.init.trunc_normal_(self.fusion_token, std=0.02)
        nn.init.trunc_normal_(self.joint_embed, std=0.02)
        nn.init.trunc_normal_(self.head_weight, std=1e-4)
        if self.split_head:
            nn.init.trunc_normal_(self.head_tri_weight, std=1e-4)

    def forward(
        self,
        ray_features: Tensor,
        confidence: Tensor,
        token_mask: Tensor,
        init_joints: Tensor,
        init_state: Tensor,
    ) -> Tensor:
        b, v, j = ray_features.shape[0], ray_features.shape[1], ray_features.shape[2]
        tokens = torch.cat([self.ray_embed(ray_features), self.conf_embed(confidence.unsqueeze(-1))], dim=-1)
        tokens = tokens * token_mask.unsqueeze(-1).to(tokens.dtype)
        # View Fusion Transformer: one sequence per (person, joint) = [fusion, view_1..view_V].
        seq = tokens.permute(0, 2, 1, 3).reshape(b * j, v, -1)
        seq = torch.cat([self.fusion_token.expand(b * j, 1, -1), seq], dim=1)
        mask = token_mask.permute(0, 2, 1).reshape(b * j, v)
        mask = torch.cat([torch.ones(b * j, 1, dtype=torch.bool, device=mask.device), mask], dim=1)
        for blk in self.vft:
            seq = blk(seq, mask)
        fused = self.vft_norm(seq[:, 0]).reshape(b, j, -1)
        # Pose Fusion Transformer over the joints.
        start = torch.cat([init_joints * self.init_scale, init_state], dim=-1)
        x = fused + self.joint_embed + self.init_embed(start)
        joint_mask = torch.ones(b, j, dtype=torch.bool, device=x.device)
        for blk in self.pft:
            x = blk(x, joint_mask)
        x = self.head_norm(self.pft_norm(x))
        delta = torch.einsum("bjd,jdk->bjk", x, self.head_weight) + self.head_bias
        triangulated = init_state[..., 0:1]
        if self.split_head:
            delta_tri = torch.einsum("bjd,jdk->bjk", x, self.head_tri_weight) + self.head_tri_bias
            delta = triangulated * delta_tri + (1.0 - triangulated) * delta
        scale = triangulated * self.scale_tri + (1.0 - triangulated) * self.scale_other
        out = init_joints + delta * scale
        if self.use_prior:
            corr = self.prior(ray_features, confidence, token_mask, init_joints, init_state) * self.scale_tri
            if self.prior_cap > 0.0:
                length = torch.linalg.vector_norm(corr, dim=-1, keepdim=True)
                corr = corr * torch.clamp(self.prior_cap / length.clamp_min(1e-12), max=1.0)
            out = out + corr
        return out


def upgrade_state_dict(state: dict[str, Any], source: LifterConfig, target: LifterConfig) -> dict[str, Tensor]:
    """Weights of a ``source``-config network mapped onto ``target`` (same sizes) with the same outputs.

    Used to start a run from a checkpoint of an earlier layout: a new triangulated-joint
    head (``split_head``) starts as a copy of the shared head, and a changed
    ``init_input_scale`` is undone in the first columns of ``init_embed``.

    Raises:
        ValueError: the sizes (dim, depths, heads, joints, features) differ.
    """
    sizes = ("dim", "heads", "vft_depth", "pft_depth", "mlp_ratio", "num_joints", "ray_features")
    diff = [k for k in sizes if getattr(source, k) != getattr(target, k)]
    if diff:
        raise ValueError(f"cannot map weights between different network sizes: {diff}")
    out = {k: v.clone() for k, v in state.items()}
    new_inputs = target.prior_geometry != source.prior_geometry or target.prior_yaw != source.prior_yaw
    if target.prior_width != source.prior_width or (target.prior_width and new_inputs):
        out = {k: v for k, v in out.items() if not k.startswith("prior.")}
        if target.prior_width:  # a fresh refiner: zero output, so the outputs stay the same
            fresh = PosePrior(target.num_joints, target.prior_width, target.prior_geometry, target.prior_yaw)
            out.update({f"prior.{k}": v for k, v in fresh.state_dict().items()})
    if target.split_head and not source.split_head:
        out["head_tri_weight"] = out["head_weight"].clone()
        out["head_tri_bias"] = out["head_bias"].clone()
    if source.split_head and not target.split_head:
        raise ValueError("cannot drop a split head: the two heads cannot be merged into one")
    if source.init_input_scale != target.init_input_scale:
        w = out["init_embed.weight"].clone()
        w[:, :3] *= source.init_input_scale / target.init_input_scale
        out["init_embed.weight"] = w
    return out
