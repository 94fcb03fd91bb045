"""``spin-att graph IN_BAG OUT_BAG``: the ROS 2 node graph over a bag, one OS process per node or in one process."""
from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from pathlib import Path
from types import FrameType

from spin_att_nodes.cli._flight_progress import FlightProgress
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.pipeline.process import ProcessResult, write_run_info
from spin_att_nodes.pipeline.registry import default_params_file, graph_specs, stages_from_file

COMMAND = "graph"
HELP = "run the ROS 2 graph replay -> tracker -> diff_phase -> attitude (-> mag_hci) -> record over a bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``spin-att graph``."""
    parser.add_argument("in_bag", metavar="IN_BAG", help="input rosbag2 bag")
    parser.add_argument("out_bag", metavar="OUT_BAG", help="output bag to create (written by the record node)")
    parser.add_argument("--params", metavar="FILE", default=None,
                        help="ROS parameter file for every node (default: the shipped config/params.yaml)")
    parser.add_argument("--in-process", action="store_true",
                        help="all nodes in this process on one executor (default: one process per node)")
    parser.add_argument("--stages", metavar="NAMES", default=None,
                        help="comma-separated subset of the graph to run, e.g. 'tracker' (default: all)")
    parser.add_argument("--drop-raw", action="store_true", help="do not record /rf/bursts")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID of the run (default: a private one per run)")
    parser.add_argument("--log-dir", metavar="DIR", default=None,
                        help="per-node logs (separate processes; default: a temporary directory, kept on failure)")


def _sigterm(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    """Run the graph to the end, then store the run information in OUT_BAG."""
    from spin_att_nodes.nodes.graph import GraphPlan, private_domain_id, run_in_process, run_processes

    params = args.params if args.params is not None else default_params_file()
    names = args.stages.split(",") if args.stages else None
    specs = graph_specs(names)
    plan = GraphPlan.make(args.in_bag, args.out_bag, params, specs, stages_from_file(params, names), args.drop_raw)
    domain_id, domain_lock = (args.domain_id, None) if args.domain_id is not None else private_domain_id()
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix="spin_att_graph_logs_"))
    mode = "in-process" if args.in_process else "processes"
    result = ProcessResult(command=f"graph ({mode})", input_bag=str(args.in_bag), stages=plan.node_names)
    previous = signal.signal(signal.SIGTERM, _sigterm)
    wall0 = time.perf_counter()
    try:
        with FlightProgress(f"graph ({mode})") as bar:
            if args.in_process:
                run_in_process(plan, domain_id, bar.update)
            else:
                run_processes(plan, domain_id, log_dir, bar.update)
        result.complete = True
    except KeyboardInterrupt:
        result.aborted = "interrupted"
    except RuntimeError as exc:
        result.aborted = str(exc)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if domain_lock is not None:
            domain_lock.close()
    result.wall_s = time.perf_counter() - wall0
    finalized = (Path(args.out_bag) / "metadata.yaml").is_file()
    if finalized:
        with BagReader(args.out_bag) as reader:
            result.counts = {t: n for t, (_, n) in reader.topics.items()}
            result.flight_s = (reader.end_ns - reader.start_ns) * 1e-9 if result.counts else 0.0
        with BagReader(args.in_bag) as reader:
            source = reader.leap_seconds_source
        write_run_info(args.out_bag, result.run_info(), source)
    if not result.complete:
        where = (f"{args.out_bag} is finalized and readable with {sum(result.counts.values())} messages"
                 if finalized else f"{args.out_bag} was not written")
        logs = "" if args.in_process else f" (node logs: {log_dir})"
        print(f"spin-att: {'error: ' if result.aborted != 'interrupted' else ''}{result.aborted}; {where}{logs}",
              file=sys.stderr)
        return 130 if result.aborted == "interrupted" else 2
    if not args.in_process and not args.log_dir:
        for log in log_dir.glob("*"):
            log.unlink()
        log_dir.rmdir()
    print(f"{args.out_bag}: {sum(result.counts.values())} messages, {result.flight_s:.1f} s of flight in "
          f"{result.wall_s:.1f} s ({result.realtime_factor:.1f}x realtime), graph ({mode}) "
          f"{' -> '.join(['replay', *plan.node_names, 'record'])}")
    for topic in sorted(result.counts):
        print(f"  {topic}: {result.counts[topic]}")
    return 0
