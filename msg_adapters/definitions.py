"""The bundled ``.msg`` definitions of ``yolo_msgs`` and ``hri_msgs``, and rosbags typestores with them.

The files under ``msg_adapters/msg/<package>/<Type>.msg`` are the upstream
interface definitions (yolo_ros ``yolo_msgs``; ROS4HRI ``hri_msgs``, ROS 2 branch
with the fixed-size ``NormalizedPointOfInterest2D[18]`` skeleton). They let bags
with these types be written and read without any ROS package installed, and are
the sources :mod:`msg_adapters.interface_build` builds rclpy packages from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import AdapterError

__all__ = [
    "CUSTOM_PACKAGES",
    "TF_PACKAGES",
    "make_typestore",
    "message_definitions",
    "msg_directory",
    "register_custom_types",
]

#: Interface packages whose definitions ship with this package.
CUSTOM_PACKAGES: tuple[str, ...] = ("hri_msgs", "yolo_msgs")
#: ROS 2 interface packages that are not on PyPI, with the subset of definitions the node uses
#: (``msg/tf2_msgs/TFMessage.msg``): built for tests by :mod:`msg_adapters.interface_build`
#: (``packages=TF_PACKAGES``). Not registered in typestores: rosbags knows tf2_msgs already.
TF_PACKAGES: tuple[str, ...] = ("tf2_msgs",)


def msg_directory() -> Path:
    """Folder holding ``<package>/<Type>.msg`` for each of :data:`CUSTOM_PACKAGES`."""
    return Path(__file__).resolve().parent / "msg"


def message_definitions(packages: tuple[str, ...] = CUSTOM_PACKAGES) -> dict[str, str]:
    """``{'yolo_msgs/msg/Detection': '<.msg text>', ...}`` for the given packages, sorted by name."""
    root = msg_directory()
    out: dict[str, str] = {}
    for package in packages:
        folder = root / package
        files = sorted(folder.glob("*.msg"))
        if not files:
            raise AdapterError(f"no .msg definitions for {package!r} under {folder}")
        for path in files:
            out[f"{package}/msg/{path.stem}"] = path.read_text(encoding="utf-8")
    return out


def register_custom_types(typestore: Any, packages: tuple[str, ...] = CUSTOM_PACKAGES) -> None:
    """Register the bundled ``yolo_msgs`` / ``hri_msgs`` types in a rosbags ``Typestore``.

    Idempotent: types already registered with the same definition are kept.

    Raises:
        AdapterError: the store already holds one of these types with a different definition.
    """
    from rosbags.typesys import get_types_from_msg

    types: dict[str, Any] = {}
    for name, text in message_definitions(packages).items():
        types.update(get_types_from_msg(text, name))
    try:
        typestore.register(types)
    except Exception as exc:  # rosbags raises TypesysError; keep its message, name ours
        raise AdapterError(f"cannot register {', '.join(packages)} types in the typestore: {exc}") from None


def make_typestore() -> Any:
    """A rosbags typestore of ROS 2 Jazzy (Humble on older rosbags) with the custom types registered."""
    from rosbags.typesys import Stores, get_typestore

    store = getattr(Stores, "ROS2_JAZZY", None) or Stores.ROS2_HUMBLE
    typestore = get_typestore(store)
    register_custom_types(typestore)
    return typestore
