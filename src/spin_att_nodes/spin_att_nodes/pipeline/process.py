"""Offline bag-to-bag reprocessing: the graph's stages chained in one process, no DDS.

Messages stream from the input bag through every stage whose inputs include their topic;
stage outputs cascade to downstream stages and are written to the output bag as produced.
Memory does not grow with the bag: only what the stages buffer (a few bursts) is held.

As in the nodes (``nodes/base.py: StageNode``), a message a stage cannot handle is dropped and
a failing ``finish()`` is noted; so ``process`` and ``graph`` give the same output on the same
bag. Warnings go through a :class:`spin_att_nodes.pipeline.causes.CauseLog`: one line per
distinct cause, then a count, and a summary of the causes at the end (``ProcessResult.causes``).

Nothing is lost silently: reading fewer input messages than the input bag's own counts is an
error (``BagIncomplete``), or with ``allow_partial`` a warning, and the run information then
says ``complete: false`` with the shortfall under ``missing``. Anything else that stops the run (Ctrl-C, a
bag read error, an exception outside the stages) still leaves a finalized, readable output bag
holding everything written up to that point, and raises :class:`ProcessAborted` saying so.

Run information (wall time, flight time, realtime factor, completeness, per-topic counts) is
stored in the output bag's ``metadata.yaml`` as ``custom_data["spin_att.run_info"]`` (a JSON
string; rosbag2 keeps custom data as string -> string), so ``spin-att report`` can show it;
``spin-att graph`` writes the same record.
"""
from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from spin_att_nodes.io.bag import (
    BagError,
    BagReader,
    BagWriter,
    describe_missing,
    read_custom_data,
    rewrite_with_custom_data,
)
from spin_att_nodes.io.typestore import deserialize
from spin_att_nodes.pipeline.causes import CauseLog
from spin_att_nodes.pipeline.pipelined import (
    TIMES,
    Chain,
    Event,
    Pipelined,
    Read,
    Reply,
    StageTimes,
    pipelined_messages,
    remote,
    start_stages,
    used_groups,
    worker_split,
)
from spin_att_nodes.pipeline.stage import Output, Stage

RAW_TOPIC = "/rf/bursts"
ATTITUDE_BATCH = "spin_att_msgs/msg/AttitudeBatch"
RUN_INFO_KEY = "spin_att.run_info"
"""Key of the run information in the output bag's metadata ``custom_data``."""


@dataclass
class ProcessResult:
    """What a run wrote and how long it took (also the bag's run information)."""

    command: str = "process"
    input_bag: str = ""
    stages: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    complete: bool = False
    aborted: str = ""
    dropped: int = 0
    missing: dict[str, list[int]] = field(default_factory=dict)
    """topic -> [messages read, messages the input bag counts], for topics that fell short."""
    causes: list[str] = field(default_factory=list)
    """Warning summary: one line per distinct cause, ``N x <first occurrence>``."""
    converged: dict[str, int] = field(default_factory=dict)
    """Attitude batch topic -> batches that converged (a batch that did not is a warning cause)."""
    flight_s: float = 0.0
    wall_s: float = 0.0
    stage_wall_s: dict[str, float] = field(default_factory=dict)
    """Stage name -> wall seconds in its ``on_message`` and ``finish`` calls (where it ran)."""
    stage_cpu_s: dict[str, float] = field(default_factory=dict)
    """Stage name -> CPU seconds of the same calls (its process's: :class:`.pipelined.StageTimes`)."""
    worker: list[str] = field(default_factory=list)
    """Stages that ran in worker processes (:mod:`.pipelined`; empty: all in one process)."""
    cpu_s: float = 0.0
    """CPU seconds of this process (all its threads, start-up included) at the end of the run."""
    worker_cpu_s: float = 0.0
    """CPU seconds of the worker processes together (0 without one): with :attr:`cpu_s` and the
    stage times, how the work falls on the processes."""
    main_wait_s: float = 0.0
    """Wall seconds this process waited for the workers' replies (0 without a worker)."""
    worker_wait_s: float = 0.0
    """Wall seconds the workers waited for this process's requests before their last replies, summed (0 without one)."""
    startup_s: float = 0.0
    """Wall seconds from this process's start (interpreter launch, imports, stage construction,
    bag opening, the worker's start) to the first input message read: the start-up of
    ``spin-att process`` (``make bench``)."""

    @property
    def realtime_factor(self) -> float:
        """Flight time covered divided by wall time (0 when nothing ran)."""
        return self.flight_s / self.wall_s if self.wall_s > 0 else 0.0

    def run_info(self) -> dict[str, Any]:
        """The JSON-able record stored in the output bag."""
        return {**asdict(self), "realtime_factor": self.realtime_factor}


class ProcessAborted(RuntimeError):
    """The run stopped early; the output bag is finalized. ``result`` says what it holds."""

    def __init__(self, out_bag: Path, result: ProcessResult, cause: BaseException) -> None:
        self.result = result
        self.cause = cause
        n = sum(result.counts.values())
        super().__init__(
            f"{result.aborted}; {out_bag} is finalized and readable with {n} messages "
            f"up to {result.flight_s:.1f} s of flight"
        )


def proc_stat(pid: int | str = "self") -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` after the command name (the process state first; times
    in clock ticks), None where it cannot be read (no /proc, the process is gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def seconds_since_process_start() -> float:
    """Wall seconds since this process started (its start time in ``/proc/self/stat``, in clock
    ticks since boot, against the boot clock: 10 ms resolution; 0 where there is no /proc)."""
    fields = proc_stat()
    if fields is None:
        return 0.0
    return time.clock_gettime(time.CLOCK_BOOTTIME) - int(fields[19]) / os.sysconf("SC_CLK_TCK")


def write_run_info(bag: str | Path, info: dict[str, Any], leap_seconds_source: str | None = None) -> None:
    """Store ``info`` (JSON) in a finalized bag's ``custom_data`` under :data:`RUN_INFO_KEY`
    (metadata.yaml and the MCAP ``rosbag2`` record; :func:`.bag.rewrite_with_custom_data`), and
    ``leap_seconds_source`` (the input bag's) in its time base record."""
    rewrite_with_custom_data(bag, {RUN_INFO_KEY: json.dumps(info, sort_keys=True)}, leap_seconds_source)


def read_run_info(bag: str | Path) -> dict[str, Any] | None:
    """The run information stored by :func:`write_run_info`, or None when the bag has none."""
    try:
        raw = read_custom_data(bag).get(RUN_INFO_KEY)
    except (OSError, yaml.YAMLError, AttributeError, TypeError):
        return None
    return json.loads(raw) if raw else None


def count_batch(topic: str, msg: Any, converged: dict[str, int], causes: CauseLog) -> None:
    """Count an attitude batch (a message with ``converged``) by topic; one that did not converge is a cause."""
    if not hasattr(msg, "converged"):
        return
    converged[topic] = converged.get(topic, 0) + bool(msg.converged)
    if not msg.converged:
        causes.warn(f"{topic}: batch not converged: {msg.status_reason or 'no reason given'}")


def _ignore(_: str) -> None:
    return None


def run_process(
    in_bag: str | Path,
    out_bag: str | Path,
    stages: Sequence[Stage],
    drop_raw: bool = False,
    progress: Callable[[int, int, int], Any] | None = None,
    warn: Callable[[str], None] = _ignore,
    allow_partial: bool = False,
    stop_requested: Callable[[], bool] = lambda: False,
    worker: Sequence[str] = (),
    ahead: Mapping[str, Pipelined] | None = None,
) -> ProcessResult:
    """Run ``stages`` (in graph order) over ``in_bag`` and write everything to ``out_bag``.

    Args:
        in_bag: the input bag directory.
        out_bag: the output bag directory (must not exist).
        stages: the stages, in graph order (``pipeline/registry.py``).
        drop_raw: leave ``/rf/bursts`` out of the output.
        progress: called as ``progress(log_time_ns, start_ns, end_ns)`` after each input message.
        warn: receives the first line of each warning cause (:class:`CauseLog`).
        allow_partial: go on when fewer input messages can be read than the bag counts (a
            warning; ``complete`` is then false and ``missing`` has the numbers).
        stop_requested: polled between messages; true stops the run as Ctrl-C does (the signal
            handlers of ``spin-att process`` only set a flag, so no signal can land inside a
            write and every output is finalized whole).
        worker: stages to run in worker processes (:mod:`.pipelined`: the same output, on
            several cores), one process per item: a stage name, or several joined by ``+``
            (``("tracker", "mag_hci")``: two workers; ``("tracker+mag_hci",)``: one). A group must
            take nothing from the stages outside it. Empty (or every stage named, or a daemonic
            process, which may not start one) runs everything here.
        ahead: workers already started for some of these groups (``Pipelined.ahead``, keyed by
            the group as in ``worker``), used instead of starting them here (and closed here
            like those; the caller closes the ones not used).

    Raises ``PipelineError`` (before anything runs) when a ``worker`` stage takes the output of
    a stage outside its group.

    Input topics that a stage produces itself (old estimates in a reprocessed bag) are not
    copied, so the output holds one version of each.

    Raises:
        ProcessAborted: the run stopped early (Ctrl-C, an input bag that cannot be read whole,
            or an exception, kept as ``cause``); the output bag is finalized and holds
            everything up to that point.
    """
    out_bag = Path(out_bag)
    daemon = multiprocessing.current_process().daemon
    split = worker_split(stages, used_groups([s.name for s in stages], worker)) if not daemon else {}
    groups = list(split.values())
    owner = {i: w for w, group in enumerate(groups) for i in group}
    result = ProcessResult(input_bag=str(in_bag), stages=[s.name for s in stages],
                           worker=[s.name for i, s in enumerate(stages) if i in owner])
    produced = {topic for stage in stages for topic in stage.output_topics}
    consumers: dict[str, list[int]] = {}
    wall0 = time.perf_counter()
    failure: BaseException | None = None
    causes = CauseLog(warn)
    with contextlib.ExitStack() as stack:
        # the workers first: their stages' warm-ups (start_stages) overlap the opening of the bags
        ahead = ahead or {}
        pipes = [stack.enter_context(ahead[name].attach(stages, group) if name in ahead else Pipelined(stages, group))
                 for name, group in split.items()]
        reader = stack.enter_context(BagReader(in_bag, allow_partial=allow_partial))
        writer = stack.enter_context(BagWriter(out_bag))
        start_ns, end_ns = reader.start_ns, reader.end_ns
        writer.leap_seconds_source = reader.leap_seconds_source or writer.leap_seconds_source
        if reader.fallback:
            causes.warn(f"{in_bag}: {reader.fallback}")

        def sink(out: Output) -> None:
            writer.write(out.topic, out.typename, out.msg, out.log_time_ns)
            count_batch(out.topic, out.msg, result.converged, causes)

        chain = Chain([remote(s, inputs=False) if i in owner else s for i, s in enumerate(stages)], sink, causes)
        replay = _Replay(writer, chain, causes, result)
        last_ns = start_ns
        try:
            items: Iterator[tuple[Read, list[Reply]]] = (
                pipelined_messages(reader.raw_messages(), pipes, lambda topic: topic not in produced) if pipes else
                ((Read(topic, typename, t_ns, raw), []) for topic, typename, t_ns, raw in reader.raw_messages()
                 if topic not in produced))
            for item, replies in items:
                if not result.startup_s:
                    result.startup_s = seconds_since_process_start()
                    # this process's warm-ups (the workers' ran from their start) begin with the stream,
                    # before any stage is fed: their threads would slow the bag opening and first read
                    start_stages([s for i, s in enumerate(stages) if i not in owner], causes)
                if not (drop_raw and item.topic == RAW_TOPIC):
                    writer.write_raw(item.topic, item.typename, item.raw, item.t_ns)
                if item.error is not None:  # copied, then the run stops, as where it is deserialized here
                    raise item.error
                segments = dict(zip(item.workers, replies, strict=True))
                if item.topic not in consumers:
                    consumers[item.topic] = [i for i, s in enumerate(stages) if item.topic in s.input_topics]
                for i in consumers[item.topic]:  # in graph order, the worker stages' calls replayed
                    if i in owner:
                        replay(segments[owner[i]][i], item)
                    else:
                        chain.feed(i, item.topic, item.message(), item.t_ns)
                last_ns = item.t_ns
                if progress is not None:
                    progress(item.t_ns, start_ns, end_ns)
                if stop_requested():
                    raise KeyboardInterrupt
            if reader.missing:
                causes.warn(f"{in_bag}: messages missing, going on without them (--allow-partial): "
                            f"{describe_missing(reader.missing)}")
            for pipe in pipes:  # sent already when the input was read whole (pipelined_messages)
                pipe.send_finish()
            last = {w: max(group) for w, group in enumerate(groups)}
            for i in range(len(stages)):  # the workers finish their stages meanwhile
                if i not in owner:
                    chain.finish(i)
                    continue
                pipe = pipes[owner[i]]
                replay(pipe.reply()[i], None)
                if i == last[owner[i]]:  # its last reply: the worker can go while the stages here finish
                    replay(pipe.reply()[TIMES], None)
                    pipe.stop()
            result.complete = not reader.missing
        except (KeyboardInterrupt, Exception) as exc:  # finalize, then report what the bag holds
            failure = exc
            reason = ("interrupted" if isinstance(exc, KeyboardInterrupt)
                      else str(exc) if isinstance(exc, BagError) else f"{type(exc).__name__}: {exc}")
            result.aborted = reason.splitlines()[0] if reason else type(exc).__name__
        result.missing = {t: [got, want] for t, (got, want) in reader.missing.items()}
        result.causes = causes.summary()
        result.flight_s = (last_ns - start_ns) * 1e-9
        result.dropped = chain.dropped + replay.dropped
        result.counts = dict(writer.counts)
        result.stage_wall_s = {s.name: replay.times.wall_s.get(s.name, chain.times.wall_s.get(s.name, 0.0))
                               for s in stages}
        result.stage_cpu_s = {s.name: replay.times.cpu_s.get(s.name, chain.times.cpu_s.get(s.name, 0.0))
                              for s in stages}
        result.wall_s = time.perf_counter() - wall0
        result.cpu_s = time.process_time()
        result.main_wait_s = sum(pipe.wait_s for pipe in pipes)
        writer.set_custom_data(RUN_INFO_KEY, json.dumps(result.run_info(), sort_keys=True))
    if failure is not None:
        raise ProcessAborted(out_bag, result, failure) from failure
    return result


class _Replay:
    """Replays the worker's events (:mod:`.pipelined`) into the writer and the main chain."""

    def __init__(self, writer: BagWriter, chain: Chain, causes: CauseLog, result: ProcessResult) -> None:
        self.writer, self.chain, self.causes, self.result = writer, chain, causes, result
        self.dropped = 0
        self.times = StageTimes()

    def __call__(self, events: list[Event], item: Read | None) -> None:
        """Replay one stage's events: of feeding it ``item`` (None: of its finish)."""
        outs: list[Output] = []
        for event in events:
            kind = event[0]
            if kind == "out":
                _, topic, typename, raw, t_ns = event
                self.writer.write_raw(topic, typename, raw, t_ns)
                wanted = typename == ATTITUDE_BATCH or any(topic in s.input_topics for s in self.chain.stages)
                out = Output(topic, typename, deserialize(raw, typename) if wanted else None, t_ns)
                if out.msg is not None:
                    count_batch(topic, out.msg, self.result.converged, self.causes)
                outs.append(out)
            elif kind == "feed":
                _, j, k = event
                fed = Output(item.topic, item.typename, item.message(), item.t_ns) if k is None and item else outs[k]
                self.chain.feed(j, fed.topic, fed.msg, fed.log_time_ns)
            elif kind == "warn":
                self.causes.warn(event[1])
            elif kind == "drop":
                self.dropped += 1
            elif kind == "times":
                self.times.wall_s.update(event[1])
                self.times.cpu_s.update(event[2])
                self.result.worker_cpu_s += event[3]
                self.result.worker_wait_s += event[4]
