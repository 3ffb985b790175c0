"""Fixtures of the command-line tests: a lifter model and a small bag made by ``rumpl make-bag``."""

from __future__ import annotations

from pathlib import Path

import pytest

from rumpl_ros import resources
from rumpl_ros.cli.main import main


@pytest.fixture(scope="session")
def lifter_model_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped model; while none is shipped, a zero-correction export (output == robust triangulation)."""
    try:
        return resources.default_model_path()
    except resources.ResourceNotFoundError:
        from rumpl_ros.bag.models import zero_correction_model

        return zero_correction_model(tmp_path_factory.mktemp("model") / "zero_correction.ts")


@pytest.fixture(scope="session")
def builtin_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """30 frames, 3 cameras, the built-in motion (no mocap data needed), ground truth; read-only."""
    out = tmp_path_factory.mktemp("cli_bags") / "scene.mcap"
    assert main(["make-bag", "-o", str(out), "--motion", "builtin", "--frames", "30", "--cameras", "3"]) == 0
    return out
