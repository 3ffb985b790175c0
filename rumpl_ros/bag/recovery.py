"""Reading an MCAP file that was never finished (no summary, no footer).

``rumpl record`` closes a chunk and syncs the file about every second
(:class:`~rumpl_ros.bag.writer.StreamingBagWriter`), so a recording that is killed, or
cut by a power loss, holds every message up to the last sync, followed at most by a
partly written chunk; only the summary and the footer are missing. MCAP readers
(rosbags included) refuse such a file: they start from the footer.

:func:`recover_mcap` copies the complete records of such a file byte for byte (up to the
first record that is cut short or is not an MCAP record) and closes them with ``DataEnd``,
an empty summary and the footer: a valid, unindexed MCAP file, read by scanning it (its log
times must not decrease, as the recorder writes them). A chunk that fails to decompress or
its checksum (bytes overwritten inside it) while the records around it are intact is left
out with its message indexes, and the scan goes on after it (``Recovery.damaged_chunks``).
:class:`~rumpl_ros.bag.reader.BagReader` does this by itself into a temporary
copy when it opens a ``.mcap`` without a footer (:func:`has_footer`).
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import BinaryIO, NamedTuple

from .errors import BagError

__all__ = ["Recovery", "has_footer", "recover_mcap"]

_MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 0x01, 0x02, 0x05, 0x06, 0x0F
_FOOTER_LEN = 1 + 8 + 20 + 8  # opcode, length, summary start, summary offset start, CRC; end magic


class Recovery(NamedTuple):
    """What :func:`recover_mcap` kept of an MCAP file without its footer.

    Attributes:
        messages: messages in the complete chunks (and complete top-level message records).
        chunks: complete chunks kept.
        kept_bytes: length of the complete part of the file.
        dropped_bytes: bytes after it (e.g. a chunk that was being written), left out.
        damaged_chunks: chunks inside it that do not decompress or fail their checksum, left out
            (how many messages they held cannot be read).
        damaged_bytes: their bytes (with their message indexes).
    """

    messages: int
    chunks: int
    kept_bytes: int
    dropped_bytes: int
    damaged_chunks: int = 0
    damaged_bytes: int = 0


def has_footer(path: str | Path) -> bool:
    """Whether the file ends with the MCAP end magic (a finished file; one cut short does not)."""
    path = Path(path)
    if path.stat().st_size < len(_MAGIC) + _FOOTER_LEN:
        return False
    with path.open("rb") as f:
        f.seek(-len(_MAGIC), 2)
        return f.read(len(_MAGIC)) == _MAGIC


def _chunk_message_count(body: bytes) -> int | None:
    """Messages in a chunk record's body; None when it is incomplete, damaged or fails its checksum."""
    try:
        _start, _end, size, crc, clen = struct.unpack_from("<QQQII", body, 0)
        compression = body[32:32 + clen].decode()
        (dlen,) = struct.unpack_from("<Q", body, 32 + clen)
        data = body[40 + clen:40 + clen + dlen]
        if len(data) != dlen:
            return None
        if compression == "zstd":
            import zstandard

            raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame

            raw = lz4.frame.decompress(data)
        elif compression == "":
            raw = data
        else:
            return None
    except Exception:  # struct, unicode and codec errors: a damaged chunk
        return None
    if len(raw) != size or (crc and zlib.crc32(raw) != crc):
        return None
    count, pos = 0, 0
    while pos + 9 <= len(raw):
        count += raw[pos] == _OP_MESSAGE
        pos += 9 + int.from_bytes(raw[pos + 1:pos + 9], "little")
    return count if pos == len(raw) else None


_OP_MESSAGE_INDEX = 0x07


class _Scan(NamedTuple):
    end: int  # end of the last complete record
    chunks: int
    messages: int
    size: int
    skipped: list[tuple[int, int]]  # [start, end) byte ranges of damaged chunks (and their message indexes)


def _record_head(f: BinaryIO, size: int, at: int) -> tuple[int, int] | None:
    """(opcode, length) of a complete record starting at ``at``, or None (cut short, or not a data record)."""
    f.seek(at)
    head = f.read(9)
    if len(head) < 9:
        return None
    op, length = head[0], int.from_bytes(head[1:], "little")
    if not 0x01 <= op <= 0x0F or at + 9 + length > size:
        return None
    return op, length


def _scan_complete(path: Path) -> _Scan:
    """The complete records of ``path``, reading it from the start.

    Stops at the first record that is cut short or is not an MCAP record, or that ends the data
    section (``DataEnd`` or footer: what follows is a partial summary). A chunk that fails to
    decompress or its checksum is skipped (with the message indexes after it) when the record
    after it is complete, or it ends the file; otherwise the scan stops there.
    """
    size = path.stat().st_size
    with path.open("rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise BagError(f"{path}: cannot read bag (truncated or corrupt?): not an MCAP file")
        end, chunks, messages, first = len(_MAGIC), 0, 0, True
        skipped: list[tuple[int, int]] = []
        skipping = False  # after a skipped chunk: its message indexes go with it
        while True:
            head = _record_head(f, size, end)
            if head is None:
                break
            op, length = head
            if (first and op != _OP_HEADER) or op in (_OP_FOOTER, _OP_DATA_END):
                break
            record_end = end + 9 + length
            if op == _OP_CHUNK:
                found = _chunk_message_count(f.read(length))
                if found is None:
                    following = _record_head(f, size, record_end)
                    if record_end == size or following is None or following[0] in (_OP_FOOTER, _OP_DATA_END):
                        break  # the last chunk (being written when the file was cut): nothing after it to save
                    skipped.append((end, record_end))
                    skipping = True
                    end = record_end
                    continue
                chunks, messages, skipping = chunks + 1, messages + found, False
            elif op == _OP_MESSAGE_INDEX and skipping:
                skipped[-1] = (skipped[-1][0], record_end)
                end = record_end
                continue
            else:
                skipping = False
                messages += op == _OP_MESSAGE
            end, first = record_end, False
    if first:
        raise BagError(f"{path}: cannot read bag (truncated or corrupt?): no complete MCAP header")
    return _Scan(end, chunks, messages, size, skipped)


def recover_mcap(src: str | Path, dst: str | Path) -> Recovery:
    """Write the complete part of the MCAP file ``src`` (cut short: no footer) as a valid file ``dst``.

    Raises:
        BagError: ``src`` is not an MCAP file or has no complete header.
        OSError: ``dst`` cannot be written.
    """
    src, dst = Path(src), Path(dst)
    scan = _scan_complete(src)
    keep, at = [], 0
    for start, stop in scan.skipped:
        keep.append((at, start))
        at = stop
    keep.append((at, scan.end))
    with src.open("rb") as fin, dst.open("wb") as fout:
        for start, stop in keep:
            fin.seek(start)
            left = stop - start
            while left > 0:
                block = fin.read(min(left, 1 << 20))
                if not block:
                    break
                fout.write(block)
                left -= len(block)
        fout.write(bytes([_OP_DATA_END]) + struct.pack("<QI", 4, 0))  # data section CRC 0: not checked
        fout.write(bytes([_OP_FOOTER]) + struct.pack("<QQQI", 20, 0, 0, 0))  # no summary
        fout.write(_MAGIC)
    damaged = sum(stop - start for start, stop in scan.skipped)
    return Recovery(scan.messages, scan.chunks, scan.end - damaged, scan.size - scan.end, len(scan.skipped), damaged)
