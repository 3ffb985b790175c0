"""Network: masking, variable views, TorchScript export equals eager."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rumpl_ros.model.config import LifterConfig, preset
from rumpl_ros.model.network import RumplLifter

CFG = LifterConfig(dim=32, heads=4, vft_depth=1, pft_depth=2)


def _inputs(b: int, v: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(b, v, 17, CFG.ray_features, generator=g)
    conf = torch.rand(b, v, 17, generator=g)
    mask = torch.rand(b, v, 17, generator=g) > 0.2
    init = torch.randn(b, 17, 3, generator=g) * 0.2
    state = (torch.rand(b, 17, 2, generator=g) > 0.5).float()
    return feats, conf, mask, init, state


def _model() -> RumplLifter:
    torch.manual_seed(0)
    m = RumplLifter(CFG).eval()
    with torch.no_grad():  # non-trivial head so outputs depend on the inputs
        m.head_weight.normal_(0, 0.1)
    return m


def _pad(x: torch.Tensor, n: int, fill: float) -> torch.Tensor:
    return torch.cat([x, torch.full_like(x[:, :n], fill)], dim=1)


def test_padded_views_do_not_change_output() -> None:
    m = _model()
    feats, conf, mask, init, state = _inputs(2, 3)
    base = m(feats, conf, mask, init, state)
    garbage = _pad(feats, 2, 0.0)
    garbage[:, 3:] = torch.randn_like(garbage[:, 3:]) * 10  # whatever sits in padded slots must not matter
    padded = m(garbage, _pad(conf, 2, 0.7), _pad(mask, 2, False), init, state)
    torch.testing.assert_close(base, padded, atol=1e-5, rtol=1e-5)


def test_view_order_does_not_matter() -> None:
    m = _model()
    feats, conf, mask, init, state = _inputs(2, 4, seed=1)
    perm = torch.tensor([2, 0, 3, 1])
    a = m(feats, conf, mask, init, state)
    b = m(feats[:, perm], conf[:, perm], mask[:, perm], init, state)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def test_masked_observation_is_absent_not_a_fake_ray() -> None:
    m = _model()
    feats, conf, mask, init, state = _inputs(1, 2, seed=2)
    mask[:, 1, 5] = False
    a = m(feats, conf, mask, init, state)
    feats2 = feats.clone()
    feats2[:, 1, 5] = 123.0
    b = m(feats2, conf, mask, init, state)
    torch.testing.assert_close(a, b)


@pytest.mark.parametrize(("b", "v"), [(1, 1), (3, 2), (5, 7)])
def test_torchscript_matches_eager_for_any_persons_and_views(b: int, v: int) -> None:
    m = _model()
    scripted = torch.jit.script(m)
    args = _inputs(b, v, seed=b * 10 + v)
    with torch.no_grad():
        torch.testing.assert_close(scripted(*args), m(*args), atol=1e-5, rtol=1e-5)
    assert torch.isfinite(scripted(*args)).all()


def test_presets_have_expected_sizes() -> None:
    paper = RumplLifter(preset("paper"))
    n = sum(p.numel() for p in paper.parameters())
    assert 12.0e6 < n < 13.5e6  # the paper's model has about 12.7 M parameters
    with pytest.raises(ValueError, match="multiple of heads"):
        LifterConfig(dim=30, heads=4)
    with pytest.raises(KeyError, match="unknown lifter preset"):
        preset("huge")
    assert np.isfinite(n)


def test_split_head_and_input_scale_upgrade_keeps_outputs_and_scripts() -> None:
    import dataclasses

    from rumpl_ros.model.network import upgrade_state_dict

    old = _model()
    new_cfg = dataclasses.replace(CFG, split_head=True, init_input_scale=10.0)
    new = RumplLifter(new_cfg).eval()
    new.load_state_dict(upgrade_state_dict(old.state_dict(), CFG, new_cfg))
    x = _inputs(3, 4, seed=5)
    torch.testing.assert_close(new(*x), old(*x), atol=1e-6, rtol=0)
    # The two heads act on their own joints: changing the triangulated head moves only those.
    with torch.no_grad():
        new.head_tri_weight.add_(torch.randn_like(new.head_tri_weight))
    moved = (new(*x) - old(*x)).abs().amax(dim=-1) > 1e-6
    triangulated = x[4][..., 0] > 0.5
    assert torch.equal(moved, triangulated)
    scripted = torch.jit.script(new)
    torch.testing.assert_close(scripted(*x), new(*x), atol=1e-6, rtol=0)


def test_upgrade_refuses_other_sizes_and_dropping_a_split_head() -> None:
    import dataclasses

    from rumpl_ros.model.network import upgrade_state_dict

    state = _model().state_dict()
    with pytest.raises(ValueError, match="dim"):
        upgrade_state_dict(state, CFG, dataclasses.replace(CFG, dim=64))
    split = dataclasses.replace(CFG, split_head=True)
    split_state = upgrade_state_dict(state, CFG, split)
    with pytest.raises(ValueError, match="split head"):
        upgrade_state_dict(split_state, split, CFG)
    with pytest.raises(ValueError, match="init_input_scale"):
        LifterConfig(init_input_scale=0.0)
