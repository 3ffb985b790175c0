"""Readers for the shared evaluation data (``shared/data``; see its README).

- :func:`shared_data_dir` finds the data folder (``RUMPL_SHARED_DATA`` overrides).
- :func:`load_pose2sim_openpose` reads a Pose2Sim trial's OpenPose JSON detections.
- :func:`load_trc` reads a TRC marker file and converts it to the world frame (Z up).
- :func:`pose2sim_select_person` picks one person per camera and frame.

No ROS, no network; numpy only.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .skeleton import COCO17_NAMES, NUM_JOINTS

__all__ = [
    "DEFAULT_SHARED_DATA",
    "POSE2SIM_DEMO",
    "SHARED_DATA_ENV",
    "TRC_TO_COCO17_NAMES",
    "DatasetError",
    "Trc",
    "load_pose2sim_openpose",
    "load_trc",
    "pose2sim_demo_dir",
    "pose2sim_select_person",
    "shared_data_dir",
    "trc_to_coco17",
]

#: Environment variable that points at the shared data folder.
SHARED_DATA_ENV = "RUMPL_SHARED_DATA"
#: Where the data lives on the project's machines.
DEFAULT_SHARED_DATA = Path("/work/shared/data")
#: Pose2Sim demo session folder, relative to the shared data folder.
POSE2SIM_DEMO = Path("pose2sim_demo") / "S00_Demo_Session"

#: TRC marker name -> COCO-17 joint name (the 13 joints the Pose2Sim TRC has).
TRC_TO_COCO17_NAMES: dict[str, str] = {
    "Nose": "nose",
    "LShoulder": "left_shoulder",
    "RShoulder": "right_shoulder",
    "LElbow": "left_elbow",
    "RElbow": "right_elbow",
    "LWrist": "left_wrist",
    "RWrist": "right_wrist",
    "LHip": "left_hip",
    "RHip": "right_hip",
    "LKnee": "left_knee",
    "RKnee": "right_knee",
    "LAnkle": "left_ankle",
    "RAnkle": "right_ankle",
}


class DatasetError(ValueError):
    """A data file is missing or malformed (the message names the file)."""


def shared_data_dir() -> Path | None:
    """The shared data folder, or None when it cannot be found.

    Order: ``$RUMPL_SHARED_DATA`` when set (None if that folder does not exist:
    an explicit setting is never silently replaced), else ``/work/shared/data``,
    ``<repo>/../shared/data`` and ``<repo>/shared/data``.
    """
    env = os.environ.get(SHARED_DATA_ENV)
    if env:
        path = Path(env).expanduser()
        return path if path.is_dir() else None
    repo = Path(__file__).resolve().parents[1]
    for path in (DEFAULT_SHARED_DATA, repo.parent / "shared" / "data", repo / "shared" / "data"):
        if path.is_dir():
            return path
    return None


def pose2sim_demo_dir() -> Path | None:
    """``<shared data>/pose2sim_demo/S00_Demo_Session``, or None when absent."""
    root = shared_data_dir()
    if root is None or not (root / POSE2SIM_DEMO).is_dir():
        return None
    return root / POSE2SIM_DEMO


def _frame_number(path: Path) -> int:
    found = re.findall(r"\d+", path.stem)
    if not found:
        raise DatasetError(f"{path}: no frame number in the file name")
    return int(found[-1])


def load_pose2sim_openpose(trial_dir: str | Path, keypoints: int = 25) -> dict[str, np.ndarray]:
    """Read every camera's OpenPose JSON detections of a Pose2Sim trial.

    ``trial_dir/pose/camNN_json/camNN.FFFF.json`` (``trial_dir`` may also be the
    ``pose`` folder itself). Frames are ordered by the number in the file name;
    frame ``i`` corresponds to TRC ``Frame#`` ``i + 1``.

    Args:
        trial_dir: the trial folder.
        keypoints: keypoints per person (25 for BODY_25 / BODY_25B).

    Returns:
        ``{camera: (F, P_max, keypoints, 3)}`` with ``(x px, y px, confidence)``,
        keyed by the folder name without ``_json`` (``cam01``...), sorted. People
        are in file order; padding people and undetected keypoints (confidence
        0) have NaN coordinates and confidence 0. ``P_max`` is the most people
        in any frame of that camera (at least 1).

    Raises:
        DatasetError: naming the folder or file when it is missing or malformed.
    """
    root = Path(trial_dir)
    pose = root / "pose" if (root / "pose").is_dir() else root
    cam_dirs = sorted(d for d in pose.glob("*_json") if d.is_dir())
    if not cam_dirs:
        raise DatasetError(f"{pose}: no camNN_json folders")
    out: dict[str, np.ndarray] = {}
    for cam_dir in cam_dirs:
        files = sorted(cam_dir.glob("*.json"), key=_frame_number)
        if not files:
            raise DatasetError(f"{cam_dir}: no JSON files")
        frames: list[list[np.ndarray]] = []
        for path in files:
            try:
                people = json.loads(path.read_text()).get("people", [])
            except (OSError, ValueError, AttributeError) as exc:
                raise DatasetError(f"{path}: cannot read OpenPose JSON: {exc}") from None
            persons = []
            for person in people:
                kp = person.get("pose_keypoints_2d") or []
                if not kp:
                    continue
                arr = np.asarray(kp, dtype=np.float64)
                if arr.size != 3 * keypoints:
                    raise DatasetError(f"{path}: pose_keypoints_2d has {arr.size} values, expected {3 * keypoints}")
                persons.append(arr.reshape(keypoints, 3))
            frames.append(persons)
        p_max = max(1, max(len(f) for f in frames))
        data = np.full((len(frames), p_max, keypoints, 3), np.nan)
        data[..., 2] = 0.0
        for i, persons in enumerate(frames):
            for j, kp in enumerate(persons):
                data[i, j] = kp
        missing = ~(data[..., 2] > 0)
        data[missing] = (np.nan, np.nan, 0.0)
        out[cam_dir.name.removesuffix("_json")] = data
    return out


class Trc(NamedTuple):
    """Markers of a TRC file, in the world frame.

    Attributes:
        marker_names: the M marker names, in column order.
        frame_numbers: (F,) ``Frame#`` column.
        times_s: (F,) ``Time`` column, seconds.
        points_world_m: (F, M, 3) world coordinates (Z up), metres; NaN where empty.
        rate_hz: ``DataRate``.
    """

    marker_names: tuple[str, ...]
    frame_numbers: np.ndarray
    times_s: np.ndarray
    points_world_m: np.ndarray
    rate_hz: float


def load_trc(path: str | Path, y_up: bool = True) -> Trc:
    """Read a TRC marker file (tab separated; header rows 1-5, then one row per frame).

    The Pose2Sim TRC is Y up; with ``y_up`` the points are converted to the
    Z-up world of the calibration: ``X_world = Z_trc``, ``Y_world = X_trc``,
    ``Z_world = Y_trc``. Units are converted to metres from the ``Units`` field
    (``m``, ``cm`` or ``mm``).

    Raises:
        DatasetError: naming the file when it is missing or malformed.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read TRC: {exc}") from None
    if len(lines) < 5:
        raise DatasetError(f"{path}: too short for a TRC file")
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    header = dict(zip(keys, values, strict=False))
    try:
        rate = float(header.get("DataRate", "nan"))
        n_markers = int(header["NumMarkers"])
    except (KeyError, ValueError):
        raise DatasetError(f"{path}: header rows 2-3 lack NumMarkers / DataRate") from None
    scale = {"m": 1.0, "cm": 0.01, "mm": 0.001}.get(header.get("Units", "m").strip().lower())
    if scale is None:
        raise DatasetError(f"{path}: unknown Units {header.get('Units')!r}")
    names = tuple(n for n in lines[3].split("\t")[2:] if n.strip())
    if len(names) != n_markers:
        raise DatasetError(f"{path}: {len(names)} marker names but NumMarkers = {n_markers}")
    rows = []
    for k, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        vals = np.full(2 + 3 * n_markers, np.nan)
        try:
            for i, cell in enumerate(cells[: 2 + 3 * n_markers]):
                if cell.strip():
                    vals[i] = float(cell)
        except ValueError:
            raise DatasetError(f"{path}: line {k}: not numeric") from None
        rows.append(vals)
    if not rows:
        raise DatasetError(f"{path}: no frames")
    table = np.stack(rows)
    pts = table[:, 2:].reshape(-1, n_markers, 3) * scale
    if y_up:
        pts = pts[..., [2, 0, 1]]
    return Trc(names, table[:, 0].astype(np.int64), table[:, 1], pts, rate)


def trc_to_coco17(trc: Trc) -> np.ndarray:
    """(F, 17, 3) COCO-17 joints from a Pose2Sim TRC (NaN for the eyes and ears, which it lacks)."""
    out = np.full((trc.points_world_m.shape[0], NUM_JOINTS, 3), np.nan)
    for m, name in enumerate(trc.marker_names):
        coco = TRC_TO_COCO17_NAMES.get(name)
        if coco is not None:
            out[:, COCO17_NAMES.index(coco)] = trc.points_world_m[:, m]
    return out


def pose2sim_select_person(
    detections: np.ndarray, reference_pixels: np.ndarray | None = None, min_confidence: float = 0.3
) -> np.ndarray:
    """One person per frame from (F, P, K, 3) OpenPose detections of one camera.

    With ``reference_pixels`` ((F, J, 2), e.g. the TRC projected into the camera,
    joints matching the first J keypoints) the person whose keypoints with
    confidence >= ``min_confidence`` lie closest to the reference (median pixel
    distance, at least 3 joints) is chosen; otherwise, and in frames where no
    person qualifies, the person with the highest summed confidence.

    Returns:
        (F, K, 3) the chosen person per frame (NaN / 0 when the frame has none).
    """
    det = np.asarray(detections, dtype=np.float64)
    if det.ndim != 4 or det.shape[-1] != 3:
        raise ValueError(f"detections: expected (F, P, K, 3), got {det.shape}")
    f = det.shape[0]
    score = -np.nansum(det[..., 2], axis=-1)  # (F, P): lower is better
    if reference_pixels is not None:
        ref = np.asarray(reference_pixels, dtype=np.float64)
        j = ref.shape[1]
        if ref.shape != (f, j, 2) or j > det.shape[2]:
            raise ValueError(f"reference_pixels: expected ({f}, J <= {det.shape[2]}, 2), got {ref.shape}")
        d = np.linalg.norm(det[:, :, :j, :2] - ref[:, None], axis=-1)  # (F, P, J)
        d = np.where(det[:, :, :j, 2] >= min_confidence, d, np.nan)
        enough = np.sum(np.isfinite(d), axis=-1) >= 3
        with np.errstate(all="ignore"):
            med = np.where(enough, np.nanmedian(np.where(enough[..., None], d, 0.0), axis=-1), np.inf)
        use_ref = np.isfinite(med).any(axis=1)
        score = np.where(use_ref[:, None], med, score)
    best = np.argmin(score, axis=1)
    return det[np.arange(f), best]
