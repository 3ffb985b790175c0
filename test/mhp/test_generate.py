"""The shard pipeline: seeded, compact, resumable (needs the MHP extra and the shared CMU data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mhp_helpers import needs_extra

from rumpl_ros.mhp.shards import read_shard, shard_path

pytestmark = needs_extra


@pytest.fixture(scope="module")
def worker(cmu_root: Path, tmp_path_factory: pytest.TempPathFactory):
    from rumpl_ros.mhp.generate import GeneratorConfig, ShardWorker

    cfg = GeneratorConfig(seed=3, poses_per_shard=2, views_per_pose=2, data_root=str(cmu_root), cache_dir=None)
    return ShardWorker(cfg, tmp_path_factory.mktemp("shards"))


def test_shards_are_reproducible_from_the_seed(worker) -> None:
    a, _ = worker.render_shard(5)
    b, _ = worker.render_shard(5)
    c, _ = worker.render_shard(6)
    for key, value in a.items():
        np.testing.assert_array_equal(value, b[key], err_msg=key)
    assert not np.array_equal(a["joints_world"], c["joints_world"])


def test_shard_is_compact_and_detects(worker) -> None:
    stats = worker.run(0)
    path = shard_path(worker.out_dir, 0)
    pairs, meta = read_shard(path)
    assert pairs.num_views == 4
    assert path.stat().st_size < 4 * 1500  # compressed, with the provenance header
    assert meta["versions"]["mediapipe"] == "0.10.21" and meta["seed"] == 3
    assert stats["detected"] >= 3
    # Detections reproject near the ground truth (the residual is small relative to the image).
    det = pairs.detected
    res = np.linalg.norm(pairs.residual_px[det].astype(np.float64), axis=-1)
    assert np.median(res) < 0.05 * np.median(pairs.image_wh[det, 1])


def test_generate_skips_finished_shards(worker, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from rumpl_ros.mhp import generate as gen

    monkeypatch.setattr(worker, "out_dir", tmp_path)
    worker.run(1)
    mtime = shard_path(tmp_path, 1).stat().st_mtime_ns
    assert gen.pending_shards(tmp_path, 3) == [0, 2]
    monkeypatch.setattr(gen, "ShardWorker", lambda cfg, out, threads=1: worker)
    totals = gen.generate(worker.cfg, tmp_path, 3, progress=False)
    assert totals["shards"] == 2 and totals["views"] == 8
    assert shard_path(tmp_path, 1).stat().st_mtime_ns == mtime  # not rendered again
    assert gen.pending_shards(tmp_path, 3) == []
