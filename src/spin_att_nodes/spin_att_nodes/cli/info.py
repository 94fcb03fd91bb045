"""``spin-att info BAG [--check]``: topics, types, message counts and time span (UTC and GPS time) of a bag.

``--check`` reads the whole bag: every MCAP record (chunk CRCs, data and summary CRCs), every
message count against the metadata and the MCAP summary, and every message through its
decoder. Any problem is one line each and exit status 2.
"""
from __future__ import annotations

import argparse
import json

from spin_att_nodes.constants import SECONDS_PER_WEEK
from spin_att_nodes.io.bag import BagError, BagReader, check_bag
from spin_att_nodes.io.gpstime import TIME_BASE_KEY, gps_minus_utc_s, ros_to_gps_ns, utc_datetime

COMMAND = "info"
HELP = "show the topics, types, message counts and time span (UTC and GPS) of a rosbag2 bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``BAG``: a rosbag2 directory or an .mcap file."""
    parser.add_argument("bag", help="rosbag2 bag directory (or .mcap file)")
    parser.add_argument("--check", action="store_true",
                        help="read everything: CRCs, counts against the metadata and summary, every message decodes")


def format_time(t_ros_ns: int) -> str:
    """``2022-01-01 00:59:42.000000000 UTC = GPS week 2190, 518418.000000000 s`` for ROS time ``t_ros_ns``."""
    nsec = int(t_ros_ns) % 1_000_000_000
    sec_gps = ros_to_gps_ns(t_ros_ns) // 1_000_000_000
    week, sow = divmod(sec_gps, int(SECONDS_PER_WEEK))
    return f"{utc_datetime(t_ros_ns):%Y-%m-%d %H:%M:%S}.{nsec:09d} UTC = GPS week {week}, {sow}.{nsec:09d} s"


def time_base_note(reader: BagReader) -> str:
    """One line on the bag's time base (the record, or the note that the stamps were GPS time)."""
    if reader.legacy_gps_stamps:
        return ("GPS-time stamps (written before the time base record; converted to ROS time UTC as read: "
                f"GPS - UTC = {gps_minus_utc_s(ros_to_gps_ns(reader.start_ns))} s)")
    if TIME_BASE_KEY not in reader.custom_data:
        return "ROS time (no time base record: not written by spin_att)"
    base = json.loads(reader.custom_data[TIME_BASE_KEY])
    return f"ROS time, UTC on the Unix epoch (GPS - UTC = {base['gps_minus_utc_s']} s, from {base['leap_seconds_source']})"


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
        note = time_base_note(reader)
    total = sum(count for _, count in topics.values())
    print(f"bag:       {args.bag}")
    print(f"time base: {note}")
    print(f"messages:  {total}")
    if total:
        print(f"start:     {format_time(start_ns)}")
        print(f"end:       {format_time(end_ns)}")
        print(f"duration:  {(end_ns - start_ns) * 1e-9:.9f} s")
    width = max((len(t) for t in topics), default=5)
    print(f"{'topic':<{width}}  {'count':>8}  type")
    for topic in sorted(topics):
        typename, count = topics[topic]
        print(f"{topic:<{width}}  {count:>8}  {typename}")
    return 0
