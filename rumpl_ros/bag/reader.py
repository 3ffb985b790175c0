"""Reading rosbag2 bags (folders with ``metadata.yaml``) and bare ``.mcap`` files with rosbags.

:class:`BagReader` is a context manager over ``rosbags.highlevel.AnyReader``.
Message types come from the schemas embedded in the bag (rosbag2 MCAP always
has them); bags without schemas fall back to the typestore passed in
(default :func:`msg_adapters.make_typestore`: ROS 2 Jazzy plus ``yolo_msgs``
and ``hri_msgs``). Every rosbags or storage error, when opening or while
iterating, is re-raised as :class:`~rumpl_ros.bag.errors.BagError` naming the
file, so a truncated or corrupt bag gives one clear line instead of a traceback.
MCAP files are read chunk by chunk: a chunk that cannot be read raises
:class:`DamagedBagError` naming the file and the chunk, or, with
``BagReader(path, skip_damaged=True)``, is skipped and listed in
:attr:`BagReader.damaged` with the messages it held.

Times are integer nanoseconds: ``log_time_ns`` is when the recorder received
the message; sync and replay use the header stamps (:func:`header_stamp_ns`).

A ``.mcap`` file without its footer (a recording that was killed, or cut by a power
loss) is read from a temporary copy of its complete records (:mod:`.recovery`); how much
was kept is in :attr:`BagReader.recovered` and logged as a warning. A bag folder of an
unfinished recording (one ``.mcap``, no ``metadata.yaml`` yet) is read as its file.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable, Iterator
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, NamedTuple

from .errors import BagError
from .recovery import Recovery, has_footer, recover_mcap

__all__ = ["BagMessage", "BagReader", "BagTopic", "DamagedBagError", "DamagedChunk", "header_stamp_ns"]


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
        skip_damaged: an MCAP chunk that cannot be read (decompression error, checksum
            mismatch, truncated record) is skipped and recorded in :attr:`damaged`
            instead of ending :meth:`messages` with :class:`DamagedBagError`.

    Raises:
        BagError: missing, truncated or corrupt bag (message names the file).
    """

    def __init__(self, path: str | Path, typestore: Any = None, *, skip_damaged: bool = False) -> None:
        self.path = Path(path)
        self._default_typestore = typestore
        self._reader: Any = None
        self._scratch: Path | None = None
        #: What was read of a ``.mcap`` without its footer (:class:`~.recovery.Recovery`); None for a complete bag.
        self.recovered: Recovery | None = None
        self.skip_damaged = skip_damaged
        #: The damaged chunks :meth:`messages` skipped (with ``skip_damaged``), in the order met.
        self.damaged: list[DamagedChunk] = []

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
        source = self.path
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            files = sorted(self.path.glob("*.mcap"))
            if len(files) != 1:
                raise BagError(f"{self.path}: a folder without metadata.yaml is not a rosbag2 bag")
            source = files[0]  # an unfinished recording: metadata.yaml is written when it ends
        if source.is_file() and source.suffix.lower() not in (".mcap", ".db3"):
            raise BagError(f"{self.path}: not a bag: expected a rosbag2 folder, an .mcap or a .db3 file")
        if source.is_file() and source.suffix.lower() == ".mcap" and not has_footer(source):
            source = self._recovered_copy(source)
        typestore = self._default_typestore if self._default_typestore is not None else make_typestore()
        try:
            reader = AnyReader([source], default_typestore=typestore)
            reader.open()
        except _storage_errors() as exc:
            self._drop_recovered_copy()
            raise BagError(f"{self.path}: cannot read bag (truncated or corrupt?): {_describe(exc)}") from None
        self._reader = reader

    def _recovered_copy(self, source: Path) -> Path:
        """A temporary valid copy of the complete records of ``source``, an MCAP file without its footer."""
        import logging
        import tempfile

        try:
            self._scratch = Path(tempfile.mkdtemp(prefix="rumpl-recovered-"))
            copy = self._scratch / source.name
            recovery = recover_mcap(source, copy)
        except OSError as exc:
            self._drop_recovered_copy()
            raise BagError(f"{self.path}: cannot read bag (cut short, and no room for a recovered copy?): "
                           f"{exc.strerror or exc}") from None
        except BagError:
            self._drop_recovered_copy()
            raise
        if recovery.messages == 0:
            self._drop_recovered_copy()
            raise BagError(f"{self.path}: cannot read bag (truncated: the file is cut short before its first "
                           "complete chunk; no messages to recover)")
        self.recovered = recovery
        logging.getLogger("rumpl.bag.reader").warning(
            "%s: no footer (the recording did not finish): read its %d complete chunk(s), %d message(s) "
            "recovered, %d byte(s) at the end left out%s", self.path, recovery.chunks, recovery.messages,
            recovery.dropped_bytes, f"; {recovery.damaged_chunks} damaged chunk(s) ({recovery.damaged_bytes} "
            "bytes) skipped" if recovery.damaged_chunks else "")
        return copy

    def _drop_recovered_copy(self) -> None:
        scratch, self._scratch = self._scratch, None
        if scratch is not None:
            import shutil

            shutil.rmtree(scratch, ignore_errors=True)

    def close(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            try:
                reader.close()
            except _storage_errors():
                pass
        self._drop_recovered_copy()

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
            DamagedBagError: an MCAP chunk cannot be read (the message names the file and the
                chunk); with ``skip_damaged`` the chunk is skipped and added to :attr:`damaged`.
            BagError: the storage is damaged otherwise (e.g. truncated in the middle of a record).
        """
        reader = self._open_reader()
        _watch_chunks(reader, self._on_damaged_chunk)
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
            if type(exc).__module__.split(".")[0] in ("zstandard", "lz4", "rosbags", "ruamel", "backports",
                                                      "compression", "_zstd"):
                raise BagError(f"{self.path}: cannot read messages (truncated or corrupt?): "
                               f"{_describe(exc)}") from None
            raise

    @property
    def messages_lost(self) -> int:
        """Messages (of the topics read) in the damaged chunks skipped so far."""
        return sum(d.messages for d in self.damaged)

    def _on_damaged_chunk(self, chunk: DamagedChunk) -> None:
        if not self.skip_damaged:
            raise DamagedBagError(f"{chunk.file}: damaged {chunk.describe()}: {chunk.reason}", chunk)
        self.damaged.append(chunk)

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


class DamagedChunk(NamedTuple):
    """An MCAP chunk that could not be read.

    Attributes:
        file: the MCAP file that holds it.
        index: its place in the file's chunk index (0: the first chunk).
        chunks: how many chunks the file has.
        offset: byte offset of the chunk record in the file.
        total: messages it holds, of every topic.
        messages: messages of the topics being read that it holds (lost when skipped).
        topics: those messages per topic.
        reason: what is wrong (decompression error, checksum mismatch, truncated record, ...).
    """

    file: str
    index: int
    chunks: int
    offset: int
    total: int
    messages: int
    topics: dict[str, int]
    reason: str

    def describe(self) -> str:
        """``chunk 2 of 5 at byte offset 1048620 (1991 messages)``: the chunk's place and all its messages."""
        return (f"chunk {self.index + 1} of {self.chunks} at byte offset {self.offset} "
                f"({self.total} message{'' if self.total == 1 else 's'})")


class DamagedBagError(BagError):
    """An MCAP chunk cannot be read; ``chunk`` says which (:class:`DamagedChunk`)."""

    def __init__(self, message: str, chunk: DamagedChunk) -> None:
        super().__init__(message)
        self.chunk = chunk


def _watch_chunks(reader: Any, on_damaged: Callable[[DamagedChunk], None]) -> None:
    """Read the MCAP storages of an open ``AnyReader`` chunk by chunk, with ``on_damaged`` for bad chunks.

    rosbags merges every chunk of a file into one stream, so a chunk that fails to
    decompress (or fails its checksum, or is cut short) ends the whole iteration with
    a codec-specific error that does not say where. Each ``McapReader`` storage (of a
    bare ``.mcap`` file or of a bag folder) gets :func:`_chunk_messages` as its
    ``messages`` (on the instance only): the same merge, with every chunk guarded.
    """
    from rosbags.rosbag2.storage_mcap import McapReader

    for sub in getattr(reader, "readers", ()):
        storage = getattr(sub, "storage", None)
        for store in getattr(storage, "storages", None) or [storage]:
            if isinstance(store, McapReader) and "messages" not in vars(store):
                store.messages = partial(_chunk_messages, store, on_damaged)


def _chunk_messages(storage: Any, on_damaged: Callable[[DamagedChunk], None], connections: Any,
                    start: int | None = None, stop: int | None = None) -> Iterator[tuple[Any, int, bytes]]:
    """``McapReader.messages`` of an indexed file, each chunk guarded (see :func:`_watch_chunks`)."""
    import heapq

    from rosbags.rosbag2.storage_mcap import McapReader, msgsrc

    if not storage.chunks:  # no chunk index: rosbags scans the file record by record
        yield from McapReader.messages(storage, connections, start, stop)
        return
    channels = {conn.id: conn for conn in connections}
    sources = []
    for index, chunk in enumerate(storage.chunks):
        if ((start is not None and chunk.message_end_time + 1 <= start)
                or (stop is not None and chunk.message_start_time >= stop)
                or not any(chunk.channel_count.get(cid, 0) for cid in channels)):
            continue
        src = msgsrc(chunk, channels, chunk.message_start_time if start is None else start,
                     chunk.message_end_time + 1 if stop is None else stop, storage.bio)
        sources.append(_guarded_chunk(src, storage, index, chunk, channels, on_damaged,
                                      whole=start is None and stop is None))
    for log_time, offset, connection, data in heapq.merge(*sources):
        if offset:  # (offset 0: the marker each chunk yields before it is read)
            yield connection, log_time, data


def _guarded_chunk(src: Iterator[Any], storage: Any, index: int, chunk: Any, channels: dict[int, Any],
                   on_damaged: Callable[[DamagedChunk], None], *, whole: bool) -> Iterator[Any]:
    """The messages of one chunk; a failure to read it goes to ``on_damaged`` (which raises or lets it go).

    A chunk is decompressed and parsed whole before its first message is yielded, so a
    chunk that fails loses exactly the messages its index entry counts. Damage can also
    decompress and parse without an error (zstd frames carry no checksum; rosbags skips
    records it does not expect and messages whose time or channel is off): when the whole
    chunk is read (``whole``), fewer messages than its index counts is damage too.
    """
    seen: dict[int, int] = {}
    try:
        for item in src:
            if item.connection is not None:
                seen[item.connection.id] = seen.get(item.connection.id, 0) + 1
            yield item
    except Exception as exc:  # zstd/lz4 errors, rosbags' ReaderError (checksum, size, truncated record), struct
        reason = _describe(exc)
        if type(exc).__name__ != "ReaderError":
            reason = f"{type(exc).__name__}: {reason}"
    else:
        if not whole:
            return
        expected = sum(n for cid, n in chunk.channel_count.items() if cid in channels)
        if sum(seen.values()) >= expected:
            return
        reason = (f"{expected - sum(seen.values())} of the {expected} messages its index lists are missing "
                  "(damaged records)")
    lost = {channels[cid].topic: n - seen.get(cid, 0) for cid, n in chunk.channel_count.items()
            if cid in channels and n > seen.get(cid, 0)}
    on_damaged(DamagedChunk(str(storage.path), index, len(storage.chunks), int(chunk.chunk_start_offset),
                            sum(chunk.channel_count.values()), sum(lost.values()), lost, reason))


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
