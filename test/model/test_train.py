"""Training loop: checkpoints, resume, history and learning curve (tiny run on the real data pipeline)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from rumpl_ros.datasets import shared_data_dir
from rumpl_ros.model.export import export_checkpoint
from rumpl_ros.model.runtime import Lifter
from rumpl_ros.model.train import load_train_config, train


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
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


def test_train_writes_checkpoints_and_resumes(tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    cfg = load_train_config(tiny_config, steps=2)
    train(cfg, out, progress=False)
    first = torch.load(out / "last.pt", weights_only=False)
    assert first["step"] == 2
    train(load_train_config(tiny_config), out, progress=False)  # resumes at step 2, runs to 4
    second = torch.load(out / "last.pt", weights_only=False)
    assert second["step"] == 4
    history = json.loads((out / "history.json").read_text())
    assert [h["step"] for h in history] == [2, 4]
    assert (out / "learning_curve.png").stat().st_size > 1000
    assert (out / "best.pt").exists()
    exported = export_checkpoint(out / "last.pt", tmp_path / "tiny.ts")
    assert Lifter(exported).meta["step"] == 4


def test_unknown_config_keys_are_rejected(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("stepz: 3\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: unknown training config keys \['stepz'\]"):
        load_train_config(bad)
