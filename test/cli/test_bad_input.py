"""Bad input ends in one clear line and exit status 2, never a traceback.

* a bag with 2,000 bytes overwritten in the middle (a damaged MCAP chunk): ``rumpl eval`` and
  ``rumpl play`` name the file and the chunk; ``rumpl eval --skip-damaged`` goes on without the
  chunk and reports the messages lost;
* a missing or malformed parameters file given to ``lifter_node`` (a real process);
* ``rumpl make-bag`` whose stdout is a closed pipe (``| head``) still writes the bag and the
  rig calibration and ends with status 0.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rumpl_ros.bag import BagError, BagReader
from rumpl_ros.bag.reader import DamagedBagError
from rumpl_ros.cli.main import main

#: Bytes overwritten in the middle of the bag.
DAMAGE_BYTES = 2000


def _chunks(path: Path) -> list[Any]:
    """The chunk index of an MCAP file (rosbags' ``ChunkInfo`` records)."""
    from rosbags.rosbag2.storage_mcap import McapReader

    reader = McapReader(path)
    reader.open()
    try:
        return list(reader.chunks)
    finally:
        reader.close()


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A built-in-motion bag long enough for several MCAP chunks (rosbags closes one per MiB)."""
    out = tmp_path_factory.mktemp("bad_input") / "long.mcap"
    assert main(["make-bag", "-o", str(out), "--motion", "builtin", "--frames", "600", "--cameras", "3",
                 "--no-calibration"]) == 0
    assert len(_chunks(out)) >= 3, "the test needs a bag of several chunks"
    return out


def _overwrite(src: Path, dst: Path, start: int) -> None:
    data = bytearray(src.read_bytes())
    data[start:start + DAMAGE_BYTES] = np.random.default_rng(0).bytes(DAMAGE_BYTES)
    dst.write_bytes(bytes(data))


def _reading_fails(path: Path) -> str:
    """'chunk' (a chunk does not decompress), 'decode' (a message does not decode) or '' (reads fine)."""
    try:
        with BagReader(path) as reader:
            for m in reader.messages():
                reader.deserialize(m)
    except DamagedBagError:
        return "chunk"
    except BagError:
        return "decode"
    return ""


def _damage_near_the_middle(src: Path, dst: Path, effect: str) -> int:
    """Overwrite 2,000 bytes at the first place from the middle of ``src`` (outwards, 4 KiB steps) that
    has ``effect`` (see :func:`_reading_fails`): zstd frames carry no checksum, so corruption of stored
    (incompressible) bytes decompresses without an error and shows only as wrong message bytes."""
    size = src.stat().st_size
    for k in range(64):
        for start in (size // 2 + k * 4096, size // 2 - k * 4096):
            _overwrite(src, dst, start)
            if _reading_fails(dst) == effect:
                return start
    pytest.fail(f"no place near the middle of {src} where the damage has the effect {effect!r}")


@pytest.fixture(scope="module")
def damaged_bag(long_bag: Path) -> tuple[Path, int]:
    """A copy of ``long_bag`` with 2,000 bytes overwritten mid-file, in a chunk that then fails to decompress;
    (path, index of the damaged chunk)."""
    out = long_bag.with_name("damaged.mcap")
    start = _damage_near_the_middle(long_bag, out, "chunk")
    hit = [i for i, c in enumerate(_chunks(long_bag))
           if c.chunk_start_offset <= start < c.chunk_start_offset + c.chunk_length]
    assert len(hit) == 1, "the overwritten bytes should fall inside one chunk"
    return out, hit[0]


def test_reader_names_the_damaged_chunk_or_skips_it(long_bag: Path, damaged_bag: tuple[Path, int]) -> None:
    path, index = damaged_bag
    chunk = _chunks(long_bag)[index]
    with BagReader(path) as reader, pytest.raises(DamagedBagError) as err:
        list(reader.messages())
    text = str(err.value)
    assert str(path) in text and f"chunk {index + 1} of " in text and f"offset {chunk.chunk_start_offset}" in text
    assert "\n" not in text and err.value.chunk.index == index

    with BagReader(long_bag) as reader:
        total = sum(t.count for t in reader.topics.values())
    with BagReader(path, skip_damaged=True) as reader:
        read = sum(1 for _ in reader.messages())
        assert [d.index for d in reader.damaged] == [index]
        assert reader.messages_lost == sum(chunk.channel_count.values()) > 0
        assert read == total - reader.messages_lost


def test_skip_damaged_also_leaves_out_messages_that_do_not_decode(long_bag: Path, tmp_path: Path) -> None:
    """Damage that decompresses (wrong bytes in a message): the readable copy of ``--skip-damaged`` leaves
    the messages out that no longer decode and counts them."""
    from rumpl_ros.cli.eval_bag import _readable_copy

    bad = tmp_path / "garbled.mcap"
    _damage_near_the_middle(long_bag, bad, "decode")
    lost = _readable_copy(bad, tmp_path / "copy.mcap")
    assert lost["undecodable"] >= 1 and "garbled.mcap" in lost["detail"][-1]
    assert "cannot decode" in lost["detail"][-1]
    assert _reading_fails(tmp_path / "copy.mcap") == ""
    with BagReader(long_bag) as full, BagReader(tmp_path / "copy.mcap") as copy:
        assert sum(t.count for t in copy.topics.values()) == sum(t.count for t in full.topics.values()) - \
            lost["undecodable"] - lost["messages"]


def test_eval_of_a_damaged_bag_is_one_line_and_exit_2(damaged_bag: tuple[Path, int], lifter_model_path: Path,
                                                       tmp_path: Path, capsys: Any) -> None:
    path, index = damaged_bag
    capsys.readouterr()
    assert main(["eval", str(path), "--model", str(lifter_model_path), "--out", str(tmp_path), "--no-plots",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("rumpl eval: error: ") and "damaged.mcap" in err and f"chunk {index + 1} of " in err
    assert "--skip-damaged" in err


def test_eval_skip_damaged_goes_on_and_reports_the_loss(damaged_bag: tuple[Path, int], lifter_model_path: Path,
                                                         tmp_path: Path, capsys: Any) -> None:
    path, index = damaged_bag
    capsys.readouterr()
    assert main(["eval", str(path), "--model", str(lifter_model_path), "--out", str(tmp_path), "--no-plots",
                 "--no-progress", "--skip-damaged"]) == 0
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "report.json").read_text())
    damaged = summary["damaged"]
    assert damaged["chunks"] == 1 and damaged["messages"] > 0
    assert sum(damaged["topics"].values()) == damaged["messages"]
    assert f"chunk {index + 1} of " in damaged["detail"][0]
    assert f"damaged chunks skipped: 1, messages lost: {damaged['messages']}, " in out
    assert summary["bag"] == str(path) and summary["frames"] > 0 and summary["lifter"]["mpjpe_mm"] > 0


def _rumpl(*args: str, stdout: Any = subprocess.PIPE) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rumpl_ros.cli.main", *args], env=dict(os.environ),
                            stdout=stdout, stderr=subprocess.PIPE, text=True)


def test_play_of_a_damaged_bag_is_one_line_and_exit_2(damaged_bag: tuple[Path, int]) -> None:
    path, index = damaged_bag
    proc = _rumpl("play", str(path), "--wait-subscribers", "0")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, out + err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("rumpl play: error: ") and f"chunk {index + 1} of " in err


def test_make_bag_into_a_closed_pipe_writes_both_files(tmp_path: Path) -> None:
    """``rumpl make-bag ... | head -1`` where head is gone before the first line: files written, status 0."""
    out = tmp_path / "piped.mcap"
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone: every write to the pipe fails (EPIPE)
    try:
        proc = _rumpl("make-bag", "-o", str(out), "--motion", "builtin", "--frames", "10", "--cameras", "2",
                      stdout=write_end)
    finally:
        os.close(write_end)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0 and "Traceback" not in err and "BrokenPipe" not in err, err
    assert out.is_file() and (tmp_path / "piped.cameras.yaml").is_file()


def test_make_bag_piped_into_head(tmp_path: Path) -> None:
    """The shell pipeline itself: ``rumpl make-bag ... | head -1``."""
    out = tmp_path / "head.mcap"
    command = (f"{sys.executable} -m rumpl_ros.cli.main make-bag -o {out} --motion builtin --frames 10 "
               f"--cameras 2 | head -1")
    proc = subprocess.run(["bash", "-o", "pipefail", "-c", command], env=dict(os.environ), capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stdout.startswith(f"wrote {out}") and proc.stdout.count("\n") == 1
    assert out.is_file() and (tmp_path / "head.cameras.yaml").is_file()


def _lifter_node(*ros_args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rumpl_ros.cli.lifter_node", "--ros-args", *ros_args],
                          env=dict(os.environ), capture_output=True, text=True, timeout=180)


def test_lifter_node_with_a_missing_params_file(tmp_path: Path) -> None:
    missing = tmp_path / "missing.yaml"
    proc = _lifter_node("--params-file", str(missing))
    err = proc.stderr
    assert proc.returncode == 2, proc.stdout + err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("lifter_node: ") and str(missing) in err and "no such file" in err


def test_lifter_node_with_a_malformed_params_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("lifter_node:\n  ros__parameters:\n    cameras: [cam0, cam1\n    world_frame: world\n")
    proc = _lifter_node("--params-file", str(bad))
    err = proc.stderr
    assert proc.returncode == 2, proc.stdout + err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("lifter_node: ") and str(bad) in err
