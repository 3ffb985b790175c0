"""Errors of the bag package."""

from __future__ import annotations

__all__ = ["BagError"]


class BagError(Exception):
    """A bag cannot be read, written or replayed; the message names the file (and topic where known)."""
