"""Fixtures of the training tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from rumpl_ros.datasets import shared_data_dir


def _write_tiny_config(folder: Path, cache: Path) -> Path:
    root = shared_data_dir()
    if root is None or not (root / "cmu_mocap").is_dir():
        pytest.skip("CMU mocap data not found (set RUMPL_SHARED_DATA to the shared data folder)")
    cfg = folder / "tiny.yaml"
    cfg.write_text(
        f"model: small\nsteps: 4\nbatch_size: 16\neval_every: 2\nval_samples: 32\nval_views: [2]\n"
        f"warmup_steps: 1\nthreads: 1\ndata_workers: 0\ntarget_fps: 5\ndata_root: {root / 'cmu_mocap'}\n"
        f"cache_dir: {cache}\n"
    )
    return cfg


@pytest.fixture(scope="session")
def motion_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One motion cache for every training test (the CMU files are parsed once)."""
    return tmp_path_factory.mktemp("motion_cache")


@pytest.fixture
def tiny_config(tmp_path: Path, motion_cache: Path) -> Path:
    """A 4-step training config of the small preset on the CMU data (skips without it)."""
    return _write_tiny_config(tmp_path, motion_cache)


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory, motion_cache: Path) -> Path:
    """``last.pt`` of a 2-step run of the tiny config (seed 0), shared by the tests that fit on a checkpoint.

    Tests only read it (each fit writes to its own folder).
    """
    from rumpl_ros.training.train import load_train_config, train

    folder = tmp_path_factory.mktemp("tiny_run")
    train(load_train_config(_write_tiny_config(folder, motion_cache), steps=2), folder / "run", progress=False)
    return folder / "run" / "last.pt"
