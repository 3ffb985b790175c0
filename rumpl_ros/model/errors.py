"""Errors of the model package."""

from __future__ import annotations

__all__ = ["ModelError", "ModelFileError"]


class ModelError(RuntimeError):
    """The lifter cannot run (bad inputs or an incompatible model)."""


class ModelFileError(ModelError, FileNotFoundError):
    """A model file is missing, unreadable or not a RUMPL TorchScript export (message names the file)."""
