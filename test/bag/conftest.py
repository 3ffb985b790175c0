"""Fixtures of the bag tests: a lifter model and a small synthetic bag (helpers in ``bag_helpers``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from bag_helpers import make_bag

from rumpl_ros import resources


@pytest.fixture(scope="session")
def lifter_model_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped model; while none is shipped, a zero-correction export (output == robust triangulation)."""
    try:
        return resources.default_model_path()
    except resources.ResourceNotFoundError:
        from rumpl_ros.bag.models import zero_correction_model

        return zero_correction_model(tmp_path_factory.mktemp("model") / "zero_correction.ts")


@pytest.fixture(scope="session")
def lifter(lifter_model_path: Path) -> Any:
    from rumpl_ros.model.runtime import Lifter

    return Lifter(lifter_model_path)


@pytest.fixture(scope="session")
def small_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """40 frames, 3 cameras, keypoints_cloud, ground truth (read-only: copy before changing it)."""
    return make_bag(tmp_path_factory.mktemp("bags") / "small.mcap")
