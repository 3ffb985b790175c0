"""The MHP pipeline: motion -> posed anny mesh -> renders -> MediaPipe -> 2D-3D pair shards.

Per shard (random stream ``default_rng([seed, shard])``, so shards are
independent and a run resumes by skipping the shards already written):

1. ``poses_per_shard`` motion frames drawn uniformly from the CMU training
   subjects, each on a freshly drawn anny body shape (:mod:`.body`, :mod:`.posing`);
2. the body placed in the room and seen by ``views_per_pose`` cameras of the
   lifter's own scene sampler (:func:`rumpl_ros.synth.scene.sample_rig`), so the
   pairs share the training distribution of rigs;
3. per view, a square person crop around the projected body (clipped to the
   image, 25 % margin, pixels outside the image black, rendered at native
   resolution up to ``max_crop_px``), a Lambert render over a random background
   (:mod:`.raster`, :mod:`.appearance`), and MediaPipe on the crop (:mod:`.detector`);
4. the detection stored relative to the ground truth's projection (:mod:`.shards`).

Needs the ``mhp`` extra. Units: metres, pixels; world frame REP-103.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..skeleton import NUM_JOINTS
from ..synth.scene import SceneConfig, place_person, project_batch, sample_placement, sample_rig
from . import appearance, raster
from .shards import shard_path, write_shard

__all__ = ["GeneratorConfig", "ShardWorker", "generate", "pending_shards"]

log = logging.getLogger("rumpl.mhp")

#: Sign of the image-space area of anny's front faces (its winding is consistent; the camera's v axis points
#: down): back faces are culled, which halves the rasteriser's work without changing the image
#: (test/mhp/test_detect.py checks it).
BODY_FRONT_FACE_SIGN = -1

#: Body-part bones of each COCO-17 joint: a pixel showing one of them does not occlude the joint.
_OWN_BONES: tuple[tuple[str, ...], ...] = (
    *(("Head", "Neck1", "Neck"),) * 5,
    ("LeftShoulder", "LeftArm", "Spine1", "Neck"),
    ("RightShoulder", "RightArm", "Spine1", "Neck"),
    ("LeftArm", "LeftForeArm"),
    ("RightArm", "RightForeArm"),
    ("LeftForeArm", "LeftHand", "LThumb", "LeftFingerBase", "LeftHandFinger1"),
    ("RightForeArm", "RightHand", "RThumb", "RightFingerBase", "RightHandFinger1"),
    ("LHipJoint", "LeftUpLeg", "Hips", "LowerBack"),
    ("RHipJoint", "RightUpLeg", "Hips", "LowerBack"),
    ("LeftUpLeg", "LeftLeg"),
    ("RightUpLeg", "RightLeg"),
    ("LeftLeg", "LeftFoot", "LeftToeBase"),
    ("RightLeg", "RightFoot", "RightToeBase"),
)


@dataclass(frozen=True)
class GeneratorConfig:
    """What one MHP run renders.

    Attributes:
        seed: master seed (shard ``k`` draws from ``default_rng([seed, k])``).
        poses_per_shard: posed bodies per shard.
        views_per_pose: cameras per posed body (one rig from the scene sampler).
        subjects: CMU subjects the poses come from (default: the training split).
        target_fps: motion resampling rate before drawing frames.
        crop_margin: crop side = (1 + margin) x the larger side of the body's box.
        max_crop_px: crops larger than this are rendered downscaled to it.
        model_complexity: MediaPipe pose model (1 = full).
        min_detection_confidence: MediaPipe person-detector threshold.
        data_root: CMU mocap folder (None: the shared data folder).
        cache_dir: motion cache folder.
    """

    seed: int = 0
    poses_per_shard: int = 25
    views_per_pose: int = 4
    subjects: tuple[str, ...] | None = None
    target_fps: float = 30.0
    crop_margin: float = 0.25
    max_crop_px: int = 384
    model_complexity: int = 1
    min_detection_confidence: float = 0.5
    data_root: str | None = None
    cache_dir: str | None = ".cache/motion"


def pending_shards(out_dir: str | Path, num_shards: int) -> list[int]:
    """Shard indices in ``0..num_shards-1`` not yet written to ``out_dir``."""
    return [k for k in range(int(num_shards)) if not shard_path(out_dir, k).exists()]


def _motion_pool(cfg: GeneratorConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All frames of the chosen subjects: (F, 17, 3) joints, (F,) trial names, (F,) frame indices."""
    from ..datasets import shared_data_dir
    from ..synth import motion

    if cfg.data_root is not None:
        root = Path(cfg.data_root)
    else:
        shared = shared_data_dir()
        if shared is None:
            raise FileNotFoundError("shared data folder not found (set RUMPL_SHARED_DATA)")
        root = shared / "cmu_mocap"
    subjects = cfg.subjects if cfg.subjects is not None else motion.split_subjects().train
    trials = motion.load_cmu_corpus(root, subjects=subjects, target_fps=cfg.target_fps, cache_dir=cfg.cache_dir)
    joints = np.concatenate([m.joints_world_m for m in trials]).astype(np.float64)
    names = np.concatenate([np.full(len(m.joints_world_m), m.name) for m in trials])
    frames = np.concatenate([np.arange(len(m.joints_world_m), dtype=np.int32) for m in trials])
    return joints, names, frames


class ShardWorker:
    """Renders and detects shards; holds the body model, the detector and the motion pool (one per process)."""

    def __init__(self, cfg: GeneratorConfig, out_dir: str | Path, threads: int = 1) -> None:
        from .body import AnnyBody
        from .detector import MediaPipePose

        self.cfg = cfg
        self.out_dir = Path(out_dir)
        self.scene = SceneConfig()
        self.body = AnnyBody(threads=threads)
        self.detector = MediaPipePose(cfg.model_complexity, cfg.min_detection_confidence)
        self.pool, self.pool_trials, self.pool_frames = _motion_pool(cfg)
        labels = self.body.bone_labels
        own = np.zeros((NUM_JOINTS, len(labels)), dtype=bool)
        for j, bones in enumerate(_OWN_BONES):
            own[j, [labels.index(b) for b in bones]] = True
        self._own_bone = own
        self.meta = self._provenance()

    def _provenance(self) -> dict[str, Any]:
        import importlib.metadata as md

        versions = {}
        for pkg in ("anny", "mediapipe", "numpy", "torch"):
            try:
                versions[pkg] = md.version(pkg)
            except md.PackageNotFoundError:
                versions[pkg] = None
        cfg = asdict(self.cfg)
        return {"generator": "rumpl_ros.mhp", "config": cfg, "scene": asdict(self.scene), "versions": versions}

    def run(self, shard: int) -> dict[str, float]:
        """Render shard ``shard`` and write it; returns counts and timings."""
        t0 = time.perf_counter()
        arrays, stats = self.render_shard(shard)
        write_shard(shard_path(self.out_dir, shard), arrays, seed=self.cfg.seed, shard=shard, meta=self.meta)
        stats["seconds"] = time.perf_counter() - t0
        return stats

    def render_shard(self, shard: int) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        """The arrays of one shard (see :mod:`.shards`) and counts, without writing."""
        from .body import sample_phenotypes

        cfg = self.cfg
        rng = np.random.default_rng([cfg.seed, shard])
        p, v = cfg.poses_per_shard, cfg.views_per_pose
        pick = rng.integers(0, len(self.pool), size=p)
        phen = sample_phenotypes(rng, p)
        verts, coco = [], []
        for k in range(p):
            posed = self.body.pose(phen[k], self.pool[pick[k]][None])
            verts.append(posed.vertices_m[0])
            coco.append(posed.coco_m[0])
        verts_a, coco_a = np.stack(verts), np.stack(coco)
        nj = NUM_JOINTS
        yaw, offset = sample_placement(rng, self.scene, p)
        placed = place_person(np.concatenate([coco_a, verts_a], axis=1), yaw, offset)
        coco_a, verts_a = placed[:, :nj], placed[:, nj:]
        rig = sample_rig(rng, self.scene, np.full(p, v), coco_a.mean(axis=1))
        px_true, _ = project_batch(rig, coco_a)
        n = p * v
        out: dict[str, np.ndarray] = {
            "joints_world": coco_a.astype(np.float32),
            "phenotype": phen.astype(np.float16),
            "trial": self.pool_trials[pick].astype("U8"),
            "frame": self.pool_frames[pick].astype(np.int32),
            "pose_index": np.repeat(np.arange(p, dtype=np.int32), v),
            "K4": np.stack(
                [rig.K[..., 0, 0], rig.K[..., 1, 1], rig.K[..., 0, 2], rig.K[..., 1, 2]], axis=-1
            ).reshape(n, 4).astype(np.float32),
            "R": rig.R.reshape(n, 3, 3).astype(np.float32),
            "t": rig.t.reshape(n, 3).astype(np.float32),
            "image_wh": rig.image_wh.reshape(n, 2).astype(np.int16),
            "detected": np.zeros(n, dtype=bool),
            "in_image": np.zeros(n, dtype=bool),
            "residual_px": np.full((n, nj, 2), np.nan, dtype=np.float16),
            "confidence": np.zeros((n, nj), dtype=np.float16),
            "mesh_occluded": np.zeros(n, dtype=np.uint32),
            "crop": np.zeros((n, 3), dtype=np.float32),
        }
        normals_world = [raster.vertex_normals(verts_a[k], self.body.faces) for k in range(p)]
        t_render = t_detect = 0.0
        for k in range(p):
            for c in range(v):
                i = k * v + c
                t1 = time.perf_counter()
                view = self._render_view(rng, rig, k, c, verts_a[k], normals_world[k], coco_a[k])
                t2 = time.perf_counter()
                t_render += t2 - t1
                if view is None:
                    continue
                crop_img, origin, scale, crop_box, occluded_bits = view
                out["in_image"][i] = True
                out["crop"][i] = crop_box
                out["mesh_occluded"][i] = occluded_bits
                det = self.detector.detect(crop_img, origin, scale)
                t_detect += time.perf_counter() - t2
                if det is None:
                    continue
                out["detected"][i] = True
                out["residual_px"][i] = (det.pixels - px_true[k, c]).astype(np.float16)
                out["confidence"][i] = det.confidence.astype(np.float16)
        stats = {
            "views": float(n),
            "in_image": float(out["in_image"].sum()),
            "detected": float(out["detected"].sum()),
            "render_s": t_render,
            "detect_s": t_detect,
        }
        return out, stats

    def _render_view(
        self,
        rng: np.random.Generator,
        rig: Any,
        k: int,
        c: int,
        verts: np.ndarray,
        normals: np.ndarray,
        joints: np.ndarray,
    ) -> tuple[np.ndarray, tuple[float, float], float, np.ndarray, int] | None:
        """Crop, render and occlusion bits of one view; None when no part of the body is in the image."""
        cfg = self.cfg
        R, t, K = rig.R[k, c], rig.t[k, c], rig.K[k, c]
        w_img, h_img = (int(x) for x in rig.image_wh[k, c])
        vc = verts @ R.T + t
        px, _ = raster.project_vertices(vc, K)
        ok = np.isfinite(px[:, 0])
        u, vv = px[ok, 0], px[ok, 1]
        inside = (u >= -0.5) & (u <= w_img - 0.5) & (vv >= -0.5) & (vv <= h_img - 0.5)
        if not inside.any():
            return None
        # The person box a detector would give: the body's extent within the image.
        u0, u1 = max(u.min(), -0.5), min(u.max(), w_img - 0.5)
        v0, v1 = max(vv.min(), -0.5), min(vv.max(), h_img - 0.5)
        side = (1.0 + cfg.crop_margin) * max(u1 - u0, v1 - v0, 8.0)
        scale = min(1.0, cfg.max_crop_px / side)
        size = max(16, int(np.ceil(side * scale)))
        origin = (0.5 * (u0 + u1) - 0.5 * side, 0.5 * (v0 + v1) - 0.5 * side)
        # Crop intrinsics: crop pixel (i, j) centre = full-image (origin + (i, j) / scale).
        kc = K.copy()
        kc[0] *= scale
        kc[1] *= scale
        kc[0, 2] -= origin[0] * scale
        kc[1, 2] -= origin[1] * scale
        cpx, cdepth = raster.project_vertices(vc, kc)
        frags = raster.rasterize(cpx, cdepth, self.body.faces, size, size, cull=BODY_FRONT_FACE_SIGN)
        app = appearance.sample_appearance(rng)
        bg = appearance.background(app, rng, size, size)
        albedo = appearance.vertex_albedo(app, self.body.dominant_bone, self.body.bone_labels)
        img = raster.shade_lambert(frags, self.body.faces, normals @ R.T, albedo, app.light_dir_cam, bg, app.ambient)
        if app.noise_std > 0:
            noisy = img.astype(np.float32) + rng.normal(0.0, app.noise_std, img.shape).astype(np.float32)
            img = np.clip(noisy + 0.5, 0, 255).astype(np.uint8)
        # Outside the image the crop is padding (black), as a crop at the border of a real frame.
        cols = origin[0] + np.arange(size) / scale
        rows = origin[1] + np.arange(size) / scale
        img[:, (cols < -0.5) | (cols > w_img - 0.5)] = 0
        img[(rows < -0.5) | (rows > h_img - 0.5)] = 0
        bits = self._occlusion_bits(frags, joints @ R.T + t, kc, size)
        return img, origin, scale, np.array([origin[0], origin[1], side], dtype=np.float32), bits

    def _occlusion_bits(self, frags: raster.Fragments, joints_cam: np.ndarray, kc: np.ndarray, size: int) -> int:
        """Bit j set when joint j's crop pixel shows, nearer than the joint, a body part not its own."""
        jp, jz = raster.project_vertices(joints_cam, kc)
        bits = 0
        for j in range(NUM_JOINTS):
            if not np.isfinite(jp[j, 0]):
                continue
            col, row = round(float(jp[j, 0])), round(float(jp[j, 1]))
            if not (0 <= col < size and 0 <= row < size):
                continue
            f = frags.face[row, col]
            if f < 0:
                continue
            vert = self.body.faces[f, int(np.argmax(frags.bary[row, col]))]
            bone = self.body.dominant_bone[vert]
            if not self._own_bone[j, bone] and frags.depth[row, col] < jz[j]:
                bits |= 1 << j
        return bits


_WORKER: ShardWorker | None = None


def _init_worker(cfg: GeneratorConfig, out_dir: str) -> None:
    global _WORKER
    logging.getLogger("anny").setLevel(logging.WARNING)
    _WORKER = ShardWorker(cfg, out_dir, threads=1)


def _run_in_worker(shard: int) -> dict[str, float]:
    assert _WORKER is not None
    return _WORKER.run(shard)


def generate(
    cfg: GeneratorConfig, out_dir: str | Path, num_shards: int, *, workers: int = 1, progress: bool = True
) -> dict[str, float]:
    """Render the missing shards ``0..num_shards-1`` into ``out_dir`` (resumable).

    Args:
        cfg: what to render.
        out_dir: shard folder.
        num_shards: total shards wanted (those present are skipped).
        workers: processes (each holds its own model and detector; 1 = this process).
        progress: show a tqdm bar over views.

    Returns:
        totals over the shards rendered now: views, in_image, detected, seconds, render_s, detect_s.
    """
    from tqdm import tqdm

    from .extra import require_mhp_extra

    require_mhp_extra()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = pending_shards(out, num_shards)
    totals = {"shards": 0.0, "views": 0.0, "in_image": 0.0, "detected": 0.0, "render_s": 0.0, "detect_s": 0.0}
    if not todo:
        log.info("all %d shards present in %s", num_shards, out)
        return totals
    views_per_shard = cfg.poses_per_shard * cfg.views_per_pose
    bar = tqdm(total=len(todo) * views_per_shard, unit="view", disable=not progress, desc="mhp")
    t0 = time.perf_counter()

    def account(stats: dict[str, float]) -> None:
        totals["shards"] += 1
        for key in ("views", "in_image", "detected", "render_s", "detect_s"):
            totals[key] += stats[key]
        bar.update(int(stats["views"]))
        bar.set_postfix(detected=f"{totals['detected'] / max(totals['in_image'], 1):.1%}")

    try:
        if workers <= 1:
            worker = ShardWorker(cfg, out, threads=1)
            for shard in todo:
                account(worker.run(shard))
        else:
            import multiprocessing as mp

            ctx = mp.get_context("spawn")
            with ctx.Pool(int(workers), initializer=_init_worker, initargs=(cfg, str(out))) as pool:
                for stats in pool.imap_unordered(_run_in_worker, todo):
                    account(stats)
    finally:
        bar.close()
    totals["seconds"] = time.perf_counter() - t0
    return totals
