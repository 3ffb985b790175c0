"""Runtime Lifter: loading errors, zero-correction == triangulation, validity of unseen joints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from rumpl_ros.geometry import Camera, look_at_rotation, project_points_world
from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.errors import ModelFileError
from rumpl_ros.model.model_file import export_model
from rumpl_ros.model.network import RumplLifter
from rumpl_ros.model.runtime import Lifter, PersonViews

CFG = LifterConfig(dim=32, heads=4, vft_depth=1, pft_depth=1)


def _rig(n: int) -> list[Camera]:
    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    cams = []
    for i in range(n):
        az = 2 * np.pi * i / n + 0.3
        eye = np.array([4 * np.cos(az), 4 * np.sin(az), 1.5 + 0.3 * i])
        R = look_at_rotation(eye, np.array([0.2, -0.1, 1.0]))
        cams.append(Camera(f"cam{i}", K, np.array([-0.05, 0.01, 0, 0, 0]), (1280, 720), R=R, t=-R @ eye))
    return cams


def _joints(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, 0.3, (17, 3)) + np.array([1.0, 0.5, 1.0])


@pytest.fixture(scope="module")
def zero_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An exported model whose correction head is zero: its output is its starting estimate."""
    m = RumplLifter(CFG)
    with torch.no_grad():
        m.head_weight.zero_()
        m.head_bias.zero_()
    return export_model(m, tmp_path_factory.mktemp("m") / "zero.ts")


def test_missing_model_file_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match=r"not found: .*nothing\.ts"):
        Lifter(tmp_path / "nothing.ts")


def test_foreign_torchscript_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "foreign.ts"
    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), str(path))
    with pytest.raises(ModelFileError, match="without rumpl_ros metadata"):
        Lifter(path)
    junk = tmp_path / "junk.ts"
    junk.write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match=r"junk\.ts"):
        Lifter(junk)


def test_zero_correction_reproduces_triangulation(zero_model: Path) -> None:
    lifter = Lifter(zero_model)
    cams = _rig(3)
    gt = _joints(0)
    px = np.stack([project_points_world(c, gt)[0] for c in cams])
    res = lifter.lift([PersonViews(cams, px, np.ones((3, 17)))])
    assert res.valid.all()
    np.testing.assert_allclose(res.joints_world_m[0], gt, atol=1e-5)
    np.testing.assert_allclose(res.triangulated_world_m[0], gt, atol=1e-6)


def test_batch_mixes_view_counts_and_flags_unseen_joints(zero_model: Path) -> None:
    lifter = Lifter(zero_model)
    cams = _rig(5)
    gts = [_joints(1), _joints(2)]
    persons = []
    for gt, n in zip(gts, (2, 5), strict=True):
        px = np.stack([project_points_world(c, gt)[0] for c in cams[:n]])
        conf = np.ones((n, 17))
        conf[:, 3] = 0.0  # left ear seen by no view
        persons.append(PersonViews(cams[:n], px, conf))
    res = lifter.lift(persons)
    assert res.joints_world_m.shape == (2, 17, 3)
    assert not res.valid[:, 3].any()
    assert np.isnan(res.joints_world_m[:, 3]).all()
    assert (res.confidence[:, 3] == 0).all()
    ok = res.valid
    assert np.isfinite(res.joints_world_m[ok]).all()
    for k, gt in enumerate(gts):
        np.testing.assert_allclose(res.joints_world_m[k][ok[k]], gt[ok[k]], atol=1e-5)
    np.testing.assert_array_equal(res.num_views[:, 0], [2, 5])


def test_single_view_joint_is_valid_but_marked_single(zero_model: Path) -> None:
    lifter = Lifter(zero_model)
    cams = _rig(2)
    gt = _joints(3)
    px = np.stack([project_points_world(c, gt)[0] for c in cams])
    conf = np.ones((2, 17))
    conf[1, 9] = 0.0  # left wrist only in cam0
    res = lifter.lift([PersonViews(cams, px, conf)])
    assert res.valid[0, 9]
    assert res.num_views[0, 9] == 1
    assert np.isnan(res.triangulated_world_m[0, 9]).all()
    # a single view's joint lies on its ray (the zero-correction start is the nearest point to the centre)
    c = cams[0].centre_world
    d = res.joints_world_m[0, 9] - c
    ray = gt[9] - c
    cos = d @ ray / np.linalg.norm(d) / np.linalg.norm(ray)
    assert cos > 1 - 1e-9
    assert res.confidence[0, 9] < res.confidence[0, 10]


def test_no_persons_give_empty_arrays(zero_model: Path) -> None:
    res = Lifter(zero_model).lift([])
    assert res.joints_world_m.shape == (0, 17, 3) and res.valid.shape == (0, 17) and res.num_views.shape == (0, 17)
