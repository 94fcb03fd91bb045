"""``spin-att graph IN_BAG OUT_BAG``: the ROS 2 node graph over a bag, one OS process per node or in one process.

Exit status as ``spin-att process``: 0 done, 2 an error, 3 no attitude, 130 interrupted. After
the run the output's copy of every input topic is compared with the input bag's own counts.
"""
from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from pathlib import Path
from types import FrameType
from typing import Any

from spin_att_nodes.cli._flight_progress import FlightProgress
from spin_att_nodes.cli.process import ATTITUDE_TOPICS, EXIT_NO_ATTITUDE, no_attitude, print_causes
from spin_att_nodes.io.bag import BagReader, describe_missing, recover_hint
from spin_att_nodes.pipeline.causes import CAUSE_PREFIX, CauseLog
from spin_att_nodes.pipeline.process import ProcessResult, count_batch, write_run_info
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
    parser.add_argument("--allow-partial", action="store_true",
                        help="a shortfall of input messages is a warning, not an error (run_info: complete false)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID of the run (default: a private one per run)")
    parser.add_argument("--log-dir", metavar="DIR", default=None,
                        help="per-node logs (separate processes; default: a temporary directory, kept on failure)")


class _Interrupt:
    """SIGINT/SIGTERM: the first stops the run; later ones only say it is stopping.

    With separate processes the parent holds no open output (record writes the bag), so the
    first signal raises KeyboardInterrupt wherever it lands. In-process, record writes in this
    process: the signal only sets the flag that :func:`run_in_process` polls between callbacks.
    A second signal never cuts short the orderly stop of the nodes.
    """

    def __init__(self, raise_first: bool) -> None:
        self.raise_first = raise_first
        self.count = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count == 1 and self.raise_first:
            raise KeyboardInterrupt
        if self.count == 2:
            print("spin-att: stopping: waiting for record to finalize the output bag", file=sys.stderr)

    def __bool__(self) -> bool:
        return self.count > 0


def _cause_lines(log_dir: Path) -> list[str]:
    """The stage nodes' end-of-run cause summaries, from their logs."""
    lines = []
    for log in sorted(log_dir.glob("*.log")):
        for line in log.read_text(errors="replace").splitlines():
            if CAUSE_PREFIX in line:
                lines.append(f"{log.stem}: {line.split(CAUSE_PREFIX, 1)[1]}")
    return lines


def run(args: argparse.Namespace) -> int:
    """Run the graph to the end, then store the run information in OUT_BAG."""
    from spin_att_nodes.nodes.graph import GraphPlan, private_domain_id, run_in_process, run_processes

    params = args.params if args.params is not None else default_params_file()
    names = args.stages.split(",") if args.stages else None
    specs = graph_specs(names)
    plan = GraphPlan.make(args.in_bag, args.out_bag, params, specs, stages_from_file(params, names), args.drop_raw)
    plan.allow_partial = args.allow_partial
    if not args.in_process:  # its monitor counts the converged solutions (in one process: the bag is read)
        plan.counted_topics = tuple(t for s in plan.stages for t in s.output_topics if t in ATTITUDE_TOPICS)
    domain_id, domain_lock = (args.domain_id, None) if args.domain_id is not None else private_domain_id()
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix="spin_att_graph_logs_"))
    mode = "in-process" if args.in_process else "processes"
    result = ProcessResult(command=f"graph ({mode})", input_bag=str(args.in_bag), stages=plan.node_names)
    monitor_causes: list[str] | None = None  # the unconverged solutions' causes, once the monitor counted them
    interrupt = _Interrupt(raise_first=not args.in_process)
    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    wall0 = time.perf_counter()
    try:
        with FlightProgress(f"graph ({mode})") as bar:
            if args.in_process:
                run_in_process(plan, domain_id, bar.update, interrupt.__bool__)
            else:
                outcome = run_processes(plan, domain_id, log_dir, bar.update)
                result.stage_cpu_s, result.converged = outcome.stage_cpu_s, outcome.converged
                monitor_causes = outcome.batch_causes
        result.complete = True
    except KeyboardInterrupt:
        result.aborted = "interrupted"
    except RuntimeError as exc:
        result.aborted = str(exc)
    finally:
        if domain_lock is not None:
            domain_lock.close()
    result.wall_s = time.perf_counter() - wall0
    result.cpu_s = time.process_time()  # this process (with --in-process: every node)
    try:
        return _report(args, plan, result, log_dir, mode, monitor_causes)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _report(args: argparse.Namespace, plan: Any, result: ProcessResult, log_dir: Path, mode: str,
            monitor_causes: list[str] | None = None) -> int:
    """Compare the counts, store the run information, print the outcome; the exit status.

    ``monitor_causes``: the monitor counted the converged solutions (``result.converged``) and these
    are its causes; else (in one process, or a run that failed) they are counted from the output bag."""
    finalized = (Path(args.out_bag) / "metadata.yaml").is_file()
    if finalized:
        batches = CauseLog(lambda line: None)
        with BagReader(args.out_bag) as reader:
            result.counts = {t: n for t, (_, n) in reader.topics.items()}
            result.flight_s = (reader.end_ns - reader.start_ns) * 1e-9 if result.counts else 0.0
            if monitor_causes is None:
                for topic, _, _, msg in reader.messages([t for t in result.counts if t in ATTITUDE_TOPICS]):
                    count_batch(topic, msg, result.converged, batches)
        expected, source = plan.expected_counts, plan.leap_seconds_source
        if result.complete:
            short = {t: (result.counts.get(t, 0), expected[t]) for t in plan.recorded_topics()
                     if t in expected and result.counts.get(t, 0) < expected[t]}
            result.missing = {t: list(v) for t, v in short.items()}
            if short:
                result.complete = False
                line = f"{args.in_bag}: messages missing in {args.out_bag}: {describe_missing(short)}"
                if not args.allow_partial:
                    result.aborted = f"{line}{recover_hint(Path(args.in_bag))}; --allow-partial accepts it"
                else:
                    print(f"spin-att: warning: {line} (--allow-partial)", file=sys.stderr)
        result.causes = ([] if args.in_process else _cause_lines(log_dir)) + (
            batches.summary() if monitor_causes is None else monitor_causes)
        write_run_info(args.out_bag, result.run_info(), source)
    print_causes(result.causes)
    if result.aborted:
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
    reason = no_attitude(plan.stages, result)
    if reason:
        print(f"spin-att: {reason}", file=sys.stderr)
        return EXIT_NO_ATTITUDE
    return 0
