"""The RUMPL lifter network (PyTorch; scripted to TorchScript and traced to ONNX by ``rumpl export``).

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

This module is the only definition of the network: training, the TorchScript file
and the ONNX graph the runtime runs all come from it. Its forward is written for a
lean inference graph without changing the function: the last VFT block computes
only the fusion token's row (the only one the network reads), with the query folded
into the keys and values (``Attention.fusion_row``); reshapes use the fixed joint
count and head sizes, never the dynamic person or view counts; the refiners' and the
uncertainty head's geometry is a handful of batched element-wise products (ray
directions normalised once, fixed-weight products instead of picks and slices, tiny
matrix-vector products written out). Where a batch has no masked view, results equal
the textbook formulation to float32 rounding (checked in ``test/model/test_network.py``
and ``test/model/test_heads_reference.py``).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, NamedTuple, Optional

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .config import LifterConfig
from .features import POSITION_SCALE_M

__all__ = [
    "Block",
    "PosePrior",
    "RumplLifter",
    "UncertaintyHead",
    "UncertaintyInputs",
    "covariance_upper",
    "rotate_z",
    "triangulation_geometry",
    "upgrade_state_dict",
    "yaw_frame",
]


class Attention(nn.Module):
    """Multi-head self-attention over the second-to-last axis, with an optional boolean key mask (True = attend)."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.head_dim = dim // heads
        self.scale = 1.0 / math.sqrt(self.head_dim)
        self.qkv = nn.Linear(dim, dim * 3, bias=True)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor, key_mask: Optional[Tensor], seq_len: int) -> Tensor:  # noqa: UP045 (TorchScript)
        """x (N, S, D) with S = ``seq_len``; key_mask (N, S) or None (all attend) -> (N, S, D)."""
        h, dh = self.heads, self.head_dim
        qkv = self.qkv(x).reshape(-1, seq_len, 3, h, dh).permute(2, 0, 3, 1, 4)  # (3, N, H, S, dh)
        att = torch.matmul(qkv[0] * self.scale, qkv[1].transpose(-1, -2))  # (N, H, S, S)
        if key_mask is not None:
            att = att.masked_fill(~key_mask[:, None, None, :], float("-inf"))
        out = torch.matmul(torch.softmax(att, dim=-1), qkv[2])  # (N, H, S, dh)
        return self.proj(out.transpose(1, 2).reshape(-1, seq_len, h * dh))

    def fusion_row(self, query: Tensor, views: Tensor, view_mask: Tensor, joints: int) -> Tensor:
        """Attention output (before ``proj``) of the fusion token only.

        The fusion token attends to itself and to the views; per head ``h`` a view's
        score is ``LN(view) . (W_k,h^T q_h) + b_k,h . q_h`` and the output is
        ``W_v,h (sum_v a_v LN(view_v)) + (1 - a_0) b_v,h + a_0 v_0,h``, so neither the
        views' keys nor their values are formed.

        Args:
            query: (B, J, D) or (1, 1, D) the fusion token, layer-normed.
            views: (B, J, V, D) the view tokens, layer-normed.
            view_mask: (B, J, V) True where the view token exists.
            joints: J.
        Returns:
            (B, J, D).
        """
        h, dh = self.heads, self.head_dim
        d = h * dh
        w, b = self.qkv.weight, self.qkv.bias  # (3D, D), (3D,)
        q0 = F.linear(query, w[:d], b[:d]).unflatten(-1, (h, dh)) * self.scale  # (X, h, dh)
        k0 = F.linear(query, w[d : 2 * d], b[d : 2 * d]).unflatten(-1, (h, dh))
        v0 = F.linear(query, w[2 * d :], b[2 * d :]).unflatten(-1, (h, dh))
        wk = w[d : 2 * d].reshape(h, dh, d)
        score_w = (wk * q0.unsqueeze(-1)).sum(-2).transpose(-1, -2)  # (X, D, h)
        score_b = (b[d : 2 * d].reshape(h, dh) * q0).sum(-1)  # (X, h)
        self_score = (q0 * k0).sum(-1)  # (X, h)
        scores = torch.matmul(views, score_w) + score_b.unsqueeze(-2)  # (B, J, V, h)
        scores = scores.masked_fill(~view_mask.unsqueeze(-1), float("-inf"))
        first = self_score.unsqueeze(-2).expand_as(scores[..., :1, :])
        att = torch.softmax(torch.cat([first, scores], dim=-2), dim=-2)  # (B, J, 1 + V, h)
        a0 = att[..., :1, :].transpose(-1, -2)  # (B, J, h, 1)
        weighted = torch.matmul(att[..., 1:, :].transpose(-1, -2), views)  # (B, J, h, D)
        wv = w[2 * d :].reshape(h, dh, d).transpose(-1, -2)  # (h, D, dh)
        bv = b[2 * d :].reshape(h, dh)
        values = torch.matmul(weighted.permute(2, 0, 1, 3), wv.unsqueeze(1)).permute(1, 2, 0, 3)  # (B, J, h, dh)
        out = values + bv + a0 * (v0 - bv)
        return out.reshape(-1, joints, d)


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

    def forward(self, x: Tensor, key_mask: Optional[Tensor], seq_len: int) -> Tensor:  # noqa: UP045 (TorchScript)
        """x (N, S, D), S = ``seq_len``; key_mask (N, S) or None -> (N, S, D)."""
        x = x + self.attn(self.norm1(x), key_mask, seq_len)
        return x + self.mlp(self.norm2(x))

    def fusion_row(self, fusion: Tensor, views: Tensor, view_mask: Tensor, joints: int) -> Tensor:
        """The block's output for the fusion token only.

        fusion (B, J, D) or (1, 1, D), views (B, J, V, D), view_mask (B, J, V) -> (B, J, D).
        """
        x = fusion + self.attn.proj(self.attn.fusion_row(self.norm1(fusion), self.norm1(views), view_mask, joints))
        return x + self.mlp(self.norm2(x))


#: Scale of the refiner's geometry inputs (``PosePrior`` with ``geometry``), so they
#: are of the size of its position inputs.
GEOMETRY_FEATURE_SCALE = 0.03
#: Ridge added to the direction matrix before it is inverted (bounds the inverse at 100).
GEOMETRY_RIDGE = 0.01


def _pick(x: Tensor, dim: int, indices: list[int]) -> Tensor:
    """``x`` at the fixed ``indices`` along ``dim`` (one gather)."""
    return x.index_select(dim, torch.tensor(indices, dtype=torch.long, device=x.device))


def token_weights(confidence: Tensor, token_mask: Tensor) -> tuple[Tensor, Tensor]:
    """``(present, weight)``, each (B, V, J): 1 where the (view, joint) token exists (0 where it is
    masked), and the detector confidence of the present tokens (0 where masked)."""
    present = token_mask.to(confidence.dtype)
    return present, confidence * present


def unit_directions(ray_features: Tensor) -> Tensor:
    """(B, V, J, 3) the ray directions ``ray_features[..., 0:3]`` renormalised (a zero direction stays zero)."""
    dirs = ray_features[..., 0:3]
    return dirs / torch.linalg.vector_norm(dirs, dim=-1, keepdim=True).clamp_min(1e-12)


def direction_information(dirs: Tensor, weight: Tensor) -> Tensor:
    """(B, J, 3, 3) per joint ``sum_v w_v (I - d_v d_v^T)``, formed as ``(sum_v w_v) I - sum_v w_v d_v d_v^T``.

    Args:
        dirs: (B, V, J, 3) the rays' directions ``d``.
        weight: (B, V, J, 1) each ray's weight ``w`` (0 where the token is masked).
    """
    scatter = ((dirs * weight).unsqueeze(-1) * dirs.unsqueeze(-2)).sum(1)  # sum w d d^T
    eye = torch.eye(3, dtype=dirs.dtype, device=dirs.device)
    return weight.sum(1).unsqueeze(-1) * eye - scatter


def ray_information(
    ray_features: Tensor,
    confidence: Tensor,
    token_mask: Tensor,
    frame: Optional[Tensor] = None,  # noqa: UP045 (TorchScript)
) -> tuple[Tensor, Tensor]:
    """Per joint ``sum_v w_v (I - d_v d_v^T)`` (B, J, 3, 3) and ``sum_v w_v`` (B, J).

    ``w`` is the confidence of each present view, ``d`` its unit ray direction
    (``ray_features[..., 0:3]``) in the recentred input axes, or in the frame ``frame``
    (B, 2) of ``yaw_frame`` (``rotate_z``). The matrix is the information a point gets
    from its rays (up to each ray's lateral noise): small along the direction the views
    leave open (depth, for two close views). (``direction_information`` forms it.)
    """
    _, w = token_weights(confidence, token_mask)
    dirs = ray_features[..., 0:3]
    if frame is not None:
        dirs = rotate_z(dirs, frame)
    return direction_information(dirs, w.unsqueeze(-1)), w.sum(1)


def inverse_upper(m: Tensor) -> Tensor:
    """(B, J, 6) the inverses of (B, J, 3, 3) matrices ``m`` at ``xx, yy, zz, xy, xz, yz``: adjugate over determinant.

    Adjugate entry ``(i, j)`` is ``m[i+1, j+1] m[i+2, j+2] - m[i+1, j+2] m[i+2, j+1]`` (indices
    mod 3; for symmetric ``m``); the determinant is row 0 of ``m`` against row 0 of the adjugate.
    One gather of all the factors, element-wise products only, so every backend computes the same.
    """
    flat = m.reshape(-1, m.shape[-3], 9)  # m[r, c] at 3 r + c
    factors = torch.tensor(
        [[[4, 8], [5, 7]], [[8, 0], [6, 2]], [[0, 4], [1, 3]],  # (0, 0), (1, 1), (2, 2)
         [[5, 6], [3, 8]], [[3, 7], [4, 6]], [[6, 1], [7, 0]]],  # (0, 1), (0, 2), (1, 2)
        dtype=torch.long, device=m.device)  # fmt: skip
    difference = torch.tensor([[1.0], [-1.0]], dtype=m.dtype, device=m.device)
    adj = torch.matmul(flat[:, :, factors].prod(-1), difference).squeeze(-1)  # (B, J, 6)
    # det = m00 adj00 + m01 adj01 + m02 adj02: row 0 of m at the positions of adj00, adj01, adj02
    row0 = flat[:, :, torch.tensor([0, 0, 0, 1, 2, 0], dtype=torch.long, device=m.device)]
    at_row0 = torch.tensor([[1.0], [0.0], [0.0], [1.0], [1.0], [0.0]], dtype=m.dtype, device=m.device)
    return adj / torch.matmul(adj * row0, at_row0)


def triangulation_geometry(
    ray_features: Tensor,
    confidence: Tensor,
    token_mask: Tensor,
    ridge: float = GEOMETRY_RIDGE,
    frame: Optional[Tensor] = None,  # noqa: UP045 (TorchScript)
) -> Tensor:
    """(B, J, 7) per joint: the triangulation's uncertainty shape (6) and mean ray offset (1).

    With ``w`` the confidence of each present view and ``d`` its unit ray direction
    (``ray_features[..., 0:3]``), ``A = sum w (I - d d^T) / sum w`` (``ray_information``); the first
    six values are ``C = (A + ridge I)^-1`` (``ridge`` = ``GEOMETRY_RIDGE``) as ``C00, C11, C22, C01, C02, C12``
    (adjugate over determinant, ``inverse_upper``), each ``sign(c) log1p(|c|)``: large along the direction the
    views leave uncertain (depth, for two close views). The last is the confidence-weighted
    mean of ``|ray_features[..., 9:12]|``, the compressed offset of the rays from the
    starting estimate (how far the views disagree). Recentred world axes, or the frame
    ``frame`` (B, 2) of ``yaw_frame`` turns them into (``rotate_z``); unitless.
    """
    turn = None if frame is None else yaw_matrix(frame)
    return _triangulation_geometry(ray_features, confidence, token_mask, ridge, turn)


def _triangulation_geometry(
    ray_features: Tensor,
    confidence: Tensor,
    token_mask: Tensor,
    ridge: float,
    turn: Optional[Tensor],  # noqa: UP045 (TorchScript)
) -> Tensor:
    """``triangulation_geometry`` with the frame given as its turn ``yaw_matrix(frame)`` (B, 3, 3), or None."""
    _, w = token_weights(confidence, token_mask)
    weight = w.unsqueeze(-1)  # (B, V, J, 1)
    norm = weight.sum(1).clamp_min(1e-6)  # (B, J, 1)
    dirs = ray_features[..., 0:3]
    if turn is not None:
        dirs = torch.matmul(dirs, turn.unsqueeze(1))
    eye = torch.eye(3, dtype=ray_features.dtype, device=ray_features.device)
    inv = inverse_upper(direction_information(dirs, weight) / norm.unsqueeze(-1) + ridge * eye)
    inv = torch.sign(inv) * torch.log1p(torch.abs(inv))
    return torch.cat([inv, mean_ray_offset(ray_features, confidence, token_mask, norm)], dim=-1)


def mean_ray_offset(ray_features: Tensor, confidence: Tensor, token_mask: Tensor, norm: Tensor) -> Tensor:
    """(B, J, 1) confidence-weighted mean of ``|ray_features[..., 9:12]|`` (``norm``: (B, J, 1) the weight sum)."""
    _, w = token_weights(confidence, token_mask)
    offset = torch.linalg.vector_norm(ray_features[..., 9:12], dim=-1, keepdim=True)  # (B, V, J, 1)
    return (w.unsqueeze(-1) * offset).sum(1) / norm


#: Shortest horizontal across-body vector (network units, 2.5 mm) that sets the refiner's
#: yaw frame; a person whose hips and shoulders give less keeps the world axes.
YAW_MIN_ACROSS = 0.000625


def yaw_frame(init_joints: Tensor, triangulated: Tensor, min_across: float = YAW_MIN_ACROSS) -> Tensor:
    """(B, 2) ``(cos, sin)`` of the rotation about z that turns a person's left to +y.

    The across-body vector is left minus right hip plus left minus right shoulder of
    the triangulated start (pairs where both are triangulated), horizontal part; the
    rotation takes its direction to +y, so the person faces +x (REP-103: x forward,
    y left). Persons without such a pair, or whose vector is shorter than
    ``min_across`` (network units), get ``(1, 0)`` (the input axes). No trigonometry: ``cos`` and
    ``sin`` are the vector's normalised components (every backend computes the same).

    Args:
        init_joints: (B, J, 3) recentred starting estimate, network units (COCO order).
        triangulated: (B, J) 1 where the joint has a triangulated start.
    """
    left, right = [11, 5], [12, 6]  # COCO hips and shoulders
    pairs = (_pick(triangulated, 1, left) * _pick(triangulated, 1, right)).unsqueeze(-1)  # (B, 2, 1)
    left_minus_right = torch.tensor([[1.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, -1.0]],
                                    dtype=init_joints.dtype, device=init_joints.device)
    diffs = torch.matmul(left_minus_right, _pick(init_joints, 1, left + right))  # (B, 2, 3)
    across = (pairs * diffs).sum(1)  # (B, 3)
    swapped = _pick(across, 1, [1, 0])  # horizontal part as (y, x): its direction is (cos, sin)
    length = torch.linalg.vector_norm(swapped, dim=-1, keepdim=True)
    good = length > min_across
    unit = swapped / torch.where(good, length, 1.0)
    return torch.where(good, unit, torch.tensor([1.0, 0.0], dtype=unit.dtype, device=unit.device))


def yaw_matrix(frame: Tensor, inverse: bool = False) -> Tensor:
    """(B, 3, 3) ``M`` with ``points @ M`` the points turned about z by ``frame`` (B, 2) = ``(cos, sin)``.

    ``M = [[c, s, 0], [-s, c, 0], [0, 0, 1]]`` (``x' = c x - s y``, ``y' = s x + c y``), its
    transpose with ``inverse``: linear in ``(c, s)``, so one product with fixed weights.
    """
    s = -1.0 if inverse else 1.0
    weights = torch.tensor([[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                            [0.0, s, 0.0, -s, 0.0, 0.0, 0.0, 0.0, 0.0]], dtype=frame.dtype, device=frame.device)
    z = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], dtype=frame.dtype, device=frame.device)
    return (torch.matmul(frame, weights) + z).reshape(-1, 3, 3)


def rotate_z(points: Tensor, frame: Tensor, inverse: bool = False) -> Tensor:
    """``points`` (B, ..., 3) rotated about z by ``frame`` (B, 2) = ``(cos, sin)`` of ``yaw_frame``.

    ``x' = c x - s y``, ``y' = s x + c y`` (world to the person's frame); ``inverse``
    goes back. Works on positions and on directions (one product with ``yaw_matrix``).
    """
    turn = yaw_matrix(frame, inverse)
    if points.dim() == 2:
        return torch.matmul(points.unsqueeze(1), turn).squeeze(1)
    return torch.matmul(points, turn.reshape([-1] + [1] * (points.dim() - 3) + [3, 3]))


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
    and the ray geometry are turned about z so that the person faces +x, the correction is
    turned back. The prior then need not learn every facing direction separately.
    """

    __constants__: ClassVar[list[str]] = ["geometry", "geometry_scale", "geometry_ridge", "num_joints", "yaw"]

    def __init__(self, num_joints: int, width: int, geometry: bool = False, yaw: bool = False) -> None:
        super().__init__()
        self.geometry = bool(geometry)
        self.yaw = bool(yaw)
        self.geometry_scale = GEOMETRY_FEATURE_SCALE
        self.geometry_ridge = GEOMETRY_RIDGE
        self.num_joints = num_joints
        self.fc1 = nn.Linear((13 if self.geometry else 6) * num_joints, width)
        self.fc2 = nn.Linear(width, width)
        self.out = nn.Linear(width, 3 * num_joints)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def features(
        self, ray_features: Tensor, confidence: Tensor, token_mask: Tensor, init_joints: Tensor, init_state: Tensor
    ) -> Tensor:
        """(B, 6 J) or (B, 13 J) refiner input from the network inputs (see ``RumplLifter.forward``).

        With ``yaw``, in the person's frame (``frame``): positions and ray geometry turned.
        """
        return self._features(ray_features, confidence, token_mask, init_joints, init_state,
                              self._turn(init_joints, init_state))

    def _features(
        self,
        ray_features: Tensor,
        confidence: Tensor,
        token_mask: Tensor,
        init_joints: Tensor,
        init_state: Tensor,
        turn: Optional[Tensor],  # noqa: UP045 (TorchScript)
    ) -> Tensor:
        """``features`` with the frame given as its turn (``_turn``)."""
        tri = init_state[..., 0:1]  # (B, J, 1)
        if turn is not None:
            init_joints = torch.matmul(init_joints, turn)
        present, w = token_weights(confidence, token_mask)
        parts = [(init_joints * tri).flatten(1), init_state[..., 0], w.sum(1), present.sum(1)]
        if self.geometry:
            geo = _triangulation_geometry(ray_features, confidence, token_mask, self.geometry_ridge, turn)
            parts.append((geo * tri * self.geometry_scale).flatten(1))
        return torch.cat(parts, dim=-1)

    def frame(self, init_joints: Tensor, init_state: Tensor) -> Tensor:
        """(B, 2) the refiner's frame (``yaw_frame``; ``(1, 0)``, the input axes, without ``yaw``)."""
        if self.yaw:
            return yaw_frame(init_joints, init_state[..., 0])
        ones = torch.ones_like(init_joints[:, 0, 0])
        return torch.stack([ones, torch.zeros_like(ones)], dim=-1)

    def _turn(self, init_joints: Tensor, init_state: Tensor) -> Optional[Tensor]:  # noqa: UP045 (TorchScript)
        """(B, 3, 3) ``yaw_matrix`` of the refiner's frame with ``yaw``; None (the input axes) without."""
        if self.yaw:
            return yaw_matrix(self.frame(init_joints, init_state))
        return None

    def correct(self, feats: Tensor, triangulated: Tensor) -> Tensor:
        """(B, J, 3) correction in the refiner's frame, zero where ``triangulated`` (B, J) is 0."""
        return self._mlp(feats) * triangulated.unsqueeze(-1)

    def _mlp(self, feats: Tensor) -> Tensor:
        """(B, J, 3) the MLP's output on ``features`` (B, 6 J or 13 J), before ``correct`` masks the joints."""
        return self.out(F.gelu(self.fc2(F.gelu(self.fc1(feats))))).reshape(-1, self.num_joints, 3)

    def forward(
        self, ray_features: Tensor, confidence: Tensor, token_mask: Tensor, init_joints: Tensor, init_state: Tensor
    ) -> Tensor:
        """(B, J, 3) correction in the recentred input axes."""
        turn = self._turn(init_joints, init_state)
        feats = self._features(ray_features, confidence, token_mask, init_joints, init_state, turn)
        corr = self._mlp(feats) * init_state[..., 0:1]  # correct(feats, triangulated)
        if turn is not None:
            corr = torch.matmul(corr, turn.transpose(1, 2))  # back to the input axes
        return corr


#: Length unit of the uncertainty head and of the covariance the network outputs: 1 cm.
COVARIANCE_UNIT_M = 0.01
#: Network position units (``POSITION_SCALE_M``) in ``COVARIANCE_UNIT_M``.
NETWORK_TO_COVARIANCE_UNITS = POSITION_SCALE_M / COVARIANCE_UNIT_M
#: Starting values (cm) of the head's sigmas ``k``, ``a``, ``b`` (``UncertaintyHead``) and of the
#: inflation ``g`` (1).
UNCERTAINTY_START_CM = (2.0, 20.0, 3.0, 1.0)
#: Bounds of the head's sigmas, cm (and of the inflation factor).
SIGMA_RANGE_CM = (0.05, 300.0)
INFLATION_RANGE = (0.25, 4.0)
#: Extra per-joint inputs of the uncertainty head besides its token (``UncertaintyHead.inputs``).
UNCERTAINTY_EXTRA_FEATURES = 9
#: Ridge on the ray information of the triangulated start (so its covariance is bounded).
INFORMATION_RIDGE = 1e-3


class UncertaintyInputs(NamedTuple):
    """What ``UncertaintyHead`` reads besides its weights (also the cache its fit draws from).

    Attributes:
        features: (B, J, D + 9) the head's MLP input.
        geometry: (B, J, 3, 3) ``A``: ``ray_information`` over its weight (eigenvalues in [0, 1];
            0 along a direction the views leave open, e.g. along the ray of a joint one view sees).
        geometry_squared: (B, J, 3, 3) ``A A``.
        weight: (B, J) the views' confidence sum (``ray_information``'s second output).
        start: (B, J, 3) the starting estimate, network units.
        learned: (B, J, 3) the network's estimate before fusion, network units.
        triangulated: (B, J) 1 where the start is a triangulation.
    """

    features: Tensor
    geometry: Tensor
    geometry_squared: Tensor
    weight: Tensor
    start: Tensor
    learned: Tensor
    triangulated: Tensor


def _step_one_view_joints(estimate: Tensor, one: Tensor, direction: Tensor, centring: Tensor, w1: Tensor,
                          b1: Tensor, w2: Tensor, b2: Tensor, w3: Tensor, b3: Tensor) -> Tensor:
    """``OneViewRefiner.forward`` with its layers' weights; ``estimate`` itself where no joint is one-view
    (the step would be multiplied by 0 everywhere, so the layers are skipped)."""
    if bool((one != 0.0).any()):
        relative = torch.matmul(centring, estimate)  # minus the hip centre
        features = torch.cat([relative, one.unsqueeze(-1), direction], dim=-1).flatten(1)
        step = F.linear(F.gelu(F.linear(F.gelu(F.linear(features, w1, b1)), w2, b2)), w3, b3)  # (B, J) network units
        return estimate + (step * one).unsqueeze(-1) * direction
    return estimate


#: ``_step_one_view_joints`` compiled, for tracing: a traced graph (the ONNX export) keeps its branch as a branch
#: (an ONNX ``If``) instead of the one the example inputs took.
_step_one_view_joints_traceable = torch.jit.script(_step_one_view_joints)


class OneViewRefiner(nn.Module):
    """Depth of the joints one view sees, from the whole person.

    A joint that one view sees lies near that view's ray; what the views leave open is its
    depth along the ray. An MLP (two hidden layers of ``width`` units, GELU) reads the whole
    person's estimate (each joint relative to the hip centre, network units), which joints
    one view sees and their unit ray directions, and moves each of those joints along its ray
    by a learned step (network units); every other joint is left as it is. The last layer
    starts at zero, so adding the refiner to a trained lifter leaves its outputs unchanged
    until it is fitted (``rumpl train-one-view``).
    """

    __constants__: ClassVar[list[str]] = ["num_joints"]

    def __init__(self, num_joints: int, width: int) -> None:
        super().__init__()
        self.num_joints = num_joints
        self.fc1 = nn.Linear(7 * num_joints, width)
        self.fc2 = nn.Linear(width, width)
        self.out = nn.Linear(width, num_joints)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def inputs(self, ray_features: Tensor, token_mask: Tensor, init_state: Tensor) -> tuple[Tensor, Tensor]:
        """``(one (B, J), direction (B, J, 3))``: 1 where exactly one view sees the joint and it has no
        triangulated start, and that view's unit ray direction there (``unit_directions``; zero elsewhere)."""
        present = token_mask.to(ray_features.dtype)
        one = torch.where(present.sum(1) == 1.0, 1.0 - init_state[..., 0], 0.0)
        direction = (unit_directions(ray_features) * present.unsqueeze(-1)).sum(1)  # where one view sees it: its ray
        return one, direction * one.unsqueeze(-1)

    def _centring(self, estimate: Tensor) -> Tensor:
        """(J, J) ``K`` with ``K @ estimate`` each joint relative to the hip centre (the mean of the COCO hips)."""
        eye = torch.eye(self.num_joints, dtype=estimate.dtype, device=estimate.device)
        return eye - 0.5 * _pick(eye, 0, [11, 12]).sum(0)

    def forward(self, estimate: Tensor, one: Tensor, direction: Tensor) -> Tensor:
        """``estimate`` (B, J, 3) with each one-view joint moved along its ray (the same tensor where the
        persons have none: ``_step_one_view_joints``)."""
        args = (estimate, one, direction, self._centring(estimate), self.fc1.weight, self.fc1.bias, self.fc2.weight,
                self.fc2.bias, self.out.weight, self.out.bias)
        if torch.jit.is_tracing():
            return _step_one_view_joints_traceable(*args)
        return _step_one_view_joints(*args)


def matvec3(m: Tensor, v: Tensor) -> Tensor:
    """``m @ v`` of (..., 3, 3) matrices and (..., 3) vectors as element-wise products and one sum.

    For many tiny matrices this is cheaper than a batched ``MatMul`` on ONNX Runtime's CPU
    provider (one small product per matrix there), and needs no reshape to a column.
    """
    return (m * v.unsqueeze(-2)).sum(-1)


def inverse_sym3(x: Tensor) -> Tensor:
    """Inverse of symmetric positive-definite (..., 3, 3) matrices ``x``, one Cayley-Hamilton step.

    ``adj X = X^2 - tr(X) X + c2 I`` with ``c2 = (tr(X)^2 - tr(X^2)) / 2``, ``det X = tr(X adj X) / 3``,
    ``X^-1 = adj X / det X``: matrix products and traces only, so it is rotation-equivariant
    (no axis is special) and needs no per-element picks.
    """
    eye = torch.eye(3, dtype=x.dtype, device=x.device)
    t1 = (x * eye).sum((-2, -1), keepdim=True)  # tr(X)
    t2 = (x * x).sum((-2, -1), keepdim=True)  # tr(X^2) (X symmetric)
    adj = torch.matmul(x, x) - t1 * x + (t1 * t1 - t2) * (0.5 * eye)
    det = (x * adj).sum((-2, -1), keepdim=True) * (1.0 / 3.0)
    return adj / det


class UncertaintyHead(nn.Module):
    """Per-joint uncertainty of the triangulated start and of the learned estimate, and their fusion.

    Per joint an MLP (shared by the joints, with a per-joint bias) reads the joint's Pose
    Fusion token and nine geometric values (view count, confidence sum and maximum, two
    invariants of the ray geometry, triangulated and single-view flags, the length of the
    network's correction, the mean ray offset) and
    predicts four log values (lengths in ``COVARIANCE_UNIT_M``). With ``A`` the views'
    geometry (``UncertaintyInputs.geometry``) and ``w`` their confidence sum, the two
    estimates' information matrices (inverse covariances) are

    * triangulated start: ``W_t = (w A + ridge I) / k^2``: ``k`` is one ray's lateral noise
      at the joint (``ray_information``);
    * learned estimate: ``W_n = I / a^2 + A / b^2``: ``a`` is its sigma along a direction the
      views leave open, and the views tighten it across their rays (``b``).

    Fusion, triangulated joints: ``Sigma = (W_t + W_n)^-1`` and
    ``x = x_n + Sigma W_t (x_t - x_n)``: well-conditioned triangulation wins, the learned
    estimate takes over along the directions the views leave open. Other joints keep ``x_n``
    and ``Sigma = W_n^-1``. The output covariance is ``g^2 Sigma`` (cm^2, input axes): ``g``
    inflates it, as the two estimates' errors are correlated. Both matrices are polynomials
    in ``A``, so the inverse is one Cayley-Hamilton step (``inverse_sym3``: no per-element
    picks); every operation is rotation-equivariant in the geometry (no world axis is special).
    """

    __constants__: ClassVar[list[str]] = ["num_joints", "log_sigma_min", "log_sigma_max", "log_g_min", "log_g_max",
                                          "to_cm", "information_ridge"]

    def __init__(self, num_joints: int, dim: int, width: int) -> None:
        super().__init__()
        self.num_joints = num_joints
        self.log_sigma_min, self.log_sigma_max = math.log(SIGMA_RANGE_CM[0]), math.log(SIGMA_RANGE_CM[1])
        self.log_g_min, self.log_g_max = math.log(INFLATION_RANGE[0]), math.log(INFLATION_RANGE[1])
        self.to_cm = NETWORK_TO_COVARIANCE_UNITS
        self.information_ridge = INFORMATION_RIDGE
        self.fc1 = nn.Linear(dim + UNCERTAINTY_EXTRA_FEATURES, width)
        self.fc2 = nn.Linear(width, 4)
        nn.init.zeros_(self.fc2.weight)
        nn.init.zeros_(self.fc2.bias)
        start = torch.log(torch.tensor(UNCERTAINTY_START_CM))
        self.joint_bias = nn.Parameter(start.repeat(num_joints, 1))

    def inputs(
        self,
        tokens: Tensor,
        ray_features: Tensor,
        confidence: Tensor,
        token_mask: Tensor,
        start: Tensor,
        learned: Tensor,
        init_state: Tensor,
    ) -> UncertaintyInputs:
        """The head's inputs from the network's (see ``RumplLifter.forward``); tokens (B, J, D).

        The ray directions are renormalised (``unit_directions``), so the geometry is positive
        semi-definite (and the fusion finite) whatever the inputs. The geometry enters the MLP by two
        invariants of ``A`` (its trace is 2 for unit directions): ``1.5 (2 - tr(A^2))`` and
        ``27/8 det(A) = 1.125 (4 - 3 tr(A^2) + tr(A^3))``, both 0 for one view and 1 for views from all sides.
        """
        present, w = token_weights(confidence, token_mask)
        weight = w.unsqueeze(-1)  # (B, V, J, 1)
        total = weight.sum(1)  # (B, J, 1)
        norm = total.clamp_min(1e-6)
        geo = direction_information(unit_directions(ray_features), weight) / norm.unsqueeze(-1)
        geo2 = torch.matmul(geo, geo)
        traces = (torch.stack([geo, geo2], dim=2) * geo.unsqueeze(2)).sum((-2, -1))  # tr(A^2), tr(A^3) (A symmetric)
        per_view = torch.cat([present.unsqueeze(-1).sum(1), total, weight.amax(1), traces], dim=-1)  # (B, J, 5)
        # one affine map to: view count / 4, confidence sum / 4, its maximum, 1.5 (2 - tr A^2),
        # 1.125 (4 - 3 tr A^2 + tr A^3)
        scale = torch.tensor([[0.25, 0.0, 0.0, 0.0, 0.0], [0.0, 0.25, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0],
                              [0.0, 0.0, 0.0, -1.5, 0.0], [0.0, 0.0, 0.0, -3.375, 1.125]],
                             dtype=geo.dtype, device=geo.device)
        shift = torch.tensor([0.0, 0.0, 0.0, 3.0, 4.5], dtype=geo.dtype, device=geo.device)
        correction = torch.linalg.vector_norm(start - learned, dim=-1, keepdim=True) * (self.to_cm * 0.2)
        parts = [tokens, F.linear(per_view, scale, shift), init_state, torch.log1p(correction),
                 mean_ray_offset(ray_features, confidence, token_mask, norm)]
        return UncertaintyInputs(torch.cat(parts, dim=-1), geo, geo2, w.sum(1), start, learned, init_state[..., 0])

    def log_sigmas(self, features: Tensor) -> Tensor:
        """(B, J, 4) log ``k``, ``a``, ``b`` (cm) and log ``g``, bounded."""
        hidden = F.gelu(self.fc1(features))
        raw = torch.matmul(hidden, self.fc2.weight.t()) + (self.fc2.bias + self.joint_bias)
        low = torch.tensor([self.log_sigma_min, self.log_sigma_min, self.log_sigma_min, self.log_g_min],
                           dtype=raw.dtype, device=raw.device)
        high = torch.tensor([self.log_sigma_max, self.log_sigma_max, self.log_sigma_max, self.log_g_max],
                            dtype=raw.dtype, device=raw.device)
        return torch.clamp(raw, min=low, max=high)

    def _rates(self, log_sig: Tensor) -> Tensor:
        """(B, J, 4, 1) ``1 / k^2``, ``1 / a^2``, ``1 / b^2`` (cm^-2) and ``g^2``: one exponential."""
        signs = torch.tensor([-2.0, -2.0, -2.0, 2.0], dtype=log_sig.dtype, device=log_sig.device)
        return torch.exp(log_sig * signs).unsqueeze(-1)

    def information(self, inp: UncertaintyInputs, log_sig: Tensor) -> tuple[Tensor, Tensor]:
        """``W_t`` (zero where the joint has no triangulated start) and ``W_n``, (B, J, 3, 3) in cm^-2."""
        j = self.num_joints
        rates = self._rates(log_sig)  # its [:, :, i : i + 1] are (B, J, 1, 1)
        eye = torch.eye(3, dtype=log_sig.dtype, device=log_sig.device)
        k2 = inp.triangulated.reshape(-1, j, 1, 1) * rates[:, :, 0:1]
        w_t = k2 * (inp.weight.reshape(-1, j, 1, 1) * inp.geometry + self.information_ridge * eye)
        return w_t, rates[:, :, 1:2] * eye + rates[:, :, 2:3] * inp.geometry

    def fuse(self, inp: UncertaintyInputs, log_sig: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Fused joints (B, J, 3, network units), their covariance before inflation (cm^2) and
        its inverse ``W_t + W_n`` (cm^-2).

        The step ``Sigma W_t (x_t - x_n)`` is unitless in ``Sigma W_t``, so it is taken in network units.
        """
        w_t, w_n = self.information(inp, log_sig)
        x = w_t + w_n
        cov = inverse_sym3(x)
        pulled = matvec3(w_t, inp.start - inp.learned)  # W_t (x_t - x_n)
        return inp.learned + matvec3(cov, pulled), cov, x

    def forward(self, inp: UncertaintyInputs) -> tuple[Tensor, Tensor]:
        """Fused joints (B, J, 3) network units and their covariance (B, J, 3, 3) cm^2."""
        log_sig = self.log_sigmas(inp.features)
        joints, cov, _ = self.fuse(inp, log_sig)
        return joints, cov * self._rates(log_sig)[:, :, 3:4]


def covariance_upper(cov: Tensor) -> Tensor:
    """(B, J, 6) ``xx, yy, zz, xy, xz, yz`` of symmetric (B, J, 3, 3) matrices (one gather; the
    reshape keeps the joint count, so it is fixed in the graph)."""
    return _pick(cov.reshape(-1, cov.shape[1], 9), 2, [0, 4, 8, 1, 2, 5])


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
        With ``uncertainty_width`` > 0, (B, J, 9): the joints fused with the triangulated
        start by ``UncertaintyHead`` (channels 0-2, network units) and their covariance
        (channels 3-8: ``xx, yy, zz, xy, xz, yz``, cm^2, recentred input axes).
    """

    __constants__: ClassVar[list[str]] = ["split_head", "use_prior", "use_one_view", "use_uncertainty", "num_joints",
                                          "dim"]

    def __init__(self, cfg: LifterConfig) -> None:
        super().__init__()
        d = cfg.dim
        self.config = cfg
        self.dim = d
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
        self.use_one_view = cfg.one_view_width > 0
        if self.use_one_view:
            self.one_view = OneViewRefiner(cfg.num_joints, cfg.one_view_width)
        self.use_uncertainty = cfg.uncertainty_width > 0
        if self.use_uncertainty:
            self.uncertainty = UncertaintyHead(cfg.num_joints, d, cfg.uncertainty_width)
        self.scale_tri = cfg.correction_scale_tri
        self.scale_other = cfg.correction_scale_other
        self.init_scale = float(cfg.init_input_scale)
        nn.init.trunc_normal_(self.fusion_token, std=0.02)
        nn.init.trunc_normal_(self.joint_embed, std=0.02)
        nn.init.trunc_normal_(self.head_weight, std=1e-4)
        if self.split_head:
            nn.init.trunc_normal_(self.head_tri_weight, std=1e-4)

    def _view_tokens(self, ray_features: Tensor, confidence: Tensor) -> Tensor:
        """(B, J, V, D) view tokens: ray and confidence embeddings side by side, in one product."""
        x = torch.cat([ray_features, confidence.unsqueeze(-1)], dim=-1).transpose(1, 2)  # (B, J, V, F + 1)
        rw, cw = self.ray_embed.weight, self.conf_embed.weight  # (D/2, F), (D/2, 1)
        weight = torch.cat([F.pad(rw, (0, 1)), F.pad(cw, (rw.shape[1], 0))], dim=0)  # (D, F + 1)
        return F.linear(x, weight, torch.cat([self.ray_embed.bias, self.conf_embed.bias]))

    def _fuse_views(self, tokens: Tensor, view_mask: Tensor) -> Tensor:
        """View Fusion Transformer: (B, J, V, D) tokens, (B, J, V) mask -> (B, J, D) fused joints.

        The learned fusion token attends over each joint's views in every block; only its
        row of the last block is read, so that block computes only that row.
        """
        j, d = self.num_joints, self.dim
        fusion = self.fusion_token  # (1, 1, D): the same for every joint until a block has mixed views in
        views = tokens
        last = len(self.vft) - 1
        for i, blk in enumerate(self.vft):
            if i == last:
                fusion = blk.fusion_row(fusion, views, view_mask, j)
            else:  # full block on (B J, 1 + V, D) sequences
                v = views.shape[2]
                first = fusion.expand(views.shape[0], j, 1, d) if i == 0 else fusion.unsqueeze(2)
                seq = torch.cat([first, views], dim=2).reshape(-1, v + 1, d)
                mask = torch.cat([torch.ones_like(view_mask[..., :1]), view_mask], dim=-1).reshape(-1, v + 1)
                seq = blk(seq, mask, v + 1).reshape(-1, j, v + 1, d)
                fusion, views = seq[:, :, 0], seq[:, :, 1:]
        return self.vft_norm(fusion)

    def _heads(self, x: Tensor, triangulated: Tensor) -> Tensor:
        """(B, J, 3) each joint's own linear head on (B, J, D) tokens.

        With ``split_head``, triangulated joints have a head of their own.
        """
        x = x.transpose(0, 1)  # (J, B, D): one product per joint's own weights
        delta = torch.matmul(x, self.head_weight).transpose(0, 1) + self.head_bias
        if self.split_head:
            delta_tri = torch.matmul(x, self.head_tri_weight).transpose(0, 1) + self.head_tri_bias
            delta = triangulated * delta_tri + (1.0 - triangulated) * delta
        return delta

    def estimate(
        self,
        ray_features: Tensor,
        confidence: Tensor,
        token_mask: Tensor,
        init_joints: Tensor,
        init_state: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """The learned estimate (B, J, 3, network units) and the Pose Fusion tokens (B, J, D), before fusion."""
        j = self.num_joints
        fused = self._fuse_views(self._view_tokens(ray_features, confidence), token_mask.transpose(1, 2))
        # Pose Fusion Transformer over the joints.
        start = torch.cat([init_joints * self.init_scale, init_state], dim=-1)
        x = fused + self.joint_embed + self.init_embed(start)
        for blk in self.pft:
            x = blk(x, None, j)
        tokens = self.pft_norm(x)
        triangulated = init_state[..., 0:1]
        delta = self._heads(self.head_norm(tokens), triangulated)
        scale = triangulated * self.scale_tri + (1.0 - triangulated) * self.scale_other
        out = init_joints + delta * scale
        if self.use_prior:
            corr = self.prior(ray_features, confidence, token_mask, init_joints, init_state) * self.scale_tri
            if self.prior_cap > 0.0:
                length = torch.linalg.vector_norm(corr, dim=-1, keepdim=True)
                corr = corr / (length / self.prior_cap).clamp_min(1.0)  # times min(1, cap / length)
            out = out + corr
        if self.use_one_view:
            one, direction = self.one_view.inputs(ray_features, token_mask, init_state)
            out = self.one_view(out, one, direction)
        return out, tokens

    def forward(
        self,
        ray_features: Tensor,
        confidence: Tensor,
        token_mask: Tensor,
        init_joints: Tensor,
        init_state: Tensor,
    ) -> Tensor:
        out, tokens = self.estimate(ray_features, confidence, token_mask, init_joints, init_state)
        if self.use_uncertainty:
            inp = self.uncertainty.inputs(tokens, ray_features, confidence, token_mask, init_joints, out, init_state)
            joints, cov = self.uncertainty(inp)
            return torch.cat([joints, covariance_upper(cov)], dim=-1)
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
    if target.uncertainty_width != source.uncertainty_width:
        out = {k: v for k, v in out.items() if not k.startswith("uncertainty.")}
        if target.uncertainty_width:  # a fresh head: its starting sigmas
            fresh = UncertaintyHead(target.num_joints, target.dim, target.uncertainty_width)
            out.update({f"uncertainty.{k}": v for k, v in fresh.state_dict().items()})
    if target.one_view_width != source.one_view_width:
        out = {k: v for k, v in out.items() if not k.startswith("one_view.")}
        if target.one_view_width:  # a fresh one-view refiner: zero output, so the outputs stay the same
            fresh_one_view = OneViewRefiner(target.num_joints, target.one_view_width)
            out.update({f"one_view.{k}": v for k, v in fresh_one_view.state_dict().items()})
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
