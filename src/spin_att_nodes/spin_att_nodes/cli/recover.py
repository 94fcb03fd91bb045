"""``spin-att recover BAG``: rewrite the readable part of a damaged MCAP bag into a valid bag.

A recorder killed mid-run (SIGKILL, power loss) leaves an MCAP file without its summary and no
metadata.yaml; the bag then refuses to open. Every complete chunk is still readable as a stream:
this command copies those messages (topics, types, log times, bytes unchanged) into a new bag.
A chunk that does not decode (damaged bytes, a bad length, a truncated header) is skipped and
reported, by byte range, log times and topics; everything after it is still recovered.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from spin_att_nodes.io.bag import BagError, recover_bag

COMMAND = "recover"
HELP = "rewrite the complete chunks of an unfinished or truncated MCAP bag into a valid bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``BAG`` and ``-o OUT`` (default ``BAG_recovered``)."""
    parser.add_argument("bag", type=Path, help="damaged bag directory or .mcap file")
    parser.add_argument("-o", "--output", type=Path, help="new bag directory (default: BAG_recovered)")
    parser.add_argument("--no-compress", action="store_true", help="write without zstd chunk compression")


def run(args: argparse.Namespace) -> int:
    """Recover and report the messages kept per topic."""
    bag = Path(args.bag)
    out = args.output or bag.with_name(f"{bag.stem if bag.is_file() else bag.name}_recovered")
    if out.exists():
        raise BagError(f"{out}: output bag already exists (choose another with -o)")
    counts, notes = recover_bag(bag, out, compress=not args.no_compress)
    for note in notes:
        print(f"spin-att recover: skipped: {note}")
    print(f"{out}: {sum(counts.values())} messages recovered")
    for topic in sorted(counts):
        print(f"  {topic}: {counts[topic]}")
    return 0
