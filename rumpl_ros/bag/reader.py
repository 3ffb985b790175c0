"""Reading rosbag2 bags (folders with ``metadata.yaml``) and bare ``.mcap`` files with rosbags.

:class:`BagReader` is a context manager over ``rosbags.highlevel.AnyReader``.
Message types come from the schemas embedded in the bag (rosbag2 MCAP always
has them); bags without schemas fall back to the typestore passed in
(default :func:`msg_adapters.make_typestore`: ROS 2 Jazzy plus ``yolo_msgs``
and ``hri_msgs``). Every rosbags or storage error, when opening or while
iterating, is re-raised as :class:`~rumpl_ros.bag.errors.BagError` naming the
file, so a truncated or corrupt bag gives one clear line instead of a traceback.

Times are integer nanoseconds: ``log_time_ns`` is when the recorder received
the message; sync and replay use the header stamps (:func:`header_stamp_ns`).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, NamedTuple

from .errors import BagError

__all__ = ["BagMessage", "BagReader", "BagTopic", "header_stamp_ns"]


class BagTopic(NamedTuple):
    """One topic of a bag.

    Attributes:
        name: topic name.
        msgtype: ROS type name, e.g. ``sensor_msgs/msg/CameraInfo``.
        count: number of messages.
        msgdef: the embedded ``ros2msg`` definition ('' when none).
        digest: the type hash (RIHS01) stored with it ('' when none).
    """

    name: str
    msgtype: str
    count: int
    msgdef: str
    digest: str


class BagMessage(NamedTuple):
    """One serialized message: topic, type, log (receive) time in ns and the CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    raw: bytes


def _storage_errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag2 import ReaderError
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    # Low-level parse failures of damaged files surface as these too.
    return (AnyReaderError, ReaderError, SerdeError, TypesysError, struct.error, EOFError, ValueError, KeyError,
            IndexError, UnicodeDecodeError, OSError)


def _describe(exc: BaseException) -> str:
    text = (str(exc).strip() or type(exc).__name__).splitlines()[0]
    if "end magic" in text.lower():
        text += " (the file is cut short: the recording did not finish; `mcap recover` can salvage its messages)"
    return text


class BagReader:
    """Read a bag folder or a bare ``.mcap`` file (context manager).

    Args:
        path: the bag folder (with ``metadata.yaml``) or ``.mcap``/``.db3`` file.
        typestore: typestore used only when the bag embeds no definitions.

    Raises:
        BagError: missing, truncated or corrupt bag (message names the file).
    """

    def __init__(self, path: str | Path, typestore: Any = None) -> None:
        self.path = Path(path)
        self._default_typestore = typestore
        self._reader: Any = None

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        self.close()
        return False

    def open(self) -> None:
        from rosbags.highlevel import AnyReader

        from msg_adapters import make_typestore

        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag (file or folder)")
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            raise BagError(f"{self.path}: a folder without metadata.yaml is not a rosbag2 bag")
        if self.path.is_file() and self.path.suffix.lower() not in (".mcap", ".db3"):
            raise BagError(f"{self.path}: not a bag: expected a rosbag2 folder, an .mcap or a .db3 file")
        typestore = self._default_typestore if self._default_typestore is not None else make_typestore()
        try:
            reader = AnyReader([self.path], default_typestore=typestore)
            reader.open()
        except _storage_errors() as exc:
            raise BagError(f"{self.path}: cannot read bag (truncated or corrupt?): {_describe(exc)}") from None
        self._reader = reader

    def close(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            try:
                reader.close()
            except _storage_errors():
                pass

    def _open_reader(self) -> Any:
        if self._reader is None:
            raise BagError(f"{self.path}: bag is not open")
        return self._reader

    @property
    def typestore(self) -> Any:
        """The typestore built from the bag's embedded definitions."""
        return self._open_reader().typestore

    @property
    def topics(self) -> dict[str, BagTopic]:
        """Topic name -> :class:`BagTopic`, sorted by name."""
        reader = self._open_reader()
        out: dict[str, BagTopic] = {}
        for conn in sorted(reader.connections, key=lambda c: c.topic):
            prev = out.get(conn.topic)
            count = conn.msgcount + (prev.count if prev else 0)
            if prev is not None and prev.msgtype != conn.msgtype:
                raise BagError(f"{self.path}: topic {conn.topic!r} has two types, {prev.msgtype} and {conn.msgtype}")
            out[conn.topic] = BagTopic(conn.topic, conn.msgtype, count, conn.msgdef.data or "", conn.digest or "")
        return out

    @property
    def start_time_ns(self) -> int:
        return int(self._open_reader().start_time)

    @property
    def end_time_ns(self) -> int:
        return int(self._open_reader().end_time)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order, optionally only of ``topics``.

        Raises:
            BagError: the storage is damaged (e.g. truncated in the middle of a chunk).
        """
        reader = self._open_reader()
        wanted = None if topics is None else set(topics)
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        try:
            for conn, log_time_ns, raw in reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, int(log_time_ns), bytes(raw))
        except _storage_errors() as exc:
            raise BagError(f"{self.path}: cannot read messages (truncated or corrupt?): {_describe(exc)}") from None
        except Exception as exc:  # zstd/lz4 and other codecs raise their own types
            if type(exc).__module__.split(".")[0] in ("zstandard", "lz4", "rosbags", "ruamel"):
                raise BagError(f"{self.path}: cannot read messages (truncated or corrupt?): "
                               f"{_describe(exc)}") from None
            raise

    def deserialize(self, message: BagMessage) -> Any:
        """The message as a rosbags dataclass (fields as in the ``.msg``; numeric arrays are numpy).

        Raises:
            BagError: the bytes do not decode as ``message.msgtype``.
        """
        try:
            return self._open_reader().deserialize(message.raw, message.msgtype)
        except _storage_errors() as exc:
            raise BagError(f"{self.path}: topic {message.topic!r}: cannot decode a {message.msgtype} message at "
                           f"log time {message.log_time_ns} ns: {_describe(exc)}") from None


def header_stamp_ns(msg: Any) -> int | None:
    """``header.stamp`` in integer nanoseconds; for ``tf2_msgs/TFMessage`` the first transform's; else None."""
    header = getattr(msg, "header", None)
    if header is None:
        transforms = getattr(msg, "transforms", None)
        if transforms:
            header = getattr(transforms[0], "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
