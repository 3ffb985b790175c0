"""CMU motion capture -> COCO-17 3D keypoints in the project's world frame.

World frame (REP-103): metres, right-handed, z up. The mocap sources are Y-up with the rest
pose facing +Z and the subject's left on +X. The mapping used everywhere is the cyclic
permutation ``(X_w, Y_w, Z_w) = (Z_src, X_src, Y_src)`` (a proper rotation, det +1), so a
subject in rest pose faces +x_w with their left on +y_w, as REP-103's body frame.

Face joints (nose, eyes, ears) do not exist in CMU; they come from fixed offsets in the head
frame, ``p = p_head + R_head · s · o`` (see ``FACE_OFFSETS_M`` and docs/motion-data.md), with
``s`` the subject's size relative to the average CMU subject. The iClone rig has eyes; its head
frame is built from geometry (eye line and head joint).

Entry points: :func:`load_motion` (one file), :func:`load_cmu_corpus` (the whole folder,
resampled and optionally cached) and :func:`split_subjects` (subject-wise train/val/test).
"""

from __future__ import annotations

import hashlib
import os
import re
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..datasets import shared_data_dir
from ..skeleton import NUM_JOINTS, joint_index
from .asf_amc import AsfSkeleton, amc_forward_kinematics, read_amc, read_asf
from .bvh import BvhData, bvh_forward_kinematics, read_bvh
from .kinematics import MotionFormatError

__all__ = [
    "DEFAULT_CMU_ROOT",
    "FACE_OFFSETS_M",
    "SOURCE_TO_WORLD",
    "Motion",
    "MotionFormatError",
    "SubjectSplit",
    "frames_per_subject",
    "load_cmu_corpus",
    "load_motion",
    "resample_motion",
    "split_subjects",
]

#: Default location of the CMU data (``cmu_mocap/`` of the shared data folder).


def _default_cmu_root() -> Path:
    """``$RUMPL_CMU_ROOT``, else ``cmu_mocap`` in the shared data folder (``$RUMPL_SHARED_DATA``, see
    :func:`rumpl_ros.datasets.shared_data_dir`); a path that does not exist when neither is found."""
    env = os.environ.get("RUMPL_CMU_ROOT")
    if env:
        return Path(env).expanduser()
    shared = shared_data_dir()
    if shared is None:  # keep the path that was looked for, so messages can name it
        shared = Path(os.environ.get("RUMPL_SHARED_DATA") or "/work/shared/data")
    return shared / "cmu_mocap"


DEFAULT_CMU_ROOT = _default_cmu_root()

#: Source (Y up, rest facing +Z, left +X) -> world (REP-103, z up): ``p_w = SOURCE_TO_WORLD @ p_src``.
SOURCE_TO_WORLD: np.ndarray = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
SOURCE_TO_WORLD.setflags(write=False)

#: Face joints relative to the CMU head joint (head bone start), metres, in rest-pose source
#: axes (x = subject's left, y = up, z = forward). From shared/data/README.md, for an average
#: CMU subject; scaled by the subject's size at use.
FACE_OFFSETS_M: dict[str, tuple[float, float, float]] = {
    "nose": (0.00, -0.02, 0.11),
    "left_eye": (0.03, 0.01, 0.09),
    "right_eye": (-0.03, 0.01, 0.09),
    "left_ear": (0.07, -0.04, -0.01),
    "right_ear": (-0.07, -0.04, -0.01),
}

#: ``leg + trunk`` (hip->knee->ankle plus hip centre->shoulder centre, metres) of the average
#: CMU subject here (median of the six ASF subjects); the face offsets are scaled by
#: ``(leg + trunk) / SIZE_REFERENCE_M``, clipped to ``SIZE_SCALE_RANGE``.
SIZE_REFERENCE_M = 1.36
SIZE_SCALE_RANGE = (0.8, 1.25)

#: Forward shift from an iClone eyeball centre to the visible eye (COCO eye keypoint), metres.
ICLONE_EYE_SURFACE_M = 0.01
#: ``eye midpoint - CC_Base_Head`` in the avatar's T-pose (07_03 frame 0), rest-pose source axes, cm.
#: Together with the eye line this fixes the head frame of the iClone rig.
ICLONE_TPOSE_EYE_FROM_HEAD_CM = (0.0, 8.19, 8.22)

_SOURCE_PRIORITY = ("asf_amc", "bvh_cgspeed_mb", "bvh_cgspeed_max", "bvh_iclone_ccbase")
_CACHE_VERSION = 1
_TRIAL_RE = re.compile(r"^(\d+)_(\d+)$")


class Motion(NamedTuple):
    """One mocap trial as COCO-17 keypoints.

    Attributes:
        joints_world_m: ``(F, 17, 3)`` float32 COCO-17 joints, world frame (REP-103, z up), metres.
        fps: frames per second of ``joints_world_m``.
        subject: CMU subject id as in the file name, e.g. ``"01"``, ``"131"``.
        trial: trial id, e.g. ``"01"``.
        source: ``"asf_amc"``, ``"bvh_cgspeed_mb"``, ``"bvh_cgspeed_max"`` or ``"bvh_iclone_ccbase"``.
    """

    joints_world_m: np.ndarray
    fps: float
    subject: str
    trial: str
    source: str

    @property
    def name(self) -> str:
        """``"SS_TT"``."""
        return f"{self.subject}_{self.trial}"


class _Rig(NamedTuple):
    body: dict[str, str]  # COCO joint name -> source joint name
    head: str  # joint whose position is the CMU head joint (unused for iClone)
    head_rotation: str  # joint whose world rotation is the head frame (CMU rigs)


_BODY_COCO = tuple(
    f"{side}_{part}" for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle") for side in ("left", "right")
)


def _body(names: str) -> dict[str, str]:
    """Map ``_BODY_COCO`` to the whitespace-separated source names, in that order."""
    return dict(zip(_BODY_COCO, names.split(), strict=True))


_RIGS: dict[str, _Rig] = {
    "asf_amc": _Rig(
        _body("lclavicle rclavicle lhumerus rhumerus lradius rradius lhipjoint rhipjoint lfemur rfemur ltibia rtibia"),
        head="upperneck",
        head_rotation="head",
    ),
    "bvh_cgspeed_mb": _Rig(
        _body(
            "LeftArm RightArm LeftForeArm RightForeArm LeftHand RightHand "
            "LeftUpLeg RightUpLeg LeftLeg RightLeg LeftFoot RightFoot"
        ),
        head="Head",
        head_rotation="Head",
    ),
    "bvh_cgspeed_max": _Rig(
        _body(
            "LeftShoulder RightShoulder LeftElbow RightElbow LeftWrist RightWrist "
            "LeftHip RightHip LeftKnee RightKnee LeftAnkle RightAnkle"
        ),
        head="Head",
        head_rotation="Head",
    ),
    "bvh_iclone_ccbase": _Rig(
        _body(
            "CC_Base_L_Upperarm CC_Base_R_Upperarm CC_Base_L_Forearm CC_Base_R_Forearm CC_Base_L_Hand CC_Base_R_Hand "
            "CC_Base_L_Thigh CC_Base_R_Thigh CC_Base_L_Calf CC_Base_R_Calf CC_Base_L_Foot CC_Base_R_Foot"
        ),
        head="CC_Base_Head",
        head_rotation="CC_Base_Head",
    ),
}

#: Upper-spine joint of the cgspeed BVH conversions whose zero-offset children lost the thorax.
_CGSPEED_UPPER_SPINE = {"bvh_cgspeed_mb": "Spine1", "bvh_cgspeed_max": "Chest2"}
#: iClone trials whose frame 0 is an added T-pose (shared/data/README.md).
_ICLONE_TPOSE_TRIALS = frozenset(f"07_{t:02d}" for t in range(3, 13))


# --------------------------------------------------------------------------- geometry helpers


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _size_scale(coco_m: np.ndarray) -> float:
    """Subject size relative to the average CMU subject, from body joints ``(F, 17, 3)`` (metres)."""
    j = {n: coco_m[:, joint_index(n)] for n in _BODY_COCO}
    leg = 0.0
    for side in ("left", "right"):
        leg = leg + 0.5 * np.linalg.norm(j[f"{side}_hip"] - j[f"{side}_knee"], axis=-1)
        leg = leg + 0.5 * np.linalg.norm(j[f"{side}_knee"] - j[f"{side}_ankle"], axis=-1)
    hips = 0.5 * (j["left_hip"] + j["right_hip"])
    shoulders = 0.5 * (j["left_shoulder"] + j["right_shoulder"])
    size = float(np.median(leg + np.linalg.norm(shoulders - hips, axis=-1)))
    return float(np.clip(size / SIZE_REFERENCE_M, *SIZE_SCALE_RANGE))


def _fill_body(rig: _Rig, names: Sequence[str], positions: np.ndarray) -> np.ndarray:
    out = np.full((positions.shape[0], NUM_JOINTS, 3), np.nan)
    index = {n: i for i, n in enumerate(names)}
    for coco, src in rig.body.items():
        out[:, joint_index(coco)] = positions[:, index[src]]
    return out


def _cmu_coco(
    rig: _Rig, names: Sequence[str], positions: np.ndarray, rotations: np.ndarray, unit_m: float
) -> np.ndarray:
    """COCO-17 in source axes (metres) for the CMU skeleton (ASF or cgspeed BVH)."""
    index = {n: i for i, n in enumerate(names)}
    coco = _fill_body(rig, names, positions * unit_m)
    scale = _size_scale(coco)
    head = positions[:, index[rig.head]] * unit_m
    r_head = rotations[:, index[rig.head_rotation]]
    for name, offset in FACE_OFFSETS_M.items():
        coco[:, joint_index(name)] = head + scale * (r_head @ np.asarray(offset))
    return coco


def _iclone_head_frame(left_eye: np.ndarray, right_eye: np.ndarray, head: np.ndarray) -> np.ndarray:
    """Head rotation ``(F, 3, 3)`` (rest-pose axes -> source world) from iClone geometry.

    The frame is (eye line, eye-midpoint-from-head direction made orthogonal to it, their cross
    product); the same frame in the avatar's T-pose is mapped to the identity.
    """
    x = _normalize(left_eye - right_eye)
    v = 0.5 * (left_eye + right_eye) - head
    a = _normalize(v - np.sum(v * x, axis=-1, keepdims=True) * x)
    b = np.cross(x, a)
    current = np.stack([x, a, b], axis=-1)  # columns
    v0 = np.asarray(ICLONE_TPOSE_EYE_FROM_HEAD_CM, dtype=np.float64)
    x0 = np.array([1.0, 0.0, 0.0])
    a0 = _normalize(v0 - v0.dot(x0) * x0)
    rest = np.stack([x0, a0, np.cross(x0, a0)], axis=-1)
    return current @ rest.T


def _iclone_coco(rig: _Rig, names: Sequence[str], positions: np.ndarray) -> np.ndarray:
    index = {n: i for i, n in enumerate(names)}
    pos_m = positions * 0.01
    coco = _fill_body(rig, names, pos_m)
    scale = _size_scale(coco)
    left_eye = pos_m[:, index["CC_Base_L_Eye"]]
    right_eye = pos_m[:, index["CC_Base_R_Eye"]]
    r_head = _iclone_head_frame(left_eye, right_eye, pos_m[:, index[rig.head]])
    forward = r_head[:, :, 2]
    coco[:, joint_index("left_eye")] = left_eye + ICLONE_EYE_SURFACE_M * forward
    coco[:, joint_index("right_eye")] = right_eye + ICLONE_EYE_SURFACE_M * forward
    eye_mid_nominal = 0.5 * (np.asarray(FACE_OFFSETS_M["left_eye"]) + np.asarray(FACE_OFFSETS_M["right_eye"]))
    eye_mid = 0.5 * (left_eye + right_eye)
    for name in ("nose", "left_ear", "right_ear"):
        rel = np.asarray(FACE_OFFSETS_M[name]) - eye_mid_nominal
        coco[:, joint_index(name)] = eye_mid + scale * (r_head @ rel)
    return coco


def _to_world(coco_src_m: np.ndarray) -> np.ndarray:
    return (coco_src_m @ SOURCE_TO_WORLD.T).astype(np.float32)


# --------------------------------------------------------------------------- per-format loaders


def _nominal_fps(frame_time_s: float) -> float:
    fps = 1.0 / frame_time_s
    return float(round(fps)) if abs(fps - round(fps)) < 0.01 * fps else fps


def _bvh_rig(path: Path, data: BvhData) -> str:
    names = set(data.tree.names)
    if "CC_Base_Hip" in names:
        return "bvh_iclone_ccbase"
    if "LeftUpLeg" in names and "Spine1" in names:
        return "bvh_cgspeed_mb"
    if "LeftHip" in names and "Chest2" in names:
        return "bvh_cgspeed_max"
    raise MotionFormatError(f"{path}: unknown BVH rig (not CMU MotionBuilder, 3dsMax or iClone CC_Base)")


def _restore_cgspeed_thorax(data: BvhData, spine_joint: str) -> BvhData:
    """Give the zero-offset children of the upper spine the thorax length back.

    The cgspeed conversions drop the ASF ``thorax`` bone: neck and clavicles start at the
    ``Spine1``/``Chest2`` origin, which lowers the whole upper body by one thorax length
    (0.117 m for subject 01, checked against 01_01.amc). The thorax is close in length and
    direction to the bone below it, so that bone's offset is used for it (about 1 cm error).
    """
    spine = data.tree.index(spine_joint)
    offsets = data.offsets.copy()
    for j, parent in enumerate(data.tree.parents):
        if parent == spine and np.linalg.norm(offsets[j]) < 1e-9:
            offsets[j] = data.offsets[spine]
    return data._replace(offsets=offsets)


def _first_frame_is_extra(data: BvhData, rig: str) -> bool:
    """An added rest/T-pose first frame: a near-all-zero rotation row, or a root jump > 0.3 m."""
    if data.num_frames < 2:
        return False
    rot_cols = [
        data.channel_start[j] + k
        for j, chans in enumerate(data.channels)
        for k, c in enumerate(chans)
        if c.endswith("rotation")
    ]
    row = data.motion[0, rot_cols]
    if np.mean(np.abs(row) < 1e-9) > 0.5:
        return True
    unit_m = 0.01 if rig == "bvh_iclone_ccbase" else 0.0254 / 0.45
    root = [data.channel_start[0] + k for k, c in enumerate(data.channels[0]) if c.endswith("position")]
    if len(root) == 3:
        jump = np.linalg.norm(data.motion[1, root] - data.motion[0, root]) * unit_m
        return bool(jump > 0.3)
    return False


def _subject_trial(path: Path) -> tuple[str, str]:
    match = _TRIAL_RE.match(path.stem)
    if match is None:
        raise MotionFormatError(f"{path}: file name is not SS_TT")
    return match.group(1), match.group(2)


def _load_bvh(path: Path) -> Motion:
    data = read_bvh(path)
    rig_name = _bvh_rig(path, data)
    rig = _RIGS[rig_name]
    subject, trial = _subject_trial(path)
    known_tpose = rig_name == "bvh_iclone_ccbase" and f"{subject}_{trial}" in _ICLONE_TPOSE_TRIALS
    frames = slice(1, None) if known_tpose or _first_frame_is_extra(data, rig_name) else None
    if rig_name in _CGSPEED_UPPER_SPINE:
        data = _restore_cgspeed_thorax(data, _CGSPEED_UPPER_SPINE[rig_name])
    positions, rotations = bvh_forward_kinematics(data, frames)
    if rig_name == "bvh_iclone_ccbase":
        coco = _iclone_coco(rig, data.tree.names, positions)
    else:
        coco = _cmu_coco(rig, data.tree.names, positions, rotations, 0.0254 / 0.45)
    return Motion(_to_world(coco), _nominal_fps(data.frame_time_s), subject, trial, rig_name)


def _load_amc(path: Path, skeleton: AsfSkeleton | None = None, fps: float = 120.0) -> Motion:
    subject, trial = _subject_trial(path)
    if skeleton is None:
        skeleton = read_asf(path.with_name(f"{subject}.asf"))
    positions, rotations = amc_forward_kinematics(skeleton, read_amc(path, skeleton))
    coco = _cmu_coco(_RIGS["asf_amc"], skeleton.tree.names, positions, rotations, skeleton.length_unit_m)
    return Motion(_to_world(coco), fps, subject, trial, "asf_amc")


def load_motion(path: str | Path, *, amc_fps: float = 120.0) -> Motion:
    """Load one trial (``SS_TT.amc`` with ``SS.asf`` beside it, or ``SS_TT.bvh``) at its own rate.

    The BVH rig (CMU MotionBuilder, CMU 3dsMax, iClone CC_Base) is recognised from its joint
    names. Added first frames (cgspeed rest pose, iClone T-pose of 07_03..07_12) are dropped.

    Args:
        path: the ``.amc`` or ``.bvh`` file.
        amc_fps: frame rate of AMC files (they do not store one; all CMU trials here are 120).

    Returns:
        the trial as COCO-17 world keypoints (metres, z up).

    Raises:
        MotionFormatError: unparseable file or unknown rig (message names the file).
        OSError: unreadable file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".amc":
        return _load_amc(path, fps=amc_fps)
    if suffix == ".bvh":
        return _load_bvh(path)
    raise MotionFormatError(f"{path}: not an .amc or .bvh file")


# --------------------------------------------------------------------------- corpus


def resample_motion(motion: Motion, target_fps: float | None) -> Motion:
    """Subsample to about ``target_fps`` (never upsamples).

    An integer rate ratio (120 -> 30, 60 -> 30) keeps every ``k``-th frame; otherwise the
    nearest frame to each target time is taken. The returned ``fps`` is the exact new rate.
    """
    if target_fps is None or target_fps >= motion.fps:
        return motion
    ratio = motion.fps / target_fps
    if abs(ratio - round(ratio)) < 1e-6:
        step = round(ratio)
        return motion._replace(joints_world_m=motion.joints_world_m[::step], fps=motion.fps / step)
    num = len(motion.joints_world_m)
    times = np.arange(0.0, num / motion.fps, 1.0 / target_fps)
    idx = np.minimum(np.rint(times * motion.fps).astype(np.int64), num - 1)
    return motion._replace(joints_world_m=motion.joints_world_m[idx], fps=float(target_fps))


def _corpus_files(root: Path) -> list[tuple[str, Path]]:
    """``(source folder, path)`` of every trial file under ``root``, one per (subject, trial)."""
    found: dict[tuple[str, str], tuple[int, str, Path]] = {}
    for folder in _SOURCE_PRIORITY:
        pattern = "*/*.amc" if folder == "asf_amc" else "*/*.bvh"
        for path in sorted((root / folder).glob(pattern)):
            if _TRIAL_RE.match(path.stem) is None:
                continue
            subject, trial = _subject_trial(path)
            key = (f"{int(subject):02d}", trial)
            rank = _SOURCE_PRIORITY.index(folder)
            if key not in found or rank < found[key][0]:
                found[key] = (rank, folder, path)
    return [(folder, path) for _rank, folder, path in sorted(found.values(), key=lambda v: str(v[2]))]


def _cache_path(cache_dir: Path, path: Path, target_fps: float | None) -> Path:
    stat = path.stat()
    key = f"{_CACHE_VERSION}|{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{target_fps}"
    if path.suffix.lower() == ".amc":
        asf = path.with_name(f"{path.stem.split('_')[0]}.asf")
        if asf.exists():
            a = asf.stat()
            key += f"|{a.st_size}|{a.st_mtime_ns}"
    digest = hashlib.sha1(key.encode()).hexdigest()[:16]
    return cache_dir / f"{path.stem}_{digest}.npz"


def _read_cache(path: Path) -> Motion | None:
    try:
        with np.load(path, allow_pickle=False) as npz:
            return Motion(
                joints_world_m=npz["joints_world_m"],
                fps=float(npz["fps"]),
                subject=str(npz["subject"]),
                trial=str(npz["trial"]),
                source=str(npz["source"]),
            )
    except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile):
        return None  # unreadable or stale entry: rebuilt and overwritten by the caller


def _write_cache(path: Path, motion: Motion) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
    np.savez(
        tmp,
        joints_world_m=motion.joints_world_m,
        fps=np.float64(motion.fps),
        subject=np.str_(motion.subject),
        trial=np.str_(motion.trial),
        source=np.str_(motion.source),
    )
    os.replace(tmp, path)


def load_cmu_corpus(
    root: str | Path | None = None,
    subjects: Iterable[str] | None = None,
    target_fps: float | None = 30.0,
    cache_dir: str | Path | None = None,
) -> list[Motion]:
    """Load every CMU trial under ``root`` as COCO-17 world keypoints.

    Walks ``asf_amc/SS/SS_TT.amc``, ``bvh_cgspeed_mb``, ``bvh_cgspeed_max`` and
    ``bvh_iclone_ccbase`` (``*/SS_TT.bvh``). A trial present in several formats is loaded once,
    from the first of ASF/AMC, MotionBuilder BVH, 3dsMax BVH, iClone BVH (01_01 comes from AMC).

    Args:
        root: the ``cmu_mocap`` folder (default ``DEFAULT_CMU_ROOT``: env ``RUMPL_CMU_ROOT``,
            else ``cmu_mocap`` in the shared data folder).
        subjects: subject ids to keep (``"1"`` and ``"01"`` are the same); ``None`` keeps all.
        target_fps: subsample to this rate (see :func:`resample_motion`); ``None`` keeps the source rate.
        cache_dir: if given, each trial's result is stored there as ``.npz`` (keyed by file, size,
            mtime and rate) and reloaded on later calls.

    Returns:
        the trials, sorted by source path.

    Raises:
        MotionFormatError: a file cannot be parsed, or ``root`` holds no trial.
    """
    root = Path(root) if root is not None else DEFAULT_CMU_ROOT
    wanted = None if subjects is None else {f"{int(s):02d}" for s in subjects}
    files = [(f, p) for f, p in _corpus_files(root) if wanted is None or f"{int(_subject_trial(p)[0]):02d}" in wanted]
    if not files:
        raise MotionFormatError(f"{root}: no CMU trial found (subjects={sorted(wanted) if wanted else 'all'})")
    cache = Path(cache_dir) if cache_dir is not None else None
    skeletons: dict[Path, AsfSkeleton] = {}
    motions: list[Motion] = []
    for folder, path in files:
        cached = _cache_path(cache, path, target_fps) if cache is not None else None
        motion = _read_cache(cached) if cached is not None and cached.exists() else None
        if motion is None:
            if folder == "asf_amc":
                asf = path.with_name(f"{_subject_trial(path)[0]}.asf")
                if asf not in skeletons:
                    skeletons[asf] = read_asf(asf)
                motion = _load_amc(path, skeletons[asf])
            else:
                motion = _load_bvh(path)
            motion = resample_motion(motion, target_fps)
            if cached is not None:
                _write_cache(cached, motion)
        motions.append(motion)
    return motions


def frames_per_subject(motions: Iterable[Motion]) -> dict[str, int]:
    """Total frames per subject id, sorted by id."""
    counts: dict[str, int] = {}
    for m in motions:
        counts[m.subject] = counts.get(m.subject, 0) + len(m.joints_world_m)
    return dict(sorted(counts.items(), key=lambda kv: int(kv[0])))


class SubjectSplit(NamedTuple):
    """Subject ids of a subject-wise split (no subject in two parts)."""

    train: tuple[str, ...]
    val: tuple[str, ...]
    test: tuple[str, ...]


def split_subjects() -> SubjectSplit:
    """The fixed subject-wise split of the CMU corpus (frame counts in docs/motion-data.md).

    * test: ``02`` (walk, run, jump/balance, punch, bend and scoop, swordplay, wash) and ``49``
      (balance on one leg, arms outstretched): own CMU skeletons, varied activity.
    * val: ``06`` (walk, basketball dribbling with turns and shots), for model selection.
    * train: everything else (``01 03 05 07 11 35 131``: playground climbing and jumping, uneven
      terrain, modern dance, walks, soccer kick, Michael-Jackson-style walk and hop).

    Val 06 shares the iClone avatar's bone lengths with train subjects 05 and 07; test subjects
    do not share a skeleton with any training subject.
    """
    return SubjectSplit(
        train=("01", "03", "05", "07", "11", "35", "131"),
        val=("06",),
        test=("02", "49"),
    )
