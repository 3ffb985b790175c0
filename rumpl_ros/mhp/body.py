"""The anny body (``cmu_mb`` rig): shapes, posing from COCO-17 motion, COCO-17 ground truth.

Needs the ``mhp`` extra (anny, torch). anny's own frame is z up with the body
facing -y and its left on +x; everything here is converted to the project's
world frame (REP-103: x forward, y left, z up, metres) with :data:`ANNY_TO_WORLD`.
The COCO-17 ground truth is anny's vertex regressor (``anny/data/keypoints/coco.pth``,
linear in the vertices), the same definition as the 2D the detector is asked for.

The first ``Anny(rig="cmu_mb")`` on a machine builds anny's cache (about 2
minutes on one core, under ``$ANNY_CACHE_DIR`` or ``~/.cache/anny``), from files
inside the wheel: no download.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .extra import require_mhp_extra
from .posing import RigRest, retarget

__all__ = ["ANNY_TO_WORLD", "PHENOTYPE_RANGES", "AnnyBody", "PosedBodies", "sample_phenotypes"]

#: anny (x left, y backward, z up) -> world (x forward, y left, z up): ``p_w = ANNY_TO_WORLD @ p_anny``.
ANNY_TO_WORLD: np.ndarray = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
ANNY_TO_WORLD.setflags(write=False)

#: Uniform ranges of anny's phenotype parameters (all in [0, 1]; MakeHuman semantics:
#: gender 0 female .. 1 male, age 0.5 = 25 years .. 1 = 90 years, the rest around 0.5 average).
PHENOTYPE_RANGES: dict[str, tuple[float, float]] = {
    "gender": (0.0, 1.0),
    "age": (0.5, 0.9),
    "muscle": (0.2, 0.8),
    "weight": (0.2, 0.8),
    "height": (0.25, 0.85),
    "proportions": (0.3, 0.7),
}


def sample_phenotypes(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 6) phenotype vectors in :data:`PHENOTYPE_RANGES` order (varied adult body shapes)."""
    lo = np.array([r[0] for r in PHENOTYPE_RANGES.values()])
    hi = np.array([r[1] for r in PHENOTYPE_RANGES.values()])
    return lo + (hi - lo) * rng.random((n, len(lo)))


class PosedBodies(NamedTuple):
    """A batch of posed meshes in the world frame.

    Attributes:
        vertices_m: (B, N, 3) float64 vertices, world metres, lowest vertex on the floor (z = 0).
        coco_m: (B, 17, 3) float64 COCO-17 keypoints from the regressor, world metres.
        bone_heads_m: (B, J, 3) posed bone heads of the rig, world metres.
    """

    vertices_m: np.ndarray
    coco_m: np.ndarray
    bone_heads_m: np.ndarray


class AnnyBody:
    """anny's full-body model with the CMU MotionBuilder rig and its COCO regressor.

    Args:
        threads: torch intra-op threads (1 for one process per core).
    """

    def __init__(self, threads: int = 1) -> None:
        require_mhp_extra()
        import anny
        import torch

        torch.set_num_threads(max(1, int(threads)))
        self._torch = torch
        self.model = anny.Anny(rig="cmu_mb")
        self.bone_labels: tuple[str, ...] = tuple(self.model.bone_labels)
        regressor = anny.KeypointsRegressor.coco(self.model)
        #: (17, N) regression weights of COCO-17 (the regressor's first 17 labels are COCO in order).
        self.coco_weights = regressor.regression_weights[:17].detach().cpu().numpy().astype(np.float64)
        if tuple(regressor.labels[:17])[:2] != ("nose", "left_eye"):
            raise RuntimeError(f"unexpected anny COCO regressor labels {regressor.labels[:17]}")
        self.faces = self.model.get_triangular_faces().detach().cpu().numpy().astype(np.int64)
        weights = self.model.vertex_bone_weights.detach().cpu().numpy()
        indices = self.model.vertex_bone_indices.detach().cpu().numpy()
        #: (N,) the bone with the largest skinning weight of each vertex.
        self.dominant_bone = indices[np.arange(len(indices)), np.argmax(weights, axis=1)]

    @property
    def phenotype_labels(self) -> tuple[str, ...]:
        return tuple(self.model.phenotype_labels)

    def _phenotype_kwargs(self, phenotypes: np.ndarray) -> dict:
        p = np.atleast_2d(np.asarray(phenotypes, dtype=np.float64))
        labels = self.phenotype_labels
        if p.shape[1] != len(labels):
            raise ValueError(f"phenotypes: expected (B, {len(labels)}) for {labels}, got {p.shape}")
        return {k: self._torch.tensor(p[:, i]) for i, k in enumerate(labels)}

    def rest(self, phenotype: np.ndarray) -> RigRest:
        """Rest pose of one body shape in the world frame (bone heads and regressor keypoints)."""
        return self._rest(phenotype)[0]

    def _rest(self, phenotype: np.ndarray) -> tuple[RigRest, np.ndarray]:
        """The rest pose and the (J, 3, 3) rest bone orientations in anny's frame."""
        torch = self._torch
        with torch.no_grad():
            out = self.model(phenotype_kwargs=self._phenotype_kwargs(phenotype))
        verts = out["vertices"][0].cpu().numpy() @ ANNY_TO_WORLD.T
        heads = out["rest_bone_heads"][0].cpu().numpy() @ ANNY_TO_WORLD.T
        rest_rot = out["rest_bone_poses"][0, :, :3, :3].cpu().numpy()
        return RigRest(self.bone_labels, heads, self.coco_weights @ verts), rest_rot

    def pose(self, phenotype: np.ndarray, target_coco: np.ndarray) -> PosedBodies:
        """Pose one body shape to a batch of COCO-17 motion frames (see :mod:`.posing`).

        Args:
            phenotype: (6,) phenotype vector (:func:`sample_phenotypes`).
            target_coco: (B, 17, 3) motion frames, world metres.
        """
        torch = self._torch
        tgt = np.asarray(target_coco, dtype=np.float64)
        rest, rest_rot = self._rest(phenotype)
        G, root_head = retarget(rest, tgt)
        b = tgt.shape[0]
        a2w = ANNY_TO_WORLD
        # World-orient parameterisation: D_c = G_c(anny) @ R_c(rest), root translation = its head.
        g_anny = np.einsum("ji,bnjk,kl->bnil", a2w, G, a2w)
        deltas = np.zeros((b, len(self.bone_labels), 4, 4))
        deltas[..., :3, :3] = g_anny @ rest_rot
        deltas[..., 3, 3] = 1.0
        deltas[:, 0, :3, 3] = root_head @ a2w  # world -> anny: a2w^T p
        pheno = np.broadcast_to(np.asarray(phenotype, dtype=np.float64), (b, len(self.phenotype_labels)))
        with torch.no_grad():
            out = self.model(
                pose_parameters=torch.as_tensor(deltas),
                phenotype_kwargs=self._phenotype_kwargs(pheno),
                pose_parameterization="world-orient",
            )
        verts = out["vertices"].cpu().numpy() @ a2w.T
        heads = out["bone_poses"][..., :3, 3].cpu().numpy() @ a2w.T
        floor = verts[..., 2].min(axis=1)
        verts[..., 2] -= floor[:, None]
        heads[..., 2] -= floor[:, None]
        coco = np.einsum("kn,bnd->bkd", self.coco_weights, verts)
        return PosedBodies(verts, coco, heads)
