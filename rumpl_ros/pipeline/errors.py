"""Errors of the pipeline package."""

from __future__ import annotations

__all__ = ["PipelineError"]


class PipelineError(ValueError):
    """The pipeline cannot be configured or run (message names the camera or setting)."""
