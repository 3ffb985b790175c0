"""Availability of the optional ``mhp`` dependencies (anny, mediapipe) and the install hint."""

from __future__ import annotations

import importlib.util

__all__ = ["INSTALL_HINT", "MhpExtraMissingError", "missing_modules", "require_mhp_extra"]

#: The modules the generator needs beyond the main install.
REQUIRED_MODULES: tuple[str, ...] = ("anny", "mediapipe", "torch")

INSTALL_HINT = (
    "the MHP generator needs the optional 'mhp' extra (anny, mediapipe 0.10.21, numpy<2, protobuf<5), "
    "which cannot share the main .venv (numpy 2). Install it into its own virtualenv with\n"
    "    make venv-mhp            # builds .venv-mhp from requirements-mhp.txt, rumpl_ros editable\n"
    "    .venv-mhp/bin/rumpl mhp --help\n"
    "or, without the Makefile: pip install -r requirements-mhp.txt && pip install -e '.[mhp]'"
)


class MhpExtraMissingError(RuntimeError):
    """anny or mediapipe cannot be imported (the message says how to install them)."""


def missing_modules() -> list[str]:
    """Names of the required modules that are not importable (empty when the extra is installed)."""
    return [name for name in REQUIRED_MODULES if importlib.util.find_spec(name) is None]


def require_mhp_extra() -> None:
    """Raise :class:`MhpExtraMissingError` naming the missing modules and the install command."""
    missing = missing_modules()
    if missing:
        raise MhpExtraMissingError(f"missing module(s) {', '.join(missing)}: {INSTALL_HINT}")
