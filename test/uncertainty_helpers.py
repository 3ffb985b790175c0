"""A small lifter with an uncertainty head (random weights, not trained), for the tests of the
covariance outputs: its untrained head predicts covariances of a few centimetres."""

from __future__ import annotations

from pathlib import Path

#: The small network with an uncertainty head the tests export.
SMALL_UNCERTAINTY = {"dim": 48, "heads": 3, "vft_depth": 1, "pft_depth": 2, "mlp_ratio": 1.5,
                     "uncertainty_width": 16}


def export_uncertainty_model(path: Path, seed: int = 0, **config: object) -> Path:
    """Export ``SMALL_UNCERTAINTY`` (``config`` overrides it; ``uncertainty_width=0``: no head) to ``path``."""
    import torch

    from rumpl_ros.model.config import LifterConfig
    from rumpl_ros.model.model_file import export_model
    from rumpl_ros.model.network import RumplLifter

    torch.manual_seed(seed)
    return export_model(RumplLifter(LifterConfig(**{**SMALL_UNCERTAINTY, **config})), path)
