"""Benchmark output into the documentation: each script fills its own marked block.

A block is the text between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` in a Markdown
file; ``--write-docs FILE ...`` on a benchmark replaces it with what the run printed, so the
figures in README.md and docs/model.md are the benchmark's output, never typed by hand.
"""

from __future__ import annotations

import datetime
import os
import re
from pathlib import Path

__all__ = ["Report", "machine", "write_block"]


class Report:
    """``print`` that also keeps the lines, for ``write_block``."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def __call__(self, text: str = "") -> None:
        print(text)
        self.lines.extend(str(text).split("\n"))


def machine() -> str:
    """CPU model, its widest vector extension (AVX-512 / AVX2) and the CPUs this process may use."""
    name, isa = "unknown CPU", "?"
    try:
        info = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        info = []
    for line in info:
        if line.startswith("model name") and name == "unknown CPU":
            name = line.split(":", 1)[1].strip()
        if line.startswith("flags") and isa == "?":
            isa = "AVX-512" if " avx512f" in line else "AVX2" if " avx2" in line else "no AVX2"
    return f"{name} ({isa}), {len(os.sched_getaffinity(0))} CPUs"


def stamp(command: str) -> str:
    """The line that says when, how and where a block was measured."""
    return f"Measured {datetime.date.today().isoformat()} with `{command}` on {machine()}."


def write_block(paths: list[str], name: str, lines: list[str]) -> None:
    """Replace the ``name`` block of each Markdown file with ``lines``.

    Raises:
        SystemExit: a file has no such block.
    """
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    block = "\n".join([begin, *lines, end])
    for p in paths:
        text = Path(p).read_text(encoding="utf-8")
        if begin not in text or end not in text:
            raise SystemExit(f"{p}: no {begin} ... {end} block to fill")
        new = re.sub(re.escape(begin) + r".*?" + re.escape(end), lambda _m: block, text, count=1, flags=re.S)
        Path(p).write_text(new, encoding="utf-8")
        print(f"wrote the {name} block of {p}")
