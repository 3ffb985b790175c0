"""Training loop: checkpoints, resume, history and learning curve (tiny run on the real data pipeline)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from rumpl_ros.model.runtime import Lifter
from rumpl_ros.training.export import export_checkpoint
from rumpl_ros.training.train import load_train_config, train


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


def test_pose_pool_file_trains_without_the_motion_data(tiny_config: Path, tmp_path: Path) -> None:
    """``rumpl train --export-poses`` then ``poses_file``: the way to train on a machine without the CMU data."""
    import numpy as np

    from rumpl_ros.cli.main import main
    from rumpl_ros.training.train import pose_pools

    pools = tmp_path / "pools.npz"
    assert main(["train", "--config", str(tiny_config), "--export-poses", str(pools)]) == 0
    train_ref, val_ref = pose_pools(load_train_config(tiny_config))
    cfg_text = tiny_config.read_text().replace("data_root:", "# data_root:")
    cfg = tmp_path / "from_pools.yaml"
    cfg.write_text(cfg_text + f"data_root: {tmp_path / 'no_such_folder'}\nposes_file: {pools}\nsteps: 2\n"
                   "device: auto\n")
    loaded = load_train_config(cfg)
    train_p, val_p = pose_pools(loaded)
    assert train_p.shape == train_ref.shape and val_p.shape == val_ref.shape
    assert np.allclose(train_p, train_ref, atol=1e-6) and np.allclose(val_p, val_ref, atol=1e-6)
    train(loaded, tmp_path / "run", progress=False)  # would fail on the missing data_root if it were read
    ckpt = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    assert ckpt["step"] == 2
    assert all(t.device.type == "cpu" for t in ckpt["model"].values())  # checkpoints load anywhere


def test_bad_pose_pool_file_and_device_are_named(tmp_path: Path) -> None:
    import numpy as np

    from rumpl_ros.training.train import TrainConfig, pose_pools, resolve_device

    bad = tmp_path / "bad.npz"
    np.savez(bad, train=np.zeros((4, 17, 3)))
    with pytest.raises(ValueError, match=r"bad\.npz: cannot read the 'train' and 'val' pools"):
        pose_pools(TrainConfig(poses_file=str(bad)))
    np.savez(bad, train=np.zeros((4, 17, 2)), val=np.zeros((4, 17, 3)))
    with pytest.raises(ValueError, match=r"'train' must be \(N, 17, 3\)"):
        pose_pools(TrainConfig(poses_file=str(bad)))
    with pytest.raises(ValueError, match="expected 'cpu', 'cuda' or 'auto'"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            resolve_device("cuda")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")


def test_max_minutes_checkpoints_and_stops_early(tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    train(load_train_config(tiny_config, steps=50, max_minutes=1e-6), out, progress=False)
    ckpt = torch.load(out / "last.pt", weights_only=False)
    assert ckpt["step"] == 1  # stopped after the first step, with a checkpoint to resume from
    assert [h["step"] for h in json.loads((out / "history.json").read_text())] == [1]


def test_init_from_maps_weights_and_tri_loss_weight_weights_triangulated_joints(
    tiny_config: Path, tmp_path: Path
) -> None:
    import numpy as np

    from rumpl_ros.training.train import Trainer, _loss, _make_data, batch_to_inputs

    src = tmp_path / "src"
    train(load_train_config(tiny_config, steps=2), src, progress=False)
    text = tiny_config.read_text().replace(
        "model: small", "model: {dim: 64, heads: 4, vft_depth: 1, pft_depth: 2, split_head: true, init_input_scale: 8}"
    )
    cfg_path = tmp_path / "split.yaml"
    cfg_path.write_text(text + f"init_from: {src / 'last.pt'}\ntri_loss_weight: 4.0\n")
    cfg = load_train_config(cfg_path)
    trainer = Trainer(cfg, tmp_path / "dst")
    assert trainer.step == 0
    source = Trainer(load_train_config(tiny_config), src)  # resumes the source run's weights
    gen = _make_data(cfg)[1]
    batch = gen.sample(np.random.default_rng(0), 8, num_views=2)
    inp = batch_to_inputs(batch)
    from rumpl_ros.training.train import to_tensors

    with torch.no_grad():
        a = trainer.model.eval()(*to_tensors(inp))
        b = source.model.eval()(*to_tensors(inp))
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)
    # Weighted loss: errors only on triangulated joints count four times as much.
    tri = inp.init_state[..., 0] > 0.5
    assert tri.any() and (~tri & inp.observed).any()
    from rumpl_ros.model.features import POSITION_SCALE_M

    target = (batch.joints_world - inp.centre_world[:, None, :]) / POSITION_SCALE_M
    pred = torch.from_numpy(target.astype(np.float32))
    pred[..., 0] += torch.from_numpy(np.where(tri, 0.01 / POSITION_SCALE_M, 0.0).astype(np.float32))  # 1 cm
    weighted, plain = _loss(pred, inp, batch.joints_world, 4.0)
    n_tri, n_obs = int((tri & inp.observed).sum()), int(inp.observed.sum())
    assert float(plain) == pytest.approx(0.01 * n_tri / n_obs, rel=1e-4)
    assert float(weighted) == pytest.approx(0.01 * 4 * n_tri / (4 * n_tri + n_obs - n_tri), rel=1e-4)
    with pytest.raises(ValueError, match="init_from"):
        Trainer(load_train_config(cfg_path, init_from=str(tmp_path / "missing.pt")), tmp_path / "dst2")


def test_augment_options_reach_the_training_generator(tiny_config: Path) -> None:
    import numpy as np

    from rumpl_ros.training.train import _make_data

    wide = tiny_config.parent / "wide.yaml"
    wide.write_text(tiny_config.read_text() + "augment_options:\n  bone_overrides:\n    - [pelvis, 0.3, 1.8]\n")
    hips = []
    for path in (tiny_config, wide):
        gen = _make_data(load_train_config(path))[0]
        joints = gen.sample(np.random.default_rng(0), 512, num_views=1).joints_world
        hips.append(np.std(np.log(np.linalg.norm(joints[:, 11] - joints[:, 12], axis=-1))))
    assert hips[1] > 1.5 * hips[0]
    bad = tiny_config.parent / "bad.yaml"
    bad.write_text(tiny_config.read_text() + "augment_options:\n  bone_overrides:\n    - [tail, 0.3, 1.8]\n")
    with pytest.raises(ValueError, match="bone_overrides"):
        _make_data(load_train_config(bad))


def test_noise_options_reach_the_training_generator_only(tiny_config: Path) -> None:
    import dataclasses

    import numpy as np

    from rumpl_ros.training.train import _make_data, with_noise_options

    base = load_train_config(tiny_config)
    cut = with_noise_options(base, truncation_prob=0.5)
    assert cut.noise_options == {"truncation_prob": 0.5}
    from rumpl_ros.training.prior import _train_config  # (what the one-view and uncertainty fits draw from)

    assert _train_config({}, base, 0.5) == cut and _train_config({}, base) is base

    def missing(gen) -> float:
        batch = gen.sample(np.random.default_rng(0), 512, num_views=2)
        return float(np.mean(batch.confidence[batch.view_mask] == 0))

    plain_train, plain_val, _, _ = _make_data(base)
    cut_train, cut_val, _, _ = _make_data(cut)
    assert missing(cut_train) > missing(plain_train) + 0.1  # image borders cut people in training batches
    assert missing(cut_val) == missing(plain_val)  # validation keeps the calibrated errors
    with pytest.raises(ValueError, match="handmade"):
        with_noise_options(dataclasses.replace(base, noise_model="bank"), truncation_prob=0.5)
