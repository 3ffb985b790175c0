"""A recording that never finished (killed, power loss) is still read: the complete chunks of the streaming writer.

``StreamingBagWriter`` (``rumpl record``'s writer) syncs a closed chunk at every ``sync()``;
a file cut anywhere after that lacks only its summary and footer. ``BagReader`` reads the
complete records of such a file (a temporary copy closed with a footer) and says how many
messages it recovered. No ROS needed.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from msg_adapters import RosbagsTypes, make_typestore
from rumpl_ros.bag import BagReader
from rumpl_ros.bag.errors import BagError
from rumpl_ros.bag.recovery import has_footer, recover_mcap
from rumpl_ros.bag.writer import StreamingBagWriter

TOPIC, MSGTYPE = "/chatter", "std_msgs/msg/String"


def _raw(typestore: object, i: int) -> bytes:
    msg = RosbagsTypes(typestore).new(MSGTYPE, data=f"message {i}")
    return bytes(typestore.serialize_cdr(msg, MSGTYPE))


def _record(path: Path, batches: int, per_batch: int = 20) -> tuple[StreamingBagWriter, list[bytes]]:
    """A writer left open after ``batches`` synced batches (as a recorder killed just after a sync)."""
    typestore = make_typestore()
    writer = StreamingBagWriter(path, typestore)
    writer.open()
    writer.add_topic(TOPIC, MSGTYPE)
    sent = []
    for b in range(batches):
        for k in range(per_batch):
            i = b * per_batch + k
            sent.append(_raw(typestore, i))
            writer.write_raw(TOPIC, 1_000_000_000 + i * 10_000_000, sent[-1])
        writer.sync()
    return writer, sent


def _read(path: Path) -> tuple[list[bytes], BagReader]:
    reader = BagReader(path)
    with reader:
        return [m.raw for m in reader.messages()], reader


def test_finished_recording_is_a_complete_bag(tmp_path: Path) -> None:
    writer, sent = _record(tmp_path / "rec.mcap", 3)
    writer.close()
    got, reader = _read(tmp_path / "rec.mcap")
    assert got == sent and reader.recovered is None
    assert has_footer(tmp_path / "rec.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.mcap"]  # written in place, nothing beside it


def test_killed_recording_keeps_every_synced_message(tmp_path: Path) -> None:
    writer, sent = _record(tmp_path / "rec.mcap", 3)
    writer.write_raw(TOPIC, 9_000_000_000, b"\x00\x01\x00\x00" + b"unsynced")  # in the open chunk: lost
    killed = tmp_path / "killed.mcap"
    shutil.copyfile(tmp_path / "rec.mcap", killed)  # the file as a SIGKILL leaves it
    writer.close()
    assert not has_footer(killed)
    got, reader = _read(killed)
    assert got == sent
    assert reader.recovered is not None and reader.recovered.messages == len(sent)
    assert reader.recovered.chunks == 3
    with BagReader(killed) as again:
        assert again.topics[TOPIC].count == len(sent)


def test_file_cut_at_any_byte_gives_a_prefix_of_the_messages(tmp_path: Path) -> None:
    writer, sent = _record(tmp_path / "rec.mcap", 4, per_batch=10)
    writer.close()
    data = (tmp_path / "rec.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    recovered = []
    for end in range(8, len(data), max(1, len(data) // 97)):
        cut.write_bytes(data[:end])
        try:
            got, _reader = _read(cut)
        except BagError as exc:
            assert "cut short" in str(exc) or "no complete MCAP header" in str(exc), exc
            continue
        assert got == sent[:len(got)], f"cut at {end}: not a prefix"
        recovered.append(len(got))
    assert recovered == sorted(recovered) and recovered[-1] >= 30  # more of the file, more messages


def test_recover_mcap_writes_a_valid_file(tmp_path: Path) -> None:
    writer, sent = _record(tmp_path / "rec.mcap", 2)
    killed = tmp_path / "killed.mcap"
    shutil.copyfile(tmp_path / "rec.mcap", killed)
    writer.close()
    recovery = recover_mcap(killed, tmp_path / "fixed.mcap")
    assert recovery.messages == len(sent) and recovery.dropped_bytes == 0
    got, reader = _read(tmp_path / "fixed.mcap")
    assert got == sent and reader.recovered is None


def test_unfinished_bag_folder_is_read_as_its_file(tmp_path: Path) -> None:
    writer, sent = _record(tmp_path / "bag", 2)
    assert not (tmp_path / "bag" / "metadata.yaml").exists()
    got, reader = _read(tmp_path / "bag")
    assert got == sent and reader.recovered is not None
    writer.close()
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    got, reader = _read(tmp_path / "bag")
    assert got == sent and reader.recovered is None


def test_not_an_mcap_file_is_still_an_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(BagError, match=r"bad\.mcap: cannot read bag"):
        BagReader(bad).open()
