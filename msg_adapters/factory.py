"""Message factories: one builder code path for rclpy messages and rosbags dataclasses.

Output builders never import a message class themselves; they ask a factory for
``factory.new('sensor_msgs/msg/PointCloud2', height=1, ...)``. Fields left out
get the type's defaults. Two factories exist:

* :class:`RclpyTypes` imports ``<pkg>.msg`` lazily (rclpy message packages, also
  interface packages built by :mod:`msg_adapters.interface_build`).
* :class:`RosbagsTypes` builds the dataclasses of a rosbags typestore, for
  ``typestore.serialize_cdr`` and bag writers. rosbags wants numpy arrays for
  numeric arrays, so ``uint8[]`` buffers go through :meth:`MessageFactory.uint8_array`.

Example::

    >>> from msg_adapters import RosbagsTypes, make_typestore
    >>> factory = RosbagsTypes(make_typestore())
    >>> factory.new('std_msgs/msg/Header', frame_id='world').frame_id
    'world'
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ._fields import split_stamp
from .errors import AdapterError, MessageTypeUnavailableError

__all__ = ["MessageFactory", "RclpyTypes", "RosbagsTypes", "new_duration", "new_header"]


@runtime_checkable
class MessageFactory(Protocol):
    """Builds messages by ROS type name (``'pkg/msg/Type'``)."""

    def has(self, type_name: str) -> bool:
        """Whether ``type_name`` can be built."""
        ...

    def new(self, type_name: str, /, **fields: Any) -> Any:
        """A message of ``type_name`` with ``fields`` set and the rest defaulted.

        Raises:
            MessageTypeUnavailableError: the type is unknown to this factory.
            AdapterError: a field name or value is rejected by the message class.
        """
        ...

    def uint8_array(self, data: bytes) -> Any:
        """``data`` in the form this factory's messages take for a ``uint8[]`` field."""
        ...


def _split_type_name(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise MessageTypeUnavailableError(f"{type_name!r} is not a ROS type name like 'sensor_msgs/msg/PointCloud2'")
    return parts[0], parts[1], parts[2]


class RclpyTypes:
    """Factory for rclpy (rosidl-generated Python) messages; classes are imported on first use."""

    def __init__(self) -> None:
        self._classes: dict[str, type] = {}

    def __repr__(self) -> str:
        return "RclpyTypes()"

    def message_class(self, type_name: str) -> type:
        """The message class of ``type_name``, e.g. ``sensor_msgs.msg.PointCloud2``."""
        cls = self._classes.get(type_name)
        if cls is not None:
            return cls
        package, kind, name = _split_type_name(type_name)
        try:
            module = importlib.import_module(f"{package}.{kind}")
            cls = getattr(module, name)
        except (ImportError, AttributeError) as exc:
            raise MessageTypeUnavailableError(
                f"message type {type_name!r} is not importable as {package}.{kind}.{name} ({exc}); "
                f"install or source the {package} package"
            ) from None
        self._classes[type_name] = cls
        return cls

    def has(self, type_name: str) -> bool:
        try:
            self.message_class(type_name)
        except MessageTypeUnavailableError:
            return False
        return True

    def new(self, type_name: str, /, **fields: Any) -> Any:
        cls = self.message_class(type_name)
        try:
            return cls(**fields)
        except (AssertionError, TypeError, ValueError, OverflowError) as exc:
            # rosidl setters check types with ``assert``; keep the class's own explanation.
            raise AdapterError(f"{type_name}: cannot set fields {sorted(fields)}: {exc}") from None

    def uint8_array(self, data: bytes) -> Any:
        return bytes(data)


_NUMPY_BASE = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "octet": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


class RosbagsTypes:
    """Factory for the message dataclasses of a rosbags ``Typestore`` (passed in, never global).

    Args:
        typestore: e.g. :func:`msg_adapters.make_typestore` (ROS 2 Jazzy types plus
            ``yolo_msgs`` and ``hri_msgs``).
    """

    def __init__(self, typestore: Any) -> None:
        self.typestore = typestore

    def __repr__(self) -> str:
        return f"RosbagsTypes({type(self.typestore).__name__})"

    def has(self, type_name: str) -> bool:
        return type_name in self.typestore.types

    def new(self, type_name: str, /, **fields: Any) -> Any:
        if not self.has(type_name):
            raise MessageTypeUnavailableError(
                f"message type {type_name!r} is not in the rosbags typestore; "
                "register it first (msg_adapters.register_custom_types for yolo_msgs / hri_msgs)"
            )
        _consts, fielddefs = self.typestore.fielddefs[type_name]
        names = [name for name, _ in fielddefs]
        unknown = sorted(set(fields) - set(names))
        if unknown:
            raise AdapterError(f"{type_name}: no field(s) {unknown}; fields are {names}")
        values = {name: fields[name] if name in fields else self._default(desc) for name, desc in fielddefs}
        return self.typestore.types[type_name](**values)

    def uint8_array(self, data: bytes) -> Any:
        return np.frombuffer(bytes(data), dtype=np.uint8).copy()

    def _default(self, desc: tuple[Any, Any]) -> Any:
        from rosbags.interfaces import Nodetype

        nodetype, detail = desc
        if nodetype == Nodetype.BASE:
            base = detail[0]
            if base == "string":
                return ""
            return _NUMPY_BASE[base](0).item()
        if nodetype == Nodetype.NAME:
            return self.new(detail)
        (sub_type, sub_detail), length = detail
        count = length if nodetype == Nodetype.ARRAY else 0
        if sub_type == Nodetype.BASE and sub_detail[0] != "string":
            return np.zeros(count, dtype=_NUMPY_BASE[sub_detail[0]])
        return [self._default((sub_type, sub_detail)) for _ in range(count)]


def new_header(factory: MessageFactory, stamp_ns: int, frame_id: str) -> Any:
    """A ``std_msgs/Header`` with ``stamp`` from integer nanoseconds."""
    sec, nanosec = split_stamp(stamp_ns)
    return factory.new(
        "std_msgs/msg/Header",
        stamp=factory.new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec),
        frame_id=frame_id,
    )


def new_duration(factory: MessageFactory, duration_ns: int) -> Any:
    """A ``builtin_interfaces/Duration`` from integer nanoseconds."""
    sec, nanosec = split_stamp(duration_ns, "duration_ns")
    return factory.new("builtin_interfaces/msg/Duration", sec=sec, nanosec=nanosec)
