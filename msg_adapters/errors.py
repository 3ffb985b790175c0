"""Errors raised by the message adapters and the interface-package build."""

from __future__ import annotations

__all__ = [
    "AdapterError",
    "InterfaceBuildError",
    "InterfaceBuildUnavailableError",
    "MessageTypeUnavailableError",
    "UnknownAdapterError",
]


class AdapterError(ValueError):
    """A message (or record) cannot be converted; the message names the type and the field path.

    Input adapters raise it for structurally wrong messages (a missing field, a
    keypoint id out of range, a buffer whose length does not match its header);
    bad *values* (NaN coordinates, zero confidence) make a keypoint missing instead.
    """


class UnknownAdapterError(AdapterError):
    """No adapter of that name; the message lists the valid names."""


class MessageTypeUnavailableError(AdapterError):
    """A message factory cannot build a type (e.g. ``yolo_msgs`` is not installed)."""


class InterfaceBuildError(RuntimeError):
    """Building the ``yolo_msgs`` / ``hri_msgs`` interface packages failed.

    Attributes:
        reason: one-line summary, fit for ``pytest.skip`` / ``pytest.fail``.
        log_path: the full build log, when there is one.
    """

    def __init__(self, reason: str, log_path: str | None = None) -> None:
        self.reason = reason
        self.log_path = log_path
        super().__init__(reason if log_path is None else f"{reason} (log: {log_path})")


class InterfaceBuildUnavailableError(InterfaceBuildError):
    """The build cannot run here at all (missing tool, wheel or write access), as opposed to failing."""
