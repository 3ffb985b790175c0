"""Fixtures of the MHP tests; tests that need the optional extra (anny, mediapipe) skip without it.

Run them inside the extra's own virtualenv: ``make test-mhp`` (builds ``.venv-mhp``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mhp_helpers import MISSING

from rumpl_ros.datasets import shared_data_dir


@pytest.fixture(scope="session")
def body():
    if MISSING:
        pytest.skip(f"MHP extra not installed ({', '.join(MISSING)} missing): run `make test-mhp`")
    from rumpl_ros.mhp.body import AnnyBody

    return AnnyBody(threads=1)


@pytest.fixture(scope="session")
def detector():
    if MISSING:
        pytest.skip(f"MHP extra not installed ({', '.join(MISSING)} missing): run `make test-mhp`")
    from rumpl_ros.mhp.detector import MediaPipePose

    with MediaPipePose() as det:
        yield det


@pytest.fixture(scope="session")
def cmu_root() -> Path:
    root = shared_data_dir()
    if root is None or not (root / "cmu_mocap").is_dir():
        pytest.skip("shared data (cmu_mocap) not found: set RUMPL_SHARED_DATA")
    return root / "cmu_mocap"


@pytest.fixture(scope="session")
def motion_frames(cmu_root: Path) -> np.ndarray:
    """(12, 17, 3) varied CMU frames (walk, playground), world metres."""
    from rumpl_ros.synth.motion import load_cmu_corpus

    trials = load_cmu_corpus(cmu_root, subjects=["35", "01"], target_fps=30)
    frames = np.concatenate([m.joints_world_m for m in trials])
    return frames[np.linspace(0, len(frames) - 1, 12).astype(int)].astype(np.float64)
