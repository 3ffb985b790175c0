"""What can still be read of a damaged bag, and a clean copy of it (ROS-free).

Three kinds of damage are met in practice:

* a file without its footer (a recording that was killed, or cut by a power loss, after a
  sync): :class:`~rumpl_ros.bag.reader.BagReader` reads its complete records
  (:mod:`.recovery`); nothing is lost but the summary;
* a file cut short in the middle of a chunk: the same, and the partial chunk's bytes are
  left out (``Salvage.recovered.dropped_bytes``; how many messages they held cannot be known);
* bytes overwritten inside a chunk: the chunk no longer decompresses or fails its checksum
  (skipped: ``Salvage.chunks`` chunks, ``Salvage.messages`` messages lost), or, as zstd
  frames carry no checksum, it decompresses into wrong bytes; messages that then do not
  decode as their type are left out too (``Salvage.undecodable``).

:func:`readable_messages` yields what can be read, :func:`salvage_bag` writes it into a new
``.mcap`` (``rumpl bag recover``); both give a :class:`Salvage` report.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

from .errors import BagError
from .reader import BagMessage, BagReader
from .recovery import Recovery

__all__ = ["Salvage", "readable_messages", "salvage_bag", "salvage_report"]


class Salvage(NamedTuple):
    """What was read of a bag and what was lost.

    Attributes:
        kept: messages read (and, with decoding, decoded).
        chunks: damaged MCAP chunks skipped.
        messages: messages in those chunks (lost), of the topics read.
        topics: those lost messages per topic.
        undecodable: messages left out because their bytes do not decode as their type.
        recovered: for a file without its footer, what :mod:`.recovery` kept of it; else None.
        detail: one line per damaged chunk, per undecodable message, and on a missing footer.
    """

    kept: int
    chunks: int
    messages: int
    topics: dict[str, int]
    undecodable: int
    recovered: Recovery | None
    detail: list[str]

    @property
    def lost(self) -> int:
        """Messages known to be lost (damaged chunks and undecodable messages)."""
        return self.messages + self.undecodable

    def summary_line(self) -> str:
        """``damaged chunks skipped: 1, messages lost: 212, undecodable messages left out: 0`` (and a cut tail)."""
        line = (f"damaged chunks skipped: {self.chunks}, messages lost: {self.messages}, "
                f"undecodable messages left out: {self.undecodable}")
        if self.recovered is not None:
            line += (f"; file without its footer (recording not finished): {self.recovered.chunks} complete "
                     f"chunks read, {self.recovered.dropped_bytes} bytes of an incomplete record left out")
            if self.recovered.damaged_chunks:
                line += (f", {self.recovered.damaged_chunks} damaged chunks ({self.recovered.damaged_bytes} bytes, "
                         "their messages uncounted) skipped")
        return line


def readable_messages(reader: BagReader, undecodable: list[str], *, decode: bool = True,
                      topics: list[str] | None = None) -> Iterator[BagMessage]:
    """The messages of an open ``BagReader(..., skip_damaged=True)`` that can be read, in log-time order.

    With ``decode``, each message is decoded once (rosbags) and one that does not decode is
    left out, its error appended to ``undecodable``.
    """
    if not reader.skip_damaged:
        raise ValueError("readable_messages needs a BagReader opened with skip_damaged=True")
    for message in reader.messages(topics):
        if decode:
            try:
                reader.deserialize(message)
            except BagError as exc:
                undecodable.append(str(exc))
                continue
        yield message


def salvage_report(reader: BagReader, kept: int, undecodable: list[str]) -> Salvage:
    """The :class:`Salvage` of a reader after :func:`readable_messages` went through it."""
    lost: dict[str, int] = {}
    for chunk in reader.damaged:
        for topic, n in chunk.topics.items():
            lost[topic] = lost.get(topic, 0) + n
    detail = [f"{c.file}: {c.describe()}: {c.reason}" for c in reader.damaged] + list(undecodable)
    if reader.recovered is not None:
        detail.append(f"{reader.path}: no footer: read {reader.recovered.messages} messages in "
                      f"{reader.recovered.chunks} complete chunks ({reader.recovered.kept_bytes} bytes), "
                      f"{reader.recovered.dropped_bytes} bytes after them left out"
                      + (f", {reader.recovered.damaged_chunks} damaged chunks ({reader.recovered.damaged_bytes} "
                         "bytes) skipped" if reader.recovered.damaged_chunks else ""))
    return Salvage(kept, len(reader.damaged), reader.messages_lost, dict(sorted(lost.items())), len(undecodable),
                   reader.recovered, detail)


def salvage_bag(src: str | Path, dst: str | Path, *, overwrite: bool = False, compress: bool = True) -> Salvage:
    """Copy every readable message of the bag ``src`` into a new, complete ``.mcap`` file ``dst``.

    Topics keep their types, embedded definitions and QoS profile (``/tf_static`` latched);
    the bytes of each message are copied unchanged, with their log times.

    Raises:
        BagError: ``src`` cannot be read at all (not a bag, no complete header), or
            ``dst`` is ``src``, exists (without ``overwrite``) or cannot be written.
    """
    from .writer import LATCHED, RELIABLE, BagWriter

    src, dst = Path(src), Path(dst)
    if dst.exists() and src.exists() and dst.resolve() == src.resolve():
        raise BagError(f"{dst}: the output must not be the damaged bag itself")
    undecodable: list[str] = []
    kept = 0
    with BagReader(src, skip_damaged=True) as reader:
        topics = reader.topics
        with BagWriter(dst, reader.typestore, overwrite=overwrite, compress=compress) as copy:
            for name, topic in topics.items():
                copy.add_topic(name, topic.msgtype, qos=LATCHED if name == "/tf_static" else RELIABLE,
                               msgdef=topic.msgdef or None, rihs01=topic.digest or None)
            for m in readable_messages(reader, undecodable):
                copy.write_raw(m.topic, m.log_time_ns, m.raw)
                kept += 1
        return salvage_report(reader, kept, undecodable)
