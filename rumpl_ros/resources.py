"""Locate the package's installed data: default model, config files, demo bag.

Lookup order, so that the same code works for every way of installing:

1. the ament index (``colcon build`` then ``source install/setup.bash``);
2. ``<sys.prefix>/share/rumpl_ros`` (``pip install .`` into a virtualenv);
3. the source checkout next to this file (``pip install -e .``, or no install).
"""

from __future__ import annotations

import sys
from functools import cache
from pathlib import Path

__all__ = [
    "PACKAGE_NAME",
    "ResourceNotFoundError",
    "config_path",
    "default_model_path",
    "demo_bag_path",
    "share_directory",
]

PACKAGE_NAME = "rumpl_ros"
DEFAULT_MODEL_FILE = "rumpl_default.ts"
DEMO_BAG_FILE = "demo.mcap"


class ResourceNotFoundError(FileNotFoundError):
    """A file the package ships could not be found in any install location."""


def _ament_share() -> Path | None:
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(PACKAGE_NAME))
    except (PackageNotFoundError, ValueError, LookupError, OSError):
        return None


def _candidates() -> list[Path]:
    found: list[Path] = []
    ament = _ament_share()
    if ament is not None:
        found.append(ament)
    found.append(Path(sys.prefix) / "share" / PACKAGE_NAME)
    source_root = Path(__file__).resolve().parent.parent
    if (source_root / "package.xml").is_file():
        found.append(source_root)
    return found


@cache
def share_directory() -> Path:
    """The first install location that holds ``package.xml``.

    Raises:
        ResourceNotFoundError: when no location has it (a broken install).
    """
    for candidate in _candidates():
        if (candidate / "package.xml").is_file():
            return candidate
    searched = ", ".join(str(c) for c in _candidates())
    raise ResourceNotFoundError(f"rumpl_ros share directory not found (searched: {searched})")


def _find(relative: str) -> Path:
    searched = []
    for candidate in _candidates():
        path = candidate / relative
        if path.exists():
            return path
        searched.append(str(path))
    raise ResourceNotFoundError(f"{relative} not found; searched: {', '.join(searched)}")


def config_path(name: str) -> Path:
    """Path of a shipped config file, e.g. ``config_path('lifter.yaml')``."""
    return _find(f"config/{name}")


def default_model_path() -> Path:
    """Path of the shipped TorchScript lifter (``resource/models/rumpl_default.ts``)."""
    return _find(f"resource/models/{DEFAULT_MODEL_FILE}")


def demo_bag_path() -> Path:
    """Path of the shipped demo recording (``resource/bags/demo.mcap``)."""
    return _find(f"resource/bags/{DEMO_BAG_FILE}")
