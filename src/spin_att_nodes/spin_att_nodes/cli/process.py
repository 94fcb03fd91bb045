"""``spin-att process IN_BAG OUT_BAG``: offline bag-to-bag reprocessing with the graph's stages, no DDS.

Exit status: 0 done; 2 an error (one line; the output bag, if started, is finalized);
:data:`EXIT_NO_ATTITUDE` (3) the run went through but no attitude batch converged (the line says
why); 130 interrupted (Ctrl-C or SIGTERM, any number of times: the output is finalized).
"""
from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from types import FrameType
from typing import TYPE_CHECKING, Any

from spin_att_nodes.cli._flight_progress import FlightProgress
from spin_att_nodes.pipeline.pipelined import Pipelined, used_groups
from spin_att_nodes.pipeline.registry import default_params_file, graph_specs, stages_from_file

if TYPE_CHECKING:  # imported by run() once the workers are forked (they do not read or write bags)
    from spin_att_nodes.pipeline.process import ProcessResult

COMMAND = "process"
HELP = "reprocess a bag offline: tracker -> diff_phase -> attitude (-> mag_hci), no DDS"
EXIT_NO_ATTITUDE = 3
"""Exit status of a run that went through but produced no attitude at all (no converged batch)."""
ATTITUDE_TOPICS = ("/attitude/batch", "/attitude/mag_hci/batch", "/attitude/joint/batch", "/attitude/smoothed/solution")
WORKER_STAGES = ("tracker",)
"""Stages run in worker processes by default (``pipeline/pipelined.py``; ``+`` joins stages in one
process), the rest here: the tracker in one worker against diff_phase, the GPS attitude, the
mag/HCI batch (which takes only sensor topics), the smoother, frames and the bag's reading and
writing, which all stay here. Measured on the default flight (quiet 2-core machine, 2026-12-17,
3 interleaved rounds): ``tracker`` 5.61-5.87 s for the whole command, ``tracker+mag_hci`` (the
default while the tracker took ~5 CPU s) 6.74-7.23 s: that worker (~5.2 CPU s) was the longer
side and this process waited 2.5 s for it; with the mag/HCI batch here (with its kernels'
loading ~1.2 CPU s) the two are about even (~5.0 and ~4.2 CPU s). (Importing numba here before
the fork would share the import, but adds it to the start-up before the first message;
``registry.preload_shared``.) The workers are started before the stages are built
(``Pipelined.ahead``): the tracker's one-off loading (numba, its kernels: ~0.6 s) then runs
while this process builds its stages and opens the bags, ~0.3 s earlier than a fork after the
construction (:func:`groups_to_start`: only workers the run will use)."""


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
    parser.add_argument("--worker-stages", metavar="NAMES", default=",".join(WORKER_STAGES),
                        help="comma-separated stages to run in worker processes, one process each (stages joined "
                             "by '+' share one: tracker+mag_hci), so that the stages use several cores (the "
                             "output is the same); a process's stages must take nothing from the others "
                             "(default: %(default)s)")
    parser.add_argument("--one-process", action="store_true", help="run every stage in this process")
    parser.add_argument("--allow-partial", action="store_true",
                        help="go on when fewer input messages can be read than the bag counts "
                             "(a warning; run_info says complete: false)")


class StopFlag:
    """SIGINT/SIGTERM handler that only sets a flag: the run stops at the next message boundary.

    No signal, however many and whenever, can interrupt a write or the finalization of a bag.
    """

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count == 2:
            print("spin-att: stopping: finalizing the output bag first", file=sys.stderr)

    def __bool__(self) -> bool:
        return self.count > 0


def no_attitude(stages: list[Any], result: ProcessResult) -> str:
    """'' when the run's attitude stages gave at least one converged batch, else why not (one line).

    The counts along the chain and the most frequent warning causes.
    """
    wanted = [t for s in stages for t in s.output_topics if t in ATTITUDE_TOPICS]
    if not wanted or any(result.converged.get(t, 0) for t in wanted):
        return ""
    chain = ", ".join(f"{t} {result.counts.get(t, 0)}" for t in ("/rf/bursts", "/gnss/tracks", "/gnss/diff_phase"))
    batches = sum(result.counts.get(t, 0) for t in wanted)
    causes = f"; causes: {'; '.join(result.causes[:3])}" if result.causes else ""
    return f"no attitude: 0 converged batches of {batches} ({chain}){causes}"


def print_causes(causes: list[str]) -> None:
    """The end-of-run summary of the warning causes."""
    if causes:
        print(f"spin-att: {len(causes)} warning cause(s):", file=sys.stderr)
        for line in causes:
            print(f"  {line}", file=sys.stderr)


def groups_to_start(groups: list[str], names: list[str] | None) -> list[str]:
    """The worker groups that will have stages of the graph ``names`` (None: the default graph),
    by ``run_process``'s rule (``pipelined.used_groups``), known before the stages are built."""
    return used_groups([spec.name for spec in graph_specs(names)], groups)


def run(args: argparse.Namespace) -> int:
    """Run the stages over the bag; Ctrl-C or an error still leaves a finalized OUT_BAG."""
    stop = StopFlag()
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    groups = [] if args.one_process else [n for n in args.worker_stages.split(",") if n]
    names = args.stages.split(",") if args.stages else None
    try:
        with contextlib.ExitStack() as workers:
            # the workers first, before the stages are built and before the bag I/O is imported
            # (0.12-0.16 s, which the workers do not need): their one-off loading (numba, the
            # tracker's kernels) overlaps this process's start-up instead of delaying the first burst
            ahead = {g: workers.enter_context(Pipelined.ahead(g)) for g in groups_to_start(groups, names)}
            return _run(args, groups, names, ahead, stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run(args: argparse.Namespace, groups: list[str], names: list[str] | None, ahead: dict[str, Pipelined],
         stop: StopFlag) -> int:
    from spin_att_nodes.pipeline.process import ProcessAborted, run_process

    try:
        params = args.params if args.params is not None else default_params_file()
        stages = stages_from_file(params, names)
        if stop:
            raise KeyboardInterrupt
        with FlightProgress("process") as bar:
            result = run_process(args.in_bag, args.out_bag, stages, drop_raw=args.drop_raw, progress=bar.update,
                                 warn=lambda line: print(f"spin-att: warning: {line}", file=sys.stderr),
                                 allow_partial=args.allow_partial, stop_requested=stop.__bool__,
                                 worker=groups, ahead=ahead)
    except ProcessAborted as exc:
        print_causes(exc.result.causes)
        print(f"spin-att: {'' if isinstance(exc.cause, KeyboardInterrupt) else 'error: '}{exc}", file=sys.stderr)
        return 130 if isinstance(exc.cause, KeyboardInterrupt) else 2
    n = sum(result.counts.values())
    print(f"{args.out_bag}: {n} messages, {result.flight_s:.1f} s of flight in {result.wall_s:.1f} s "
          f"({result.realtime_factor:.1f}x realtime), stages {' -> '.join(result.stages)}"
          + (f", {result.dropped} input messages dropped (see warnings)" if result.dropped else "")
          + ("" if result.complete else ", INCOMPLETE: input messages missing (see run_info 'missing')"))
    for topic in sorted(result.counts):
        print(f"  {topic}: {result.counts[topic]}")
    print_causes(result.causes)
    reason = no_attitude(stages, result)
    if reason:
        print(f"spin-att: {reason}", file=sys.stderr)
        return EXIT_NO_ATTITUDE
    return 0
