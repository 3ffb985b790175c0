"""``rumpl bag recover IN -o OUT`` and ``rumpl play --skip-damaged`` on real MCAP files, damaged three ways:

* without its footer (a recording killed after a sync: every chunk complete, no summary);
* cut short inside a chunk (a recording killed while it wrote one);
* 2,000 bytes overwritten inside a chunk of a finished file.

The bags are written by ``rumpl record``'s own writer (``StreamingBagWriter``: zstd chunks with
checksums, one per sync) with ``std_msgs/String`` messages, which rclpy can publish.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from msg_adapters import RosbagsTypes, make_typestore
from rumpl_ros.bag import BagReader
from rumpl_ros.bag.recovery import has_footer
from rumpl_ros.bag.writer import StreamingBagWriter
from rumpl_ros.cli.main import main

TOPIC, MSGTYPE = "/chatter", "std_msgs/msg/String"
CHUNKS, PER_CHUNK = 6, 150


def _messages() -> list[bytes]:
    typestore = make_typestore()
    rng = np.random.default_rng(3)
    return [bytes(typestore.serialize_cdr(RosbagsTypes(typestore).new(MSGTYPE, data=rng.bytes(48).hex()),
                                          MSGTYPE)) for _ in range(CHUNKS * PER_CHUNK)]


def _write(path: Path, sent: list[bytes], *, finish: bool) -> None:
    """A recording of ``sent`` in CHUNKS synced chunks; unfinished: the file as a SIGKILL after the last sync
    leaves it (a copy taken before the writer closes)."""
    writer = StreamingBagWriter(path.with_name(path.stem + ".writing.mcap"), make_typestore())
    writer.open()
    writer.add_topic(TOPIC, MSGTYPE)
    for i, raw in enumerate(sent):
        writer.write_raw(TOPIC, 1_000_000_000 + i * 10_000_000, raw)
        if (i + 1) % PER_CHUNK == 0:
            writer.sync()
    if not finish:
        shutil.copyfile(writer.file_path, path)
    writer.close()
    if finish:
        shutil.move(writer.file_path, path)
    else:
        writer.file_path.unlink()


def _chunks(path: Path) -> list[Any]:
    from rosbags.rosbag2.storage_mcap import McapReader

    reader = McapReader(path)
    reader.open()
    try:
        return list(reader.chunks)
    finally:
        reader.close()


def _read(path: Path) -> list[bytes]:
    with BagReader(path) as reader:
        return [m.raw for m in reader.messages()]


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    folder = tmp_path_factory.mktemp("recover")
    sent = _messages()
    _write(folder / "finished.mcap", sent, finish=True)
    _write(folder / "nofooter.mcap", sent, finish=False)
    chunks = _chunks(folder / "finished.mcap")
    assert len(chunks) == CHUNKS
    data = (folder / "finished.mcap").read_bytes()
    third = chunks[2]  # cut inside the third chunk: two complete chunks before it
    (folder / "truncated.mcap").write_bytes(data[:third.chunk_start_offset + third.chunk_length // 2])
    damaged = bytearray(data)
    middle = chunks[3].chunk_start_offset + chunks[3].chunk_length // 2
    damaged[middle - 1000:middle + 1000] = np.random.default_rng(0).bytes(2000)
    (folder / "overwritten.mcap").write_bytes(bytes(damaged))
    # the recording killed after its last sync, with bytes overwritten inside chunk 4 (offsets as in the
    # finished file: the streaming writer writes the data section the same way)
    nofooter = bytearray((folder / "nofooter.mcap").read_bytes())
    assert nofooter[:chunks[-1].chunk_start_offset] == data[:chunks[-1].chunk_start_offset]
    nofooter[middle - 1000:middle + 1000] = np.random.default_rng(1).bytes(2000)
    (folder / "nofooter_overwritten.mcap").write_bytes(bytes(nofooter))
    return {"folder": folder, "sent": sent, "damaged_index": 3}


def _recover(src: Path, dst: Path, capsys: Any, *extra: str) -> tuple[int, dict[str, Any]]:
    capsys.readouterr()
    status = main(["bag", "recover", str(src), "-o", str(dst), "--json", *extra])
    out = capsys.readouterr().out
    return status, (json.loads(out) if status == 0 else {})


def test_recover_a_file_without_footer_keeps_every_message(bags: dict[str, Any], tmp_path: Path,
                                                           capsys: Any) -> None:
    src = bags["folder"] / "nofooter.mcap"
    assert not has_footer(src)
    status, report = _recover(src, tmp_path / "out.mcap", capsys)
    assert status == 0
    assert report["kept"] == len(bags["sent"]) and report["messages_lost"] == 0 and report["undecodable"] == 0
    assert report["footer_missing"] and report["bytes_dropped"] == 0
    assert has_footer(tmp_path / "out.mcap") and _read(tmp_path / "out.mcap") == bags["sent"]
    with BagReader(tmp_path / "out.mcap") as reader:
        assert reader.recovered is None and reader.topics[TOPIC].count == len(bags["sent"])  # a complete, indexed bag


def test_recover_a_truncated_file_keeps_the_complete_chunks(bags: dict[str, Any], tmp_path: Path,
                                                            capsys: Any) -> None:
    status, report = _recover(bags["folder"] / "truncated.mcap", tmp_path / "out.mcap", capsys)
    assert status == 0
    assert report["kept"] == 2 * PER_CHUNK and report["footer_missing"] and report["bytes_dropped"] > 0
    assert _read(tmp_path / "out.mcap") == bags["sent"][:2 * PER_CHUNK]


def test_recover_overwritten_bytes_loses_one_chunk_and_says_so(bags: dict[str, Any], tmp_path: Path,
                                                               capsys: Any) -> None:
    k = bags["damaged_index"]
    status, report = _recover(bags["folder"] / "overwritten.mcap", tmp_path / "out.mcap", capsys)
    assert status == 0
    assert report["damaged_chunks"] == 1 and report["messages_lost"] == PER_CHUNK
    assert report["lost_by_topic"] == {TOPIC: PER_CHUNK} and not report["footer_missing"]
    assert f"chunk {k + 1} of {CHUNKS}" in report["detail"][0]
    sent = bags["sent"]
    assert _read(tmp_path / "out.mcap") == sent[:k * PER_CHUNK] + sent[(k + 1) * PER_CHUNK:]


def test_recover_a_file_without_footer_skips_a_damaged_chunk_and_goes_on(bags: dict[str, Any], tmp_path: Path,
                                                                          capsys: Any) -> None:
    k = bags["damaged_index"]
    status, report = _recover(bags["folder"] / "nofooter_overwritten.mcap", tmp_path / "out.mcap", capsys)
    assert status == 0
    assert report["footer_missing"] and report["damaged_chunks_without_index"] == 1 and report["bytes_dropped"] == 0
    sent = bags["sent"]
    assert report["kept"] == (CHUNKS - 1) * PER_CHUNK
    assert _read(tmp_path / "out.mcap") == sent[:k * PER_CHUNK] + sent[(k + 1) * PER_CHUNK:]  # the chunks after it too


def test_recover_text_report_and_bad_arguments(bags: dict[str, Any], tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "out.mcap"
    capsys.readouterr()
    assert main(["bag", "recover", str(bags["folder"] / "overwritten.mcap"), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"{out}: {(CHUNKS - 1) * PER_CHUNK} messages written" in text
    assert f"damaged chunks skipped: 1, messages lost: {PER_CHUNK}, undecodable messages left out: 0" in text
    # the output exists: one line, exit 2; --force replaces it
    assert main(["bag", "recover", str(bags["folder"] / "nofooter.mcap"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rumpl bag recover: error: ") and err.count("\n") == 1 and "exists" in err
    assert main(["bag", "recover", str(bags["folder"] / "nofooter.mcap"), "-o", str(out), "--force"]) == 0
    assert _read(out) == bags["sent"]
    # not an MCAP file at all
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file" * 20)
    capsys.readouterr()
    assert main(["bag", "recover", str(junk), "-o", str(tmp_path / "j.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "junk.mcap" in err and "Traceback" not in err
    assert not (tmp_path / "j.mcap").exists()


def _play(bag: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rumpl_ros.cli.main", "play", str(bag), "--rate", "50",
                           "--wait-subscribers", "0", *extra], env=dict(os.environ), capture_output=True, text=True,
                          timeout=120)


def test_play_skip_damaged_plays_the_rest_and_reports_the_loss(bags: dict[str, Any]) -> None:
    bag = bags["folder"] / "overwritten.mcap"
    refused = _play(bag)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
    assert "--skip-damaged" in refused.stderr and "Traceback" not in refused.stderr
    played = _play(bag, "--skip-damaged")
    assert played.returncode == 0, played.stdout + played.stderr
    assert f"damaged chunks skipped: 1, messages lost: {PER_CHUNK}, undecodable messages left out: 0" in played.stdout
    assert f"published {(CHUNKS - 1) * PER_CHUNK} messages" in played.stdout, played.stdout


def test_play_of_a_file_without_footer_plays_every_message(bags: dict[str, Any]) -> None:
    played = _play(bags["folder"] / "nofooter.mcap", "--skip-damaged")
    assert played.returncode == 0, played.stdout + played.stderr
    assert "damaged chunks skipped: 0, messages lost: 0" in played.stdout and "without its footer" in played.stdout
    assert f"published {CHUNKS * PER_CHUNK} messages" in played.stdout
