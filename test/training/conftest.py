"""Fixtures of the training tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from rumpl_ros.datasets import shared_data_dir


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
    """A 4-step training config of the small preset on the CMU data (skips without it)."""
    root = shared_data_dir()
    if root is None or not (root / "cmu_mocap").is_dir():
        pytest.skip("CMU mocap data not found (set RUMPL_SHARED_DATA to the shared data folder)")
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(
        f"model: small\nsteps: 4\nbatch_size: 16\neval_every: 2\nval_samples: 32\nval_views: [2]\n"
        f"warmup_steps: 1\nthreads: 1\ndata_workers: 0\ntarget_fps: 5\ndata_root: {root / 'cmu_mocap'}\n"
        f"cache_dir: {tmp_path / 'cache'}\n"
    )
    return cfg
