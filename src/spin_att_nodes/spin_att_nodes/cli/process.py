"""``spin-att process IN_BAG OUT_BAG``: offline bag-to-bag reprocessing with the graph's stages, no DDS."""
from __future__ import annotations

import argparse
import signal
import sys
from types import FrameType

from spin_att_nodes.cli._flight_progress import FlightProgress
from spin_att_nodes.pipeline.process import ProcessAborted, run_process
from spin_att_nodes.pipeline.registry import default_params_file, stages_from_file

COMMAND = "process"
HELP = "reprocess a bag offline: tracker -> diff_phase -> attitude (-> mag_hci), no DDS"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``spin-att process``."""
    parser.add_argument("in_bag", metavar="IN_BAG", help="input rosbag2 bag (e.g. from simulate or import-if)")
    parser.add_argument("out_bag", metavar="OUT_BAG", help="output bag to create: the input topics plus the estimates")
    parser.add_argument("--params", metavar="FILE", default=None,
                        help="ROS-style parameter file, the one the nodes take with --params-file "
                             "(default: the shipped config/params.yaml)")
    parser.add_argument("--stages", metavar="NAMES", default=None,
                        help="comma-separated subset of the graph to run, e.g. 'tracker' (default: all)")
    parser.add_argument("--drop-raw", action="store_true", help="leave /rf/bursts out of the output bag")


def _sigterm(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    """Run the stages over the bag; Ctrl-C or an error still leaves a finalized OUT_BAG."""
    params = args.params if args.params is not None else default_params_file()
    stages = stages_from_file(params, args.stages.split(",") if args.stages else None)
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        with FlightProgress("process") as bar:
            result = run_process(args.in_bag, args.out_bag, stages, drop_raw=args.drop_raw, progress=bar.update,
                                 warn=lambda line: print(f"spin-att: warning: {line}", file=sys.stderr))
    except ProcessAborted as exc:
        print(f"spin-att: {'' if isinstance(exc.cause, KeyboardInterrupt) else 'error: '}{exc}", file=sys.stderr)
        return 130 if isinstance(exc.cause, KeyboardInterrupt) else 2
    finally:
        signal.signal(signal.SIGTERM, previous)
    n = sum(result.counts.values())
    print(f"{args.out_bag}: {n} messages, {result.flight_s:.1f} s of flight in {result.wall_s:.1f} s "
          f"({result.realtime_factor:.1f}x realtime), stages {' -> '.join(result.stages)}"
          + (f", {result.dropped} input messages dropped (see warnings)" if result.dropped else ""))
    for topic in sorted(result.counts):
        print(f"  {topic}: {result.counts[topic]}")
    return 0
