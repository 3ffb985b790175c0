"""The refiner's yaw frame (``LifterConfig.prior_yaw``): a person turned about world z gets its correction turned.

A refiner that works in the person's horizontal frame (``network.yaw_frame``) sees the same
inputs for every facing direction, so turning the whole scene about the vertical turns its
corrections with it, on every backend. Without the frame a refiner is not equivariant.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from network_cases import CONFIGS, _geometry_inputs

from rumpl_ros.model import runtime
from rumpl_ros.model.model_file import export_model
from rumpl_ros.model.network import RumplLifter, rotate_z, yaw_frame
from rumpl_ros.model.runtime import Lifter

#: a refiner with geometry inputs and the yaw frame on a transformer that leaves triangulated joints
#: (split head, zero triangulated part), so the triangulated outputs are the start plus the refiner's
#: correction only; bounded at 2 cm (network units of 4 m).
YAW = dataclasses.replace(CONFIGS["prior_yaw"], split_head=True, prior_max_correction_m=0.02)


def _export_refiner(cfg, path: Path, seed: int) -> Path:
    torch.manual_seed(seed)
    model = RumplLifter(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
        model.prior.out.weight.normal_(0, 0.02)
        model.head_tri_weight.zero_()
        model.head_tri_bias.zero_()
    return export_model(model.eval(), path)


def _turned(args: tuple[torch.Tensor, ...], angle: float) -> tuple[torch.Tensor, ...]:
    """The network inputs of the same scene turned by ``angle`` about world z (what the refiner reads)."""
    feats, conf, mask, init, state = args
    frame = torch.tensor([[math.cos(angle), math.sin(angle)]]).expand(init.shape[0], 2)
    feats = feats.clone()
    feats[..., 0:3] = rotate_z(feats[..., 0:3], frame)  # ray directions
    feats[..., 9:12] = rotate_z(feats[..., 9:12], frame)  # ray offsets (the refiner reads their length)
    return feats, conf, mask, rotate_z(init, frame), state


def _inputs(b: int, v: int, seed: int) -> tuple[torch.Tensor, ...]:
    """``_geometry_inputs`` whose hips and shoulders have a triangulated start (they set the frame)."""
    feats, conf, mask, init, state = _geometry_inputs(b, v, seed)
    state = state.clone()
    state[:, [5, 6, 11, 12]] = torch.tensor([1.0, 0.0])
    return feats, conf, mask, init, state


def _networks(path: Path) -> dict[str, object]:
    """Every backend's network function of the export at ``path`` (numpy in, numpy out)."""
    export = torch.jit.load(str(path)).eval()

    def torch_fn(module):
        def run(*arrays: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                return module(*(torch.from_numpy(x) for x in arrays)).numpy()

        return run

    nets = {"export": torch_fn(export), "torchscript": torch_fn(Lifter(path, backend="torchscript")._module),
            "onnxruntime": Lifter(path, backend="onnxruntime")._net}
    return nets


def test_yaw_frame_turns_the_across_body_vector_to_plus_y() -> None:
    g = torch.Generator().manual_seed(0)
    init = torch.randn(6, 17, 3, generator=g) * 0.1
    tri = torch.ones(6, 17)
    tri[1, 5] = 0.0  # shoulders incomplete: the hips alone set the frame
    tri[2, [5, 11]] = 0.0  # neither pair: the world axes
    frame = yaw_frame(init, tri)
    torch.testing.assert_close(torch.linalg.vector_norm(frame, dim=-1), torch.ones(6))
    turned = rotate_z(init, frame)
    across = (turned[:, 11] - turned[:, 12]) * tri[:, 11:12] * tri[:, 12:13]
    across = across + (turned[:, 5] - turned[:, 6]) * tri[:, 5:6] * tri[:, 6:7]
    keep = [0, 1, 3, 4, 5]
    torch.testing.assert_close(across[keep, 0], torch.zeros(5), rtol=0, atol=1e-6)
    assert (across[keep, 1] > 0).all()
    torch.testing.assert_close(frame[2], torch.tensor([1.0, 0.0]))
    torch.testing.assert_close(rotate_z(turned, frame, inverse=True), init, rtol=0, atol=1e-6)


@pytest.mark.parametrize("angle", [0.7, -2.4])
def test_yaw_refiner_turns_its_corrections_with_the_scene_on_every_backend(tmp_path: Path, angle: float) -> None:
    path = _export_refiner(YAW, tmp_path / "yaw.ts", seed=3)
    args = _inputs(5, 4, seed=7)
    turned = _turned(args, angle)
    frame = torch.tensor([[math.cos(angle), math.sin(angle)]]).expand(5, 2)
    tri = args[4][..., 0].numpy() > 0
    for name, net in _networks(path).items():
        out = net(*(a.numpy() for a in args))
        want = rotate_z(torch.from_numpy(out), frame).numpy()
        got = net(*(a.numpy() for a in turned))
        moved = np.abs(out - args[3].numpy()).max(-1)
        assert moved[tri].max() > 10 * runtime.BACKEND_TOLERANCE, name  # the refiner does correct
        np.testing.assert_allclose(got[tri], want[tri], rtol=0, atol=2 * runtime.BACKEND_TOLERANCE, err_msg=name)


def test_a_refiner_in_world_axes_is_not_equivariant(tmp_path: Path) -> None:
    """The control: the same network without the yaw frame gives other corrections for the turned scene."""
    path = _export_refiner(dataclasses.replace(YAW, prior_yaw=False), tmp_path / "world.ts", seed=3)
    net = torch.jit.load(str(path)).eval()
    args = _inputs(5, 4, seed=7)
    frame = torch.tensor([[math.cos(0.7), math.sin(0.7)]]).expand(5, 2)
    tri = args[4][..., 0] > 0
    with torch.inference_mode():
        diff = (net(*_turned(args, 0.7)) - rotate_z(net(*args), frame)).abs().amax(-1)
    assert diff[tri].max() > 100 * runtime.BACKEND_TOLERANCE
