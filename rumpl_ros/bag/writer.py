"""Writing rosbag2 MCAP bags with rosbags (no ROS installation needed).

:class:`BagWriter` is a context manager over ``rosbags.rosbag2.Writer`` with
storage ``mcap``, rosbag2 metadata version 8 (readable by Humble and later),
schema encoding ``ros2msg`` and CDR messages. A path ending in ``.mcap`` gives
a single bare MCAP file (written in a temporary bag folder next to it, then
moved into place, so a failed run never leaves a half-written file); any other
path gives a rosbag2 bag folder (``metadata.yaml`` + ``<name>.mcap``).

:class:`StreamingBagWriter` is the recorder's writer (``rumpl record``): it writes
into the final file from the start, closes an MCAP chunk at every :meth:`~StreamingBagWriter.sync`
(the recorder calls it about once a second) and syncs it to the disk, so after a kill or a
power loss the file holds every message up to the last sync; only its summary and footer
are missing, and :class:`~rumpl_ros.bag.reader.BagReader` reads such a file (its complete
records).

Example::

    from msg_adapters import RosbagsTypes, make_typestore
    typestore = make_typestore()
    with BagWriter('out.mcap', typestore) as bag:
        bag.add_topic('/chatter', 'std_msgs/msg/String')
        bag.write('/chatter', 1_000_000_000, RosbagsTypes(typestore).new('std_msgs/msg/String', data='hi'))
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

from .errors import BagError

__all__ = ["LATCHED", "RELIABLE", "SENSOR_DATA", "BagWriter", "StreamingBagWriter", "qos_profile"]

#: Offered QoS names understood by :func:`qos_profile`.
RELIABLE, LATCHED, SENSOR_DATA = "reliable", "latched", "sensor_data"


def qos_profile(kind: str, depth: int = 10) -> Any:
    """A rosbags ``Qos`` record: ``'reliable'`` (volatile), ``'latched'`` (reliable, transient local,
    depth 1, as ``/tf_static`` publishers offer) or ``'sensor_data'`` (best effort, volatile)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    if kind == LATCHED:
        reliability, durability, depth = QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1
    elif kind == RELIABLE:
        reliability, durability = QosReliability.RELIABLE, QosDurability.VOLATILE
    elif kind == SENSOR_DATA:
        reliability, durability = QosReliability.BEST_EFFORT, QosDurability.VOLATILE
    else:
        raise ValueError(f"unknown QoS kind {kind!r}; expected {RELIABLE!r}, {LATCHED!r} or {SENSOR_DATA!r}")
    return Qos(QosHistory.KEEP_LAST, depth, reliability, durability, zero, zero, QosLiveliness.AUTOMATIC, zero,
               False)


class BagWriter:
    """Write a rosbag2 MCAP bag (context manager).

    Args:
        path: ``*.mcap`` for one bare MCAP file, anything else for a bag folder.
        typestore: rosbags typestore that knows every type written with :meth:`write`
            (e.g. :func:`msg_adapters.make_typestore`); passed in, never global.
        overwrite: replace an existing file or folder at ``path``.
        compress: zstd-compress the MCAP chunks (rosbag2's own readers and the
            ``mcap`` library read them).

    Raises:
        BagError: ``path`` exists (without ``overwrite``), a topic is added twice
            or with an unknown type, or the storage cannot be written.
    """

    def __init__(self, path: str | Path, typestore: Any, *, overwrite: bool = False, compress: bool = True) -> None:
        self.path = Path(path)
        self.typestore = typestore
        self.overwrite = overwrite
        self.compress = compress
        self.bare = self.path.suffix.lower() == ".mcap"
        self._writer: Any = None
        self._folder: Path | None = None
        self._scratch: Path | None = None
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    # ------------------------------------------------------------------ context
    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def open(self) -> None:
        """Create the bag (called by ``with``)."""
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError

        if self.path.exists() and not self.overwrite:
            raise BagError(f"{self.path}: exists already (pass overwrite=True / --force to replace it)")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create the parent folder: {exc.strerror or exc}") from None
        if self.bare:
            # A private folder beside the target; the bag inside is named like the target, so the path that
            # rosbags embeds in the file is ``<name>.mcap`` and equal inputs give byte-identical files.
            try:
                self._scratch = Path(tempfile.mkdtemp(prefix=f".{self.path.stem}.", dir=self.path.parent))
            except OSError as exc:
                raise BagError(f"{self.path}: cannot create a temporary folder beside it: {exc.strerror or exc}"
                               ) from None
            self._folder = self._scratch / self.path.stem
        else:
            if self.path.exists():
                self._remove(self.path)
            self._folder = self.path
        try:
            writer = Writer(self._folder, version=8, storage_plugin=StoragePlugin.MCAP)
            if self.compress:
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: cannot create bag: {exc}") from None
        self._writer = writer

    @staticmethod
    def _remove(path: Path) -> None:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()

    def close(self) -> None:
        """Finish the bag: write the MCAP summary and ``metadata.yaml``; move a bare file into place."""
        if self._writer is None:
            return
        from rosbags.rosbag2 import WriterError

        writer, self._writer = self._writer, None
        try:
            writer.close()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: cannot finish bag: {exc}") from None
        if self.bare and self._folder is not None:
            produced = self._folder / f"{self._folder.name}.mcap"
            try:
                if self.path.exists():
                    self._remove(self.path)
                os.replace(produced, self.path)
            except OSError as exc:
                raise BagError(f"{self.path}: cannot move the finished MCAP file into place: {exc}") from None
            finally:
                shutil.rmtree(self._scratch or self._folder, ignore_errors=True)

    def abort(self) -> None:
        """Drop a partly written bag (called by ``with`` on an exception)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            with contextlib.suppress(Exception):  # the bag is being discarded anyway
                writer.close()
        if self._scratch is not None or self._folder is not None:
            shutil.rmtree(self._scratch or self._folder, ignore_errors=True)

    # ------------------------------------------------------------------ topics and messages
    def add_topic(self, topic: str, msgtype: str, *, qos: str = RELIABLE, msgdef: str | None = None,
                  rihs01: str | None = None) -> None:
        """Declare a topic before writing to it.

        Args:
            topic: topic name, e.g. ``/cam0/keypoints``.
            msgtype: ROS type name, e.g. ``sensor_msgs/msg/PointCloud2``.
            qos: offered QoS (:func:`qos_profile` kind), stored in the bag for players.
            msgdef, rihs01: the ``ros2msg`` definition and type hash, for types the
                typestore lacks (e.g. copied from another bag); default from the typestore.
        """
        from rosbags.rosbag2 import WriterError

        if self._writer is None:
            raise BagError(f"{self.path}: bag is not open")
        if topic in self._connections:
            raise BagError(f"{self.path}: topic {topic!r} added twice")
        if msgdef is None and msgtype not in self.typestore.types:
            raise BagError(f"{self.path}: topic {topic!r}: message type {msgtype!r} is not in the typestore")
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=self.typestore, msgdef=msgdef, rihs01=rihs01,
                offered_qos_profiles=[qos_profile(qos)])
        except (WriterError, KeyError, ValueError) as exc:
            raise BagError(f"{self.path}: topic {topic!r} ({msgtype}): {exc}") from None
        self.counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, log_time_ns: int, msg: Any) -> None:
        """Serialize ``msg`` (a dataclass of the typestore) to CDR and write it at ``log_time_ns``."""
        conn = self._connection(topic)
        try:
            raw = self.typestore.serialize_cdr(msg, conn.msgtype)
        except Exception as exc:  # rosbags raises SerdeError and plain TypeErrors for wrong field types
            raise BagError(f"{self.path}: topic {topic!r}: cannot serialize {conn.msgtype}: {exc}") from None
        self._write(conn, topic, log_time_ns, raw)

    def write_raw(self, topic: str, log_time_ns: int, raw: bytes | memoryview) -> None:
        """Write an already serialized CDR message (e.g. from ``rclpy`` raw subscriptions)."""
        self._write(self._connection(topic), topic, log_time_ns, raw)

    def _connection(self, topic: str) -> Any:
        conn = self._connections.get(topic)
        if conn is None:
            raise BagError(f"{self.path}: topic {topic!r} was not added (BagWriter.add_topic)")
        return conn

    def _write(self, conn: Any, topic: str, log_time_ns: int, raw: bytes | memoryview) -> None:
        from rosbags.rosbag2 import WriterError

        if self._writer is None:
            raise BagError(f"{self.path}: bag is not open")
        try:
            self._writer.write(conn, int(log_time_ns), bytes(raw))
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: topic {topic!r}: cannot write: {exc}") from None
        self.counts[topic] += 1


class StreamingBagWriter:
    """Write a recording into its final MCAP file as it goes, readable after a crash (``rumpl record``).

    Unlike :class:`BagWriter` there is no temporary file moved into place at the end: a
    recording that is killed must leave what it recorded. Messages are collected in an MCAP
    chunk; :meth:`sync` closes the chunk (the first one also holds the schemas and channels),
    flushes the file and syncs it (``os.fsync``). :meth:`close` writes the summary and the footer (and,
    for a bag folder, ``metadata.yaml``). A file cut short after a sync lacks only those;
    :class:`~rumpl_ros.bag.reader.BagReader` reads its complete chunks.

    Log times must not decrease (a file without its index is read in file order); the
    recorder writes receive times, which it keeps monotonic.

    Args:
        path: ``*.mcap`` for one bare MCAP file, anything else for a bag folder
            (``<name>.mcap`` inside it, ``metadata.yaml`` written by :meth:`close`).
        typestore: rosbags typestore with the definitions of the topics' types.
        overwrite: replace an existing file or folder at ``path``.
        compress: zstd-compress the chunks.
        chunk_size: a chunk is also closed once it holds this many bytes.

    Raises:
        BagError: ``path`` exists (without ``overwrite``), a topic is added twice or with an
            unknown type, or the file cannot be written.
    """

    def __init__(self, path: str | Path, typestore: Any, *, overwrite: bool = False, compress: bool = True,
                 chunk_size: int = 1 << 20) -> None:
        self.path = Path(path)
        self.typestore = typestore
        self.overwrite = overwrite
        self.compress = compress
        self.chunk_size = int(chunk_size)
        self.bare = self.path.suffix.lower() == ".mcap"
        self.file_path = self.path if self.bare else self.path / f"{self.path.name}.mcap"
        self._file: Any = None
        self._mcap: Any = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, tuple[str, str, str]] = {}  # topic -> (msgtype, QoS yaml, RIHS01)
        self.counts: dict[str, int] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None

    def __enter__(self) -> StreamingBagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        self.close()  # also on an exception: what was recorded is kept
        return False

    def open(self) -> None:
        """Create the file (header written and synced at once)."""
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        from rumpl_ros import __version__

        if self.path.exists() and not self.overwrite:
            raise BagError(f"{self.path}: exists already (pass overwrite=True / --force to replace it)")
        try:
            if self.path.exists():
                BagWriter._remove(self.path)
            self.file_path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.file_path, "xb")  # noqa: SIM115 (kept open until close())
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create bag: {exc.strerror or exc}") from None
        self._mcap = McapWriter(self._file, chunk_size=self.chunk_size,
                                compression=CompressionType.ZSTD if self.compress else CompressionType.NONE)
        self._mcap.start(profile="ros2", library=f"rumpl_ros {__version__}")
        self.sync()

    def add_topic(self, topic: str, msgtype: str, *, qos: str = RELIABLE) -> None:
        """Declare a topic (its schema and channel go into the next chunk)."""
        from rosbags.rosbag2.metadata import dump_qos_v8

        if self._mcap is None:
            raise BagError(f"{self.path}: bag is not open")
        if topic in self._channels:
            raise BagError(f"{self.path}: topic {topic!r} added twice")
        if msgtype not in self.typestore.types:
            raise BagError(f"{self.path}: topic {topic!r}: message type {msgtype!r} is not in the typestore")
        try:
            msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            rihs01 = self.typestore.hash_rihs01(msgtype)
        except Exception as exc:  # rosbags raises its own error types for incomplete definitions
            raise BagError(f"{self.path}: topic {topic!r} ({msgtype}): {exc}") from None
        if msgtype not in self._schemas:
            encoding = "ros2idl" if msgdef.startswith("=" * 80 + "\nIDL: ") else "ros2msg"
            self._schemas[msgtype] = self._mcap.register_schema(msgtype, encoding, msgdef.encode())
        qos_yaml = dump_qos_v8([qos_profile(qos)])
        self._channels[topic] = self._mcap.register_channel(
            topic, "cdr", self._schemas[msgtype], {"offered_qos_profiles": qos_yaml})
        self._topics[topic] = (msgtype, qos_yaml, rihs01)
        self.counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def write_raw(self, topic: str, log_time_ns: int, raw: bytes | memoryview) -> None:
        """Append one serialized CDR message at ``log_time_ns`` (not before the previous one)."""
        if self._mcap is None:
            raise BagError(f"{self.path}: bag is not open")
        channel = self._channels.get(topic)
        if channel is None:
            raise BagError(f"{self.path}: topic {topic!r} was not added (StreamingBagWriter.add_topic)")
        t = int(log_time_ns)
        try:
            self._mcap.add_message(channel, log_time=t, data=bytes(raw), publish_time=t)
        except OSError as exc:
            raise BagError(f"{self.path}: topic {topic!r}: cannot write: {exc.strerror or exc}") from None
        self.counts[topic] += 1
        self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
        self.end_ns = t if self.end_ns is None else max(self.end_ns, t)

    def sync(self) -> None:
        """Close the open chunk and put everything written so far on the disk (flush + fsync)."""
        if self._mcap is None:
            return
        try:
            self._mcap.flush()
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise BagError(f"{self.path}: cannot write: {exc.strerror or exc}") from None

    def close(self) -> None:
        """Finish the file: last chunk, summary, footer (a bag folder also gets ``metadata.yaml``)."""
        if self._mcap is None:
            return
        mcap, self._mcap = self._mcap, None
        try:
            mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            if not self.bare:
                self._write_metadata()
        except OSError as exc:
            raise BagError(f"{self.path}: cannot finish bag: {exc.strerror or exc}") from None

    def _write_metadata(self) -> None:
        """``metadata.yaml`` (rosbag2 version 8) of a bag folder, as :class:`BagWriter`'s rosbags writer has it."""
        from io import StringIO

        from ruamel.yaml import YAML

        start = self.start_ns or 0
        duration = (self.end_ns - start) if self.end_ns is not None else 0
        total = sum(self.counts.values())
        info = {
            "version": 8,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.file_path.name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": {"name": topic, "type": msgtype, "serialization_format": "cdr",
                                    "offered_qos_profiles": qos_yaml, "type_description_hash": rihs01},
                 "message_count": self.counts[topic]}
                for topic, (msgtype, qos_yaml, rihs01) in self._topics.items()],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": self.file_path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": None,
            "ros_distro": "rosbags",
        }
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        text = StringIO()
        yaml.dump({"rosbag2_bagfile_information": info}, text)
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(text.getvalue(), "utf8")
        os.replace(tmp, self.path / "metadata.yaml")
