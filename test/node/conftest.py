"""Fixtures for live-node tests: the lifter model."""

from __future__ import annotations

from pathlib import Path

import pytest

from rumpl_ros import resources


@pytest.fixture(scope="session")
def lifter_model_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped model; while none is shipped, a zero-correction export (== robust triangulation).

    The zero-correction model is a real TorchScript export of the real network
    whose correction head is zero, so the node's output is its starting estimate;
    it stands in only until ``resource/models/rumpl_default.ts`` exists.
    """
    try:
        return resources.default_model_path()
    except resources.ResourceNotFoundError:
        import torch

        from rumpl_ros.model.config import preset
        from rumpl_ros.model.export import export_model
        from rumpl_ros.model.network import RumplLifter

        model = RumplLifter(preset("default"))
        with torch.no_grad():
            model.head_weight.zero_()
            model.head_bias.zero_()
        return export_model(model, tmp_path_factory.mktemp("model") / "zero_correction.ts")
