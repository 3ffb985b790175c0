"""The uncertainty head, the one-view refiner and the refiners' geometry equal their textbook formulations.

``network.py`` writes them for a lean ONNX graph (ray directions normalised once, one
Cayley-Hamilton inverse, element-wise products and products with fixed weights instead of
picks and reshapes). Here each is written out plainly (``torch.linalg.inv``, traces, explicit
rotation formulas) and compared in float64 on random weights and inputs with padded views,
unseen joints, joints one view sees and non-unit ray directions.
"""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from network_cases import CONFIGS, _geometry_inputs, _inputs  # test/model is on sys.path (no __init__)

from rumpl_ros.model import network
from rumpl_ros.model.network import (
    INFLATION_RANGE,
    INFORMATION_RIDGE,
    NETWORK_TO_COVARIANCE_UNITS,
    SIGMA_RANGE_CM,
    RumplLifter,
    rotate_z,
    yaw_frame,
)

INPUTS = {"random": _inputs, "geometry": _geometry_inputs}


def _model(seed: int) -> RumplLifter:
    """The ``one_view`` configuration (refiner, one-view refiner, uncertainty head), random weights, float64."""
    torch.manual_seed(seed)
    model = RumplLifter(CONFIGS["one_view"]).double().eval()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
        model.head_weight.normal_(0, 0.05)
        model.one_view.out.weight.normal_(0, 0.05)
        model.uncertainty.fc2.weight.normal_(0, 0.5)  # sigmas that differ between joints, some at their bounds
    return model


def _double(args: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
    return tuple(a.double() if a.is_floating_point() else a for a in args)


def _reference_uncertainty(head, tokens, feats, conf, mask, start, learned, state):
    """Joints, covariance (cm^2), MLP input, ``W_t`` and ``W_n`` as the class docstring states them."""
    eye = torch.eye(3, dtype=feats.dtype)
    d = feats[..., 0:3]
    u = d / torch.linalg.vector_norm(d, dim=-1, keepdim=True).clamp_min(1e-12)
    w = conf * mask
    wsum = w.sum(1)  # (B, J)
    info = (w[..., None, None] * (eye - u[..., :, None] * u[..., None, :])).sum(1)
    a = info / wsum.clamp_min(1e-6)[..., None, None]
    a2 = a @ a
    t2 = torch.diagonal(a2, dim1=-2, dim2=-1).sum(-1)
    t3 = torch.diagonal(a2 @ a, dim1=-2, dim2=-1).sum(-1)
    offset = (w * torch.linalg.vector_norm(feats[..., 9:12], dim=-1)).sum(1) / wsum.clamp_min(1e-6)
    correction = torch.linalg.vector_norm(learned - start, dim=-1) * NETWORK_TO_COVARIANCE_UNITS
    values = [mask.double().sum(1) * 0.25, wsum * 0.25, w.amax(1), (2.0 - t2) * 1.5, (4.0 - 3.0 * t2 + t3) * 1.125]
    features = torch.cat([tokens, torch.stack(values, -1), state, torch.log1p(correction * 0.2)[..., None],
                          offset[..., None]], dim=-1)
    raw = head.fc2(F.gelu(head.fc1(features))) + head.joint_bias
    lo, hi = math.log(SIGMA_RANGE_CM[0]), math.log(SIGMA_RANGE_CM[1])
    k, a_sigma, b = (raw[..., i].clamp(lo, hi).exp()[..., None, None] for i in range(3))
    g = raw[..., 3].clamp(math.log(INFLATION_RANGE[0]), math.log(INFLATION_RANGE[1])).exp()[..., None, None]
    tri = state[..., 0, None, None]
    w_t = tri * (wsum[..., None, None] * a + INFORMATION_RIDGE * eye) / k**2
    w_n = eye / a_sigma**2 + a / b**2
    sigma = torch.linalg.inv(w_t + w_n)
    joints = learned + (sigma @ w_t @ (start - learned)[..., None])[..., 0]
    return joints, g**2 * sigma, features, w_t, w_n


@pytest.mark.parametrize("name", sorted(INPUTS))
@pytest.mark.parametrize(("b", "v"), [(1, 1), (1, 4), (3, 2), (8, 5)])
def test_uncertainty_head_equals_its_textbook_formulation(name: str, b: int, v: int) -> None:
    model = _model(seed=v)
    x = _double(INPUTS[name](b, v, seed=10 * b + v))
    feats, conf, mask, init, state = x
    head = model.uncertainty
    with torch.no_grad():
        learned, tokens = model.estimate(*x)
        inp = head.inputs(tokens, feats, conf, mask, init, learned, state)
        joints, cov = head(inp)
        w_t, w_n = head.information(inp, head.log_sigmas(inp.features))
        want_joints, want_cov, want_features, want_t, want_n = _reference_uncertainty(
            head, tokens, feats, conf, mask, init, learned, state)
        out = model(*x)
    torch.testing.assert_close(inp.features, want_features, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(w_t, want_t, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(w_n, want_n, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(joints, want_joints, rtol=0, atol=1e-9)
    torch.testing.assert_close(cov, want_cov, rtol=1e-8, atol=1e-9)
    upper = want_cov[..., [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]  # xx, yy, zz, xy, xz, yz
    torch.testing.assert_close(out, torch.cat([want_joints, upper], -1), rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("name", sorted(INPUTS))
@pytest.mark.parametrize(("b", "v"), [(1, 1), (2, 3), (8, 5)])
def test_one_view_refiner_equals_its_textbook_formulation(name: str, b: int, v: int) -> None:
    refiner = _model(seed=3).one_view
    feats, _, mask, init, state = _double(INPUTS[name](b, v, seed=b + v))
    one, direction = refiner.inputs(feats, mask, state)
    present = mask.double()
    want_one = (present.sum(1) == 1).double() * (1.0 - state[..., 0])
    seen = (feats[..., 0:3] * present[..., None]).sum(1)  # the one view's direction, where one view sees the joint
    want_direction = seen / torch.linalg.vector_norm(seen, dim=-1, keepdim=True).clamp_min(1e-12) * want_one[..., None]
    assert want_one.any() and (want_one == 0).any()
    torch.testing.assert_close(one, want_one, rtol=0, atol=0)
    torch.testing.assert_close(direction, want_direction, rtol=0, atol=1e-12)
    with torch.no_grad():
        moved = refiner(init, one, direction)
        centre = 0.5 * (init[:, 11:12] + init[:, 12:13])  # COCO hips
        hidden = torch.cat([init - centre, one[..., None], direction], dim=-1).flatten(1)
        step = refiner.out(F.gelu(refiner.fc2(F.gelu(refiner.fc1(hidden)))))
    torch.testing.assert_close(moved, init + (step * one)[..., None] * direction, rtol=0, atol=1e-12)


def _turned(points: torch.Tensor, frame: torch.Tensor, inverse: bool) -> torch.Tensor:
    shape = [-1] + [1] * (points.dim() - 1)
    c, s = frame[:, 0].reshape(shape), frame[:, 1].reshape(shape) * (-1.0 if inverse else 1.0)
    x, y = points[..., 0:1], points[..., 1:2]
    return torch.cat([c * x - s * y, s * x + c * y, points[..., 2:3]], dim=-1)


@pytest.mark.parametrize("inverse", [False, True])
def test_yaw_turn_equals_the_rotation_formula(inverse: bool) -> None:
    g = torch.Generator().manual_seed(1)
    angle = torch.rand(4, generator=g, dtype=torch.float64) * 2 * math.pi
    frame = torch.stack([angle.cos(), angle.sin()], -1)
    for shape in ((4, 3), (4, 17, 3), (4, 5, 17, 3)):
        points = torch.randn(*shape, generator=g, dtype=torch.float64)
        want = _turned(points, frame, inverse)
        torch.testing.assert_close(rotate_z(points, frame, inverse), want, rtol=0, atol=1e-12)
    torch.testing.assert_close(network.yaw_matrix(frame, inverse=True), network.yaw_matrix(frame).transpose(1, 2))
    # the frame: the normalised (y, x) of left minus right hip plus shoulder, where both are triangulated
    init = torch.randn(4, 17, 3, generator=g, dtype=torch.float64)
    tri = torch.ones(4, 17, dtype=torch.float64)
    tri[1, 6], tri[2, [5, 12]], tri[3] = 0.0, 0.0, 0.0  # shoulders, neither pair, nothing
    across = (init[:, 11] - init[:, 12]) * (tri[:, 11] * tri[:, 12])[:, None]
    across = across + (init[:, 5] - init[:, 6]) * (tri[:, 5] * tri[:, 6])[:, None]
    want = across[:, [1, 0]] / torch.linalg.vector_norm(across[:, :2], dim=-1, keepdim=True)
    want[2:] = torch.tensor([1.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(yaw_frame(init, tri), want, rtol=0, atol=1e-12)


def test_matrix_helpers_equal_their_linear_algebra() -> None:
    g = torch.Generator().manual_seed(2)
    m = torch.randn(5, 17, 3, 3, generator=g, dtype=torch.float64)
    spd = m @ m.transpose(-1, -2) + 0.1 * torch.eye(3, dtype=torch.float64)
    inv = torch.linalg.inv(spd)
    torch.testing.assert_close(network.inverse_sym3(spd), inv, rtol=1e-9, atol=1e-9)
    pick = [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]  # xx, yy, zz, xy, xz, yz
    torch.testing.assert_close(network.inverse_upper(spd), inv[..., pick[0], pick[1]], rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(network.covariance_upper(spd), spd[..., pick[0], pick[1]], rtol=0, atol=0)
    v = torch.randn(5, 17, 3, generator=g, dtype=torch.float64)
    torch.testing.assert_close(network.matvec3(m, v), (m @ v[..., None])[..., 0], rtol=0, atol=1e-12)


def test_persons_without_one_view_joints_skip_the_one_view_refiner_in_every_backend() -> None:
    """With no joint that one view sees, the refiner's step would be multiplied by 0 everywhere: its layers
    are skipped (a branch, an ONNX ``If``), and the lifter's output is the same as when they run."""
    import numpy as np
    import onnx
    import onnxruntime as ort

    from rumpl_ros.model.onnx_network import onnx_graph, output_difference
    from rumpl_ros.model.runtime import BACKEND_TOLERANCE

    model = _model(seed=5).float()
    feats, conf, mask, init, state = _geometry_inputs(3, 4, seed=2)
    state[..., 0] = 1.0  # every joint triangulated: none is one-view
    args = (feats, conf, mask, init, state)
    with torch.no_grad():
        one, direction = model.one_view.inputs(feats, mask, state)
        assert not one.any()
        assert model.one_view(init, one, direction) is init  # the layers did not run
        eager = model(*args)
        model.use_one_view = False  # the same network without the refiner
        without = model(*args)
        model.use_one_view = True
    torch.testing.assert_close(eager, without, rtol=0, atol=0)
    scripted = torch.jit.script(model)
    graph = onnx_graph(model)
    assert "If" in {n.op_type for n in onnx.load_from_string(graph).graph.node}
    session = ort.InferenceSession(graph, providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]
    for make in (lambda: args, lambda: _geometry_inputs(3, 4, seed=2)):  # without and with one-view joints
        inputs = make()
        with torch.no_grad():
            want = model(*inputs)
            assert output_difference(scripted(*inputs).numpy(), want.numpy()) <= BACKEND_TOLERANCE
        got = session.run(None, {n: a.numpy() for n, a in zip(names, inputs, strict=True)})[0]
        assert np.isfinite(got).all() and output_difference(got, want.numpy()) <= BACKEND_TOLERANCE
