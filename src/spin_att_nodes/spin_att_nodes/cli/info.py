"""``spin-att info BAG [--check]``: topics, types, message counts and time span (GPS time) of a bag.

``--check`` reads the whole bag: every MCAP record (chunk CRCs, data and summary CRCs), every
message count against the metadata and the MCAP summary, and every message through its
decoder. Any problem is one line each and exit status 2.
"""
from __future__ import annotations

import argparse
from datetime import datetime, timedelta

from spin_att_nodes.constants import SECONDS_PER_WEEK
from spin_att_nodes.io.bag import BagError, BagReader, check_bag

COMMAND = "info"
HELP = "show the topics, types, message counts and GPS time span of a rosbag2 bag"

GPS_EPOCH = datetime(1980, 1, 6)
"""GPS time zero (no leap seconds are applied: the calendar shown is GPS time, not UTC)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``BAG``: a rosbag2 directory or an .mcap file."""
    parser.add_argument("bag", help="rosbag2 bag directory (or .mcap file)")
    parser.add_argument("--check", action="store_true",
                        help="read everything: CRCs, counts against the metadata and summary, every message decodes")


def format_gps(t_ns: int) -> str:
    """``2024-05-17 16:53:20.000000000 GPS (week 2314, 492800.000000000 s)`` for GPS time ``t_ns``."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    calendar = GPS_EPOCH + timedelta(seconds=sec)
    week, sow = divmod(sec, int(SECONDS_PER_WEEK))
    return f"{calendar:%Y-%m-%d %H:%M:%S}.{nsec:09d} GPS (week {week}, {sow}.{nsec:09d} s)"


def run(args: argparse.Namespace) -> int:
    """Print the summary; a bag that cannot be read is a one-line error (exit 2)."""
    if args.check:
        problems, notes = check_bag(args.bag)
        for note in notes:
            print(f"spin-att info: note: {note}")
        if problems:
            for line in problems:
                print(f"spin-att info: {line}")
            raise BagError(f"{args.bag}: check failed: {len(problems)} problem(s)")
        print(f"{args.bag}: check passed")
    with BagReader(args.bag) as reader:
        topics = reader.topics
        start_ns, end_ns = reader.start_ns, reader.end_ns
    total = sum(count for _, count in topics.values())
    print(f"bag:       {args.bag}")
    print(f"messages:  {total}")
    if total:
        print(f"start:     {format_gps(start_ns)}")
        print(f"end:       {format_gps(end_ns)}")
        print(f"duration:  {(end_ns - start_ns) * 1e-9:.9f} s")
    width = max((len(t) for t in topics), default=5)
    print(f"{'topic':<{width}}  {'count':>8}  type")
    for topic in sorted(topics):
        typename, count = topics[topic]
        print(f"{topic:<{width}}  {count:>8}  {typename}")
    return 0
