"""Retarget COCO-17 motion onto the 31-bone CMU rig of the anny body (numpy only).

The motion gives directions, the body keeps its own proportions:

* **Torso** (Hips, hip joints, LowerBack, Spine, Spine1, Neck, Neck1, Head and
  the clavicles) keeps the rig's rest pose and moves as one rigid block, turned
  by the least-squares rotation (Kabsch) of the rest hips and shoulders onto the
  motion's; bending the rest spine to the motion would twist the body.
* **Limbs**: the upper bone (LeftArm, LeftUpLeg, ...) points along the motion's
  shoulder -> elbow (hip -> knee), turned about its own axis so that its elbow
  (knee) hinge lies in the plane of the motion's limb (arms flex forward, knees
  backward; for a nearly straight limb the hinge follows the torso instead, where
  that plane is undefined). The lower bone then turns from where the upper bone
  put it onto the motion's elbow -> wrist (knee -> ankle) by the smallest
  rotation, a pure hinge bend.
* Hands, fingers, feet and toes stay rigid with their forearm / shin.

Rotations ``G`` map rest-pose vectors to posed ones, world frame (REP-103:
x forward, y left, z up), and are stacked over a batch of frames.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "LIMBS",
    "TORSO_BONES",
    "Limb",
    "RigRest",
    "kabsch_rotation",
    "limb_directions",
    "retarget",
    "rotation_between",
]


class Limb(NamedTuple):
    """One two-bone limb: rig bones and the COCO-17 joints their heads correspond to."""

    upper: str
    lower: str
    end: str
    rigid: tuple[str, ...]  # bones carried rigidly by the lower bone
    coco: tuple[int, int, int]  # root, middle and end joint (e.g. shoulder, elbow, wrist)
    flexion: tuple[float, float, float]  # rest-pose direction the middle joint bends towards (world)


_FORWARD = (1.0, 0.0, 0.0)
_BACKWARD = (-1.0, 0.0, 0.0)

LIMBS: tuple[Limb, ...] = (
    Limb(
        "LeftArm",
        "LeftForeArm",
        "LeftHand",
        ("LeftHand", "LThumb", "LeftFingerBase", "LeftHandFinger1"),
        (5, 7, 9),
        _FORWARD,
    ),
    Limb(
        "RightArm",
        "RightForeArm",
        "RightHand",
        ("RightHand", "RThumb", "RightFingerBase", "RightHandFinger1"),
        (6, 8, 10),
        _FORWARD,
    ),
    Limb("LeftUpLeg", "LeftLeg", "LeftFoot", ("LeftFoot", "LeftToeBase"), (11, 13, 15), _BACKWARD),
    Limb("RightUpLeg", "RightLeg", "RightFoot", ("RightFoot", "RightToeBase"), (12, 14, 16), _BACKWARD),
)

#: Bones that keep the rest pose relative to the root.
TORSO_BONES: tuple[str, ...] = (
    "Hips",
    "LHipJoint",
    "RHipJoint",
    "LowerBack",
    "Spine",
    "Spine1",
    "LeftShoulder",
    "RightShoulder",
    "Neck",
    "Neck1",
    "Head",
)

#: COCO-17 joints of the rigid torso fit: hips and shoulders.
_TORSO_COCO = (5, 6, 11, 12)
#: Limb bend (degrees) below which the hinge plane is blended towards the torso-driven one.
_STRAIGHT_DEG = (5.0, 20.0)


class RigRest(NamedTuple):
    """Rest pose of the rig, world frame.

    Attributes:
        bone_labels: the rig's bone names, in its order.
        heads_m: (J, 3) rest bone heads, metres.
        coco_m: (17, 3) the body's COCO-17 keypoints in the rest pose (regressor), metres.
    """

    bone_labels: tuple[str, ...]
    heads_m: np.ndarray
    coco_m: np.ndarray

    def index(self, bone: str) -> int:
        """Position of ``bone`` in ``bone_labels``."""
        return self.bone_labels.index(bone)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _skew(k: np.ndarray) -> np.ndarray:
    z = np.zeros(k.shape[:-1])
    return np.stack(
        [
            np.stack([z, -k[..., 2], k[..., 1]], axis=-1),
            np.stack([k[..., 2], z, -k[..., 0]], axis=-1),
            np.stack([-k[..., 1], k[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) smallest rotation taking direction ``a`` to direction ``b`` (both (..., 3), any length).

    Opposite directions turn by 180 degrees about an axis perpendicular to ``a``.
    """
    a, b = np.broadcast_arrays(_unit(np.asarray(a, dtype=np.float64)), _unit(np.asarray(b, dtype=np.float64)))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    # Opposite: any perpendicular axis (a x e, with e the coordinate axis least aligned with a).
    e = np.eye(3)[np.argmin(np.abs(a), axis=-1)]
    flip_axis = _unit(np.cross(a, e))
    opposite = (s < 1e-9) & (c < 0)
    k = np.where(opposite[..., None], flip_axis, axis / np.maximum(s, 1e-12)[..., None])
    angle = np.arctan2(s, c)
    angle = np.where(opposite, np.pi, angle)
    kx = _skew(k)
    eye = np.broadcast_to(np.eye(3), kx.shape)
    return eye + np.sin(angle)[..., None, None] * kx + (1 - np.cos(angle))[..., None, None] * (kx @ kx)


def _frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) orthonormal frame with columns ``a``, ``b`` made orthogonal to ``a``, and ``a x b``."""
    x = _unit(a)
    y = _unit(b - np.sum(b * x, axis=-1, keepdims=True) * x)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def kabsch_rotation(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(B, 3, 3) rotation ``R`` minimising ``sum |R (s - mean s) - (t - mean t)|^2`` (proper, det +1).

    Args:
        source: (n, 3) or (B, n, 3) points.
        target: (B, n, 3) points.
    """
    t = np.asarray(target, dtype=np.float64)
    s = np.broadcast_to(np.asarray(source, dtype=np.float64), t.shape)
    s = s - s.mean(axis=-2, keepdims=True)
    t = t - t.mean(axis=-2, keepdims=True)
    h = np.einsum("bni,bnj->bij", s, t)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("bji,bkj->bik", vt, u)))
    fix = np.ones((t.shape[0], 3))
    fix[:, 2] = d
    return np.einsum("bji,bj,bkj->bik", vt, fix, u)


def limb_directions(joints: np.ndarray) -> np.ndarray:
    """(B, 4, 2, 3) unit directions of the upper and lower bone of each limb in :data:`LIMBS` order.

    Args:
        joints: (B, 17, 3) COCO-17 joints, metres.
    """
    j = np.asarray(joints, dtype=np.float64)
    out = []
    for limb in LIMBS:
        a, b, c = limb.coco
        out.append(np.stack([_unit(j[:, b] - j[:, a]), _unit(j[:, c] - j[:, b])], axis=1))
    return np.stack(out, axis=1)


def retarget(rest: RigRest, target_coco: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rest-to-posed rotation of every bone for a batch of target poses.

    Args:
        rest: the body's rest pose (world frame).
        target_coco: (B, 17, 3) COCO-17 motion frames, world metres.

    Returns:
        G: (B, J, 3, 3) rest -> posed rotation of each bone (world frame).
        root_head: (B, 3) position of the root bone's head that puts the rest
            torso centroid (hips and shoulders) on the motion's, metres.
    """
    tgt = np.asarray(target_coco, dtype=np.float64)
    if tgt.ndim != 3 or tgt.shape[1:] != (17, 3):
        raise ValueError(f"target_coco: expected (B, 17, 3), got {tgt.shape}")
    b = tgt.shape[0]
    nb = len(rest.bone_labels)
    torso_idx = list(_TORSO_COCO)
    g_root = kabsch_rotation(rest.coco_m[torso_idx], tgt[:, torso_idx])
    G = np.broadcast_to(g_root[:, None], (b, nb, 3, 3)).copy()
    rest_centroid = rest.coco_m[torso_idx].mean(axis=0)
    root_rest = rest.heads_m[rest.index("Hips")]
    root_head = tgt[:, torso_idx].mean(axis=1) - np.einsum("bij,j->bi", g_root, rest_centroid - root_rest)

    dirs = limb_directions(tgt)
    lo_deg, hi_deg = _STRAIGHT_DEG
    for k, limb in enumerate(LIMBS):
        iu, il, ie = rest.index(limb.upper), rest.index(limb.lower), rest.index(limb.end)
        upper_rest = rest.heads_m[il] - rest.heads_m[iu]
        lower_rest = rest.heads_m[ie] - rest.heads_m[il]
        hinge_rest = _unit(np.cross(upper_rest, np.asarray(limb.flexion)))
        upper_t, lower_t = dirs[:, k, 0], dirs[:, k, 1]
        # Hinge wanted: the plane of the motion's limb, or (nearly straight) the torso-carried one.
        bent = np.cross(upper_t, lower_t)
        bend_deg = np.degrees(np.arctan2(np.linalg.norm(bent, axis=-1), np.sum(upper_t * lower_t, axis=-1)))
        carried = np.einsum("bij,j->bi", g_root, hinge_rest)
        swing = rotation_between(np.einsum("bij,j->bi", g_root, upper_rest), upper_t)
        fallback = np.einsum("bij,bj->bi", swing, carried)
        w = np.clip((bend_deg - lo_deg) / (hi_deg - lo_deg), 0.0, 1.0)[:, None]
        hinge = _unit(w * _unit(bent) + (1 - w) * fallback)
        g_upper = _frame(upper_t, hinge) @ _frame(upper_rest, hinge_rest).T
        g_lower = rotation_between(np.einsum("bij,j->bi", g_upper, lower_rest), lower_t) @ g_upper
        G[:, iu] = g_upper
        G[:, il] = g_lower
        for name in limb.rigid:
            G[:, rest.index(name)] = g_lower
    return G, root_head
