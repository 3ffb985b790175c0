"""Fixtures of the bag tests: a lifter and a small synthetic bag (helpers in ``bag_helpers``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from bag_helpers import make_bag


@pytest.fixture(scope="session")
def lifter(lifter_model_path: Path) -> Any:
    from rumpl_ros.model.runtime import Lifter

    return Lifter(lifter_model_path)


@pytest.fixture(scope="session")
def small_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """40 frames, 3 cameras, keypoints_cloud, ground truth (read-only: copy before changing it)."""
    return make_bag(tmp_path_factory.mktemp("bags") / "small.mcap")
