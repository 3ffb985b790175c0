"""Fixtures of the command-line tests: a small bag made by ``rumpl make-bag``."""

from __future__ import annotations

from pathlib import Path

import pytest

from rumpl_ros.cli.main import main


@pytest.fixture(scope="session")
def builtin_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """30 frames, 3 cameras, the built-in motion (no mocap data needed), ground truth; read-only."""
    out = tmp_path_factory.mktemp("cli_bags") / "scene.mcap"
    assert main(["make-bag", "-o", str(out), "--motion", "builtin", "--frames", "30", "--cameras", "3"]) == 0
    return out
