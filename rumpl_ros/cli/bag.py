"""``rumpl bag``: bag maintenance (``rumpl bag recover``).

``rumpl bag recover IN -o OUT`` writes every readable message of a damaged bag into a
new, complete MCAP file, and says what was lost:

* a file without its footer (a recording killed, or cut by a power loss, after a sync):
  every complete chunk is kept, only the summary was missing;
* a file cut short inside a chunk: the complete chunks are kept, the bytes of the
  partial one are left out (their messages cannot be counted);
* bytes overwritten inside a chunk: the chunk that no longer decompresses (or fails its
  checksum) is left out and its messages counted; messages that still decompress but no
  longer decode as their type are left out and counted too; in a file without its
  footer the damaged chunk is left out and the chunks after it are kept (its messages
  cannot be counted without the index).

Exit status 0 when OUT was written, 2 when IN cannot be read at all (not a bag, no
complete MCAP header) or OUT cannot be written (exists: --force replaces it).

    rumpl bag recover killed.mcap -o recovered.mcap
    rumpl bag recover damaged.mcap -o fixed.mcap --json
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["add_parser", "run_recover"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bag", help="bag maintenance: recover a damaged or unfinished recording",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    tools = p.add_subparsers(dest="bag_command", metavar="TOOL")
    r = tools.add_parser("recover", help="copy every readable message of a damaged bag into a complete .mcap",
                         description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("bag", help="the damaged bag: .mcap file (finished or not) or bag folder")
    r.add_argument("-o", "--out", required=True, help="the recovered bag to write (.mcap)")
    r.add_argument("--force", action="store_true", help="replace --out if it exists")
    r.add_argument("--json", action="store_true", help="print what was kept and lost as JSON")
    r.set_defaults(func=run_recover)
    p.set_defaults(func=lambda args: _no_tool(p))


def _no_tool(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def run_recover(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rumpl_ros.bag.errors import BagError
    from rumpl_ros.bag.salvage import salvage_bag

    out = Path(args.out)
    if out.suffix.lower() != ".mcap":
        print(f"rumpl bag recover: error: {out}: the output must be an .mcap file", file=sys.stderr)
        return 2
    try:
        result = salvage_bag(args.bag, out, overwrite=args.force)
    except BagError as exc:
        print(f"rumpl bag recover: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        report = {"bag": str(args.bag), "out": str(out), "kept": result.kept, "damaged_chunks": result.chunks,
                  "messages_lost": result.messages, "lost_by_topic": result.topics,
                  "undecodable": result.undecodable, "footer_missing": result.recovered is not None,
                  "bytes_dropped": result.recovered.dropped_bytes if result.recovered is not None else 0,
                  "damaged_chunks_without_index": (result.recovered.damaged_chunks if result.recovered is not None
                                                   else 0),
                  "detail": result.detail}
        print(json.dumps(report, indent=1))
        return 0
    print(f"{out}: {result.kept} messages written")
    print(result.summary_line() + "".join(f"\n  {line}" for line in result.detail))
    return 0
