"""Which lifter model the bag tools use, and an honest stand-in while no trained model ships.

:func:`resolve_model` returns the model given, else the shipped default
(``resource/models/rumpl_default.ts``). Without one, and only when asked, it
exports a *zero-correction* model: the real network with its correction head
set to zero, whose output is exactly its starting estimate (the robust
triangulation of joints two or more cameras see; a single-ray guess for joints
one camera sees). Numbers from it are labelled so.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import NamedTuple

from .errors import BagError

__all__ = ["ModelChoice", "resolve_model", "zero_correction_model"]


class ModelChoice(NamedTuple):
    """The model to load: its path, whether it is a trained lifter, and a note for reports."""

    path: Path
    trained: bool
    note: str


def zero_correction_model(path: str | Path) -> Path:
    """Export the default network with a zero correction head to ``path`` (reused when it exists)."""
    path = Path(path)
    if path.is_file():
        return path
    import torch

    from rumpl_ros.model.config import preset
    from rumpl_ros.model.model_file import export_model
    from rumpl_ros.model.network import RumplLifter

    model = RumplLifter(preset("default"))
    with torch.no_grad():
        model.head_weight.zero_()
        model.head_bias.zero_()
    with warnings.catch_warnings():  # torch.jit's deprecation notices are not the user's business here
        warnings.simplefilter("ignore", DeprecationWarning)
        return export_model(model, path, meta={"note": "zero-correction stand-in: output == robust triangulation"})


def resolve_model(model: str | Path | None, *, fallback_dir: str | Path | None = None,
                  zero_correction: bool = False) -> ModelChoice:
    """The model to use.

    Args:
        model: a TorchScript file, or None for the shipped default.
        fallback_dir: where to export a zero-correction model when there is no
            default; None raises instead.
        zero_correction: the zero-correction model even when a default ships (``--no-model``);
            it is exported to ``fallback_dir``, which is then required.

    Raises:
        BagError: ``model`` does not exist, or no default model and no fallback.
    """
    from rumpl_ros import resources

    if zero_correction:
        if fallback_dir is None:
            raise BagError("a zero-correction model needs a folder to be exported to")
        return ModelChoice(zero_correction_model(Path(fallback_dir) / "zero_correction.ts"), False,
                           "zero-correction export of the network (no trained weights), whose output is its "
                           "starting estimate: the robust triangulation where two or more cameras see a joint, "
                           "a single-ray guess where one does")
    if model is not None:
        path = Path(model)
        if not path.is_file():
            raise BagError(f"lifter model not found: {path}")
        return ModelChoice(path, True, "")
    try:
        return ModelChoice(resources.default_model_path(), True, "")
    except resources.ResourceNotFoundError:
        if fallback_dir is None:
            raise BagError("no trained lifter model is shipped yet (resource/models/rumpl_default.ts); pass "
                           "--model FILE, or --no-model for triangulation-only numbers") from None
    path = zero_correction_model(Path(fallback_dir) / "zero_correction.ts")
    return ModelChoice(path, False, "no trained model shipped yet: using a zero-correction export of the network, "
                       "whose output is its starting estimate: the robust triangulation where two or more cameras "
                       "see a joint, a single-ray guess where one does")
