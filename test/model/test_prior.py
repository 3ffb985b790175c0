"""Pose-prior refiner network: neutral when added, only moves triangulated joints, bounded, reads the rig's
triangulation geometry; both backends run it. (Its fit: test/training/test_prior.py.)"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch
from network_cases import _geometry_inputs  # test/model is on sys.path (no __init__)
from test_network import CFG, _inputs

from rumpl_ros.model.config import LifterConfig
from rumpl_ros.model.network import GEOMETRY_FEATURE_SCALE, RumplLifter, triangulation_geometry, upgrade_state_dict


def test_added_refiner_is_neutral_then_moves_only_triangulated_joints() -> None:
    torch.manual_seed(0)
    base = RumplLifter(CFG).eval()
    with_prior_cfg = dataclasses.replace(CFG, prior_width=48)
    model = RumplLifter(with_prior_cfg).eval()
    model.load_state_dict(upgrade_state_dict(base.state_dict(), CFG, with_prior_cfg))
    x = _inputs(4, 3, seed=2)
    torch.testing.assert_close(model(*x), base(*x), atol=0, rtol=0)
    with torch.no_grad():
        model.prior.out.weight.normal_(0, 0.1)
    moved = (model(*x) - base(*x)).abs().amax(dim=-1) > 0
    assert torch.equal(moved, x[4][..., 0] > 0.5)
    scripted = torch.jit.script(model)
    torch.testing.assert_close(scripted(*x), model(*x), atol=1e-6, rtol=0)
    # Removing the refiner maps back to the plain network.
    plain = RumplLifter(CFG).eval()
    plain.load_state_dict(upgrade_state_dict(model.state_dict(), with_prior_cfg, CFG))
    torch.testing.assert_close(plain(*x), base(*x), atol=0, rtol=0)
    with pytest.raises(ValueError, match="prior_width"):
        LifterConfig(prior_width=-1)


@pytest.mark.parametrize("options", [{"prior_width": 64}, {"prior_width": 64, "prior_max_correction_m": 0.02},
                                     {"split_head": True, "init_input_scale": 10.0, "prior_width": 32},
                                     {"prior_width": 64, "prior_geometry": True},
                                     {"split_head": True, "prior_width": 32, "prior_max_correction_m": 0.02,
                                      "prior_geometry": True}])
def test_onnx_runtime_reproduces_models_with_refiner_and_split_head(tmp_path: Path, options: dict) -> None:
    import numpy as np

    from rumpl_ros.model.config import preset
    from rumpl_ros.model.model_file import export_model
    from rumpl_ros.model.runtime import Lifter

    cfg = dataclasses.replace(preset("small"), **options)
    torch.manual_seed(3)
    model = RumplLifter(cfg).eval()
    with torch.no_grad():
        model.head_weight.normal_(0, 0.1)
        model.prior.out.weight.normal_(0, 0.1)
        if cfg.split_head:
            model.head_tri_weight.normal_(0, 0.1)
    path = export_model(model, tmp_path / "m.ts")
    onnx = Lifter(path, backend="onnxruntime")
    for x in (_inputs(5, 4, seed=9), _geometry_inputs(5, 4, seed=9)):
        with torch.inference_mode():
            a = onnx._net(*(t.numpy() for t in x))
            b = torch.jit.load(str(path))(*x)
        np.testing.assert_allclose(a, b.numpy(), atol=2e-6, rtol=0)


def test_refiner_correction_is_bounded() -> None:
    cfg = dataclasses.replace(CFG, prior_width=32, prior_max_correction_m=0.03)
    torch.manual_seed(1)
    capped = RumplLifter(cfg).eval()
    free = RumplLifter(dataclasses.replace(cfg, prior_max_correction_m=0.0)).eval()
    with torch.no_grad():
        capped.prior.out.weight.normal_(0, 1.0)  # corrections of metres
    free.load_state_dict(capped.state_dict())
    plain = RumplLifter(CFG).eval()
    plain.load_state_dict(upgrade_state_dict(capped.state_dict(), cfg, CFG))
    x = _inputs(4, 3, seed=4)
    with torch.no_grad():
        base = plain(*x)
        moved_capped = torch.linalg.vector_norm(capped(*x) - base, dim=-1) * 4.0
        moved_free = torch.linalg.vector_norm(free(*x) - base, dim=-1) * 4.0
    assert moved_free.max() > 0.1 and moved_capped.max() <= 0.03 + 1e-6
    small = moved_free < 0.03
    torch.testing.assert_close(moved_capped[small], moved_free[small])
    with pytest.raises(ValueError, match="prior_max_correction_m"):
        LifterConfig(prior_max_correction_m=-1.0)


def test_refiner_reads_the_triangulation_geometry() -> None:
    """With ``prior_geometry`` the refiner's inputs are the plain ones, then 7 geometry values per joint.

    Joint-major (joint j at 6 J + 7 j), zero at joints without a triangulated start; turning the
    rays of one triangulated joint (same start, flags, confidences) changes the refiner's output,
    which the refiner without geometry never sees.
    """
    j = CFG.num_joints
    cfg = dataclasses.replace(CFG, prior_width=32, prior_geometry=True)
    torch.manual_seed(2)
    geo = RumplLifter(cfg).eval()
    with torch.no_grad():
        geo.prior.out.weight.normal_(0, 0.1)
    plain = RumplLifter(dataclasses.replace(cfg, prior_geometry=False)).eval()
    state = geo.state_dict()
    plain.load_state_dict({**state, "prior.fc1.weight": state["prior.fc1.weight"][:, : 6 * j]})
    x = _geometry_inputs(3, 4, seed=3)
    feats, conf, mask, init, flags = x
    tri = flags[..., 0]
    with torch.no_grad():
        f_geo, f_plain = geo.prior.features(*x), plain.prior.features(*x)
        assert f_geo.shape == (3, 13 * j) and f_plain.shape == (3, 6 * j)
        torch.testing.assert_close(f_geo[:, : 6 * j], f_plain, rtol=0, atol=0)
        want = triangulation_geometry(feats, conf, mask) * GEOMETRY_FEATURE_SCALE * tri[..., None]
        torch.testing.assert_close(f_geo[:, 6 * j :].reshape(3, j, 7), want, rtol=0, atol=0)
        assert (want[tri == 0] == 0).all() and (want[tri > 0] != 0).any(-1).all()
        # (the geometry's own weights zeroed: the plain refiner)
        silent = RumplLifter(cfg).eval()
        silent.load_state_dict(state)
        silent.prior.fc1.weight[:, 6 * j :] = 0.0
        torch.testing.assert_close(silent.prior(*x), plain.prior(*x), rtol=0, atol=1e-7)
        # Turn the rays of a triangulated joint of person 0 about the vertical axis.
        k = int(torch.nonzero(tri[0])[0, 0])
        turned = feats.clone()
        c, s = math.cos(0.4), math.sin(0.4)
        rot = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        turned[0, :, k, 0:3] = turned[0, :, k, 0:3] @ rot.T
        y = (turned, conf, mask, init, flags)
        moved = (geo.prior(*y) - geo.prior(*x)).abs().amax(-1)
        assert (moved[0][tri[0] > 0] > 1e-4).all() and (moved[0][tri[0] == 0] == 0).all()
        torch.testing.assert_close(moved[1:], torch.zeros_like(moved[1:]), rtol=0, atol=0)  # other persons
        torch.testing.assert_close(plain.prior(*y), plain.prior(*x), rtol=0, atol=0)
        scripted = torch.jit.script(geo)
        torch.testing.assert_close(scripted(*y), geo(*y), atol=1e-6, rtol=0)
    # The geometry option on or off is a fresh refiner (its inputs differ).
    upgraded = upgrade_state_dict(plain.state_dict(), dataclasses.replace(cfg, prior_geometry=False), cfg)
    assert upgraded["prior.fc1.weight"].shape == (32, 13 * j) and not upgraded["prior.out.weight"].any()


def _unit_dirs(feats: torch.Tensor) -> torch.Tensor:
    feats = feats.clone()
    feats[..., 0:3] = feats[..., 0:3] / torch.linalg.vector_norm(feats[..., 0:3], dim=-1, keepdim=True)
    return feats


def test_triangulation_geometry_is_the_inverse_of_the_direction_matrix() -> None:
    feats, conf, mask, _, _ = _inputs(3, 4, seed=5)
    feats = _unit_dirs(feats)
    geo = triangulation_geometry(feats, conf, mask)
    assert geo.shape == (3, 17, 7)
    d = feats[..., 0:3].double()
    w = (conf * mask).double()
    a = (w[..., None, None] * (torch.eye(3, dtype=torch.float64) - d[..., :, None] * d[..., None, :])).sum(1)
    a = a / w.sum(1).clamp_min(1e-6)[..., None, None] + 0.01 * torch.eye(3, dtype=torch.float64)
    inv = torch.linalg.inv(a)[..., [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    expected = torch.sign(inv) * torch.log1p(inv.abs())
    torch.testing.assert_close(geo[..., :6].double(), expected, atol=1e-4, rtol=1e-4)
    # A masked view's ray does not count, whatever it holds.
    garbage = feats.clone()
    garbage[~mask] = 7.0
    torch.testing.assert_close(triangulation_geometry(garbage, conf, mask), geo, atol=0, rtol=0)


def test_two_close_views_are_uncertain_along_their_bisector() -> None:
    feats = torch.zeros(1, 2, 17, 14)
    half = torch.deg2rad(torch.tensor(10.0))  # rays 20 degrees apart, both in the x-y plane, bisector along x
    feats[0, 0, :, 0:3] = torch.tensor([torch.cos(half), torch.sin(half), 0.0])
    feats[0, 1, :, 0:3] = torch.tensor([torch.cos(half), -torch.sin(half), 0.0])
    geo = triangulation_geometry(feats, torch.ones(1, 2, 17), torch.ones(1, 2, 17, dtype=torch.bool))
    cxx, cyy, czz = geo[0, 0, 0], geo[0, 0, 1], geo[0, 0, 2]
    assert cxx > cyy + 2.0 and cxx > czz + 2.0  # log1p units: many times larger along the depth


def test_switching_geometry_on_starts_a_fresh_neutral_refiner() -> None:
    """A trained refiner mapped onto geometry inputs restarts at zero: the whole lifter equals the plain network.

    (What the geometry inputs are and that they reach the output:
    ``test_refiner_reads_the_triangulation_geometry``.)
    """
    torch.manual_seed(0)
    src_cfg = dataclasses.replace(CFG, prior_width=32)
    src = RumplLifter(src_cfg).eval()
    with torch.no_grad():
        src.prior.out.weight.normal_(0, 0.1)
    geo_cfg = dataclasses.replace(src_cfg, prior_geometry=True)
    geo = RumplLifter(geo_cfg).eval()
    geo.load_state_dict(upgrade_state_dict(src.state_dict(), src_cfg, geo_cfg))
    assert geo.prior.fc1.in_features == 13 * 17
    plain = RumplLifter(CFG).eval()
    plain.load_state_dict(upgrade_state_dict(src.state_dict(), src_cfg, CFG))
    x = _inputs(2, 3, seed=1)
    x = (_unit_dirs(x[0]), *x[1:])
    torch.testing.assert_close(geo(*x), plain(*x), atol=0, rtol=0)
