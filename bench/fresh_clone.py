#!/usr/bin/env python3
"""How long a fresh clone's ``make test`` takes: the install (venv, pinned wheels, C kernels) and the suite.

Clones the repository's HEAD into a temporary folder, runs ``make install`` and then
``make test`` there (what CI's ``.ci/run`` runs), and prints the two wall times and the
suite's summary line. ``--write-docs README.md`` fills the ``fresh_clone`` block.

    python bench/fresh_clone.py [--repo .] [--keep] [--write-docs README.md]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_block import Report, stamp, write_block


def _timed(cmd: list[str], cwd: Path) -> tuple[float, str, int]:
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    return time.monotonic() - t0, proc.stdout + proc.stderr, proc.returncode


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repo", default=".", help="repository to clone (its HEAD)")
    ap.add_argument("--keep", action="store_true", help="keep the clone (its path is printed)")
    ap.add_argument("--write-docs", nargs="+", default=[], metavar="FILE",
                    help="fill the <!-- fresh_clone:begin --> ... <!-- fresh_clone:end --> block of these files")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="rumpl_fresh_"))
    clone = tmp / "rumpl_ros"
    subprocess.run(["git", "clone", "--quiet", str(Path(args.repo).resolve()), str(clone)], check=True)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=clone, capture_output=True, text=True).stdout
    install_s, install_log, rc = _timed(["make", "install"], clone)
    if rc != 0:
        print(install_log[-4000:], file=sys.stderr)
        print(f"make install failed (exit {rc}) in {clone}", file=sys.stderr)
        return 1
    test_s, test_log, rc = _timed(["make", "test"], clone)
    summary = next((ln for ln in reversed(test_log.splitlines()) if re.search(r"\d+ (passed|failed)", ln)), "?")
    report = Report()
    report(stamp("python bench/fresh_clone.py") + f" Commit {head.strip()}, wheels from a local cache.")
    report()
    report(f"- `make install` (venv, pinned wheels, the optional C kernels): {install_s / 60:.1f} min")
    report(f"- `make test` then: {test_s / 60:.1f} min ({summary.strip(' =')})")
    report(f"- together: **{(install_s + test_s) / 60:.1f} min**" + ("" if rc == 0 else f" (FAILED, exit {rc})"))
    if args.keep:
        print(f"clone kept at {clone}")
    else:
        subprocess.run(["rm", "-rf", str(tmp)], check=False)
    if args.write_docs:
        write_block(args.write_docs, "fresh_clone", report.lines)
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
