"""The graph's floor (``make bench``'s ``graph_floor``): ``spin-att graph``'s design on this machine
with the stages' own work and nothing else of the node code.

The same node processes as ``spin-att graph`` (replay, every stage, record, and a monitor
participant in this process), forked after the same imports, on the same topics with the same QoS
and Fast DDS profile, carrying the same messages; but every stage node is a stand-in:

* for each message it takes it deserializes it (as any node of the graph must, no process sharing
  another's objects), spends on its thread the CPU that its stage spent on that message in a
  sequential run in this process just before (:func:`record_calls`: the stage's ``on_message``,
  the messages it built included), then serializes and publishes what the stage returned for it;
  once it took all it is owed, the stage's ``finish`` likewise;
* replay reads the bag and publishes the topics the stages take; record takes the stage outputs and
  writes them into a bag, with the input topics copied from the input bag, as record does.

What it leaves out is everything else a node of ours does: log-time matching, end markers and
their accounting, parameters, the stage's construction, imports and warm-up after the fork, the
stall watch. Its time from the first fork until the last process's part is done (``after_fork_s``)
is what the graph's design costs on this machine beyond its serial start, with the stages' work
as it is (a stand-in spends its stage's measured thread CPU as a busy loop, which no other
process's cache traffic slows; the stages run on one thread each, the default ``worker_threads``);
``imports_s`` is that serial start at its least: the interpreter and the imports of a process that
can fork a node (rclpy, numpy, the codecs), before any plan or preload. Their sum bounds from below
what an implementation of this design, with these stages and codecs, can take here; ``make bench``
sets it against ``process`` as it does the graph.

Run it with ``python -m spin_att_nodes.nodes.graph_floor IN_BAG [--json FILE]``.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import sys
import tempfile
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration

from spin_att_nodes.io.bag import BagError, BagReader, BagWriter
from spin_att_nodes.io.typestore import cdr_stamp_ns, deserialize, serialize
from spin_att_nodes.nodes.base import new_executor, spin_for
from spin_att_nodes.nodes.graph import (
    BACKGROUND_NICE,
    STOP_TIMEOUT_S,
    GraphError,
    GraphPlan,
    NodeProcess,
    exit_reason,
    fork_node,
    preload_nodes,
    private_domain_id,
)
from spin_att_nodes.nodes.qos import graph_dds_env, qos_for
from spin_att_nodes.nodes.topics import ros_type
from spin_att_nodes.pipeline.causes import CauseLog
from spin_att_nodes.pipeline.pipelined import Chain, StageTimes, start_stages
from spin_att_nodes.pipeline.process import seconds_since_process_start
from spin_att_nodes.pipeline.registry import SINK, SOURCE, default_params_file, graph_specs, stages_from_file
from spin_att_nodes.pipeline.stage import Output, Stage
from spin_att_nodes.rosenv import ros_env

IMPORTS_S = seconds_since_process_start()
"""Seconds from this interpreter's start to the end of this module's imports (rclpy, numpy,
rosbags, the stage registry): the serial start that no fork of a node can come before."""
LINGER_S = 0.2
"""How long a process stays after its part (a reliable reader acknowledges on the writer's next
heartbeat, every 50 ms in the graph's profile: a reader that left at once would keep its writer
waiting for the acknowledgement until its lease ran out, 20 s)."""
WAIT_TIMEOUT_S = 30.0
"""How long a stand-in waits for its subscribers, or for its next input, before it gives up."""


class FloorError(RuntimeError):
    """The floor run did not complete; the message names the node and why."""


def _os_threads() -> int:
    """This process's OS threads (the middleware's native ones too)."""
    return len(os.listdir("/proc/self/task"))


THREADS_AT_IMPORT = _os_threads()
"""This process's OS threads once rclpy is imported (it starts two). A fork with more (a DDS
participant's, which stay after its shutdown) could copy a lock held by one of them: the floor's
processes are forked only from a process that has not made one, as ``spin-att graph``'s are."""


def _check_threads() -> None:
    if (now := _os_threads()) > THREADS_AT_IMPORT:
        raise FloorError(f"graph_floor: this process runs {now} threads ({THREADS_AT_IMPORT} after its imports), so its "
                         "forks could deadlock: run it in a fresh process (python -m spin_att_nodes.nodes.graph_floor)")


@dataclass(frozen=True)
class Call:
    """One call of a stage in the sequential run: the input topic (None: ``finish``), the thread
    CPU seconds it took, and what it returned."""

    topic: str | None
    cpu_s: float
    outputs: tuple[Output, ...]


class _Recorder(StageTimes):
    """:class:`StageTimes` that also keeps every call (its thread CPU: the warm-up threads' apart)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: dict[str, list[Call]] = {}

    def timed(self, name: str, call: Callable[..., Any], *args: Any) -> Any:
        c0 = time.thread_time()
        outputs = super().timed(name, call, *args)
        self.calls.setdefault(name, []).append(Call(args[0] if args else None, time.thread_time() - c0, tuple(outputs)))
        return outputs


def record_calls(in_bag: Path, stages: Sequence[Stage]) -> dict[str, list[Call]]:
    """Run ``stages`` over ``in_bag`` in graph order in this process, as ``spin-att process
    --one-process`` does, and return every stage's calls in order (nothing is written)."""
    causes = CauseLog(lambda line: None)
    recorder = _Recorder()
    chain = Chain(stages, lambda out: None, causes, recorder)
    start_stages(stages, causes)  # their one-off loading runs on warm-up threads: not a call's thread CPU
    produced = {t for s in stages for t in s.output_topics}
    consumers: dict[str, list[int]] = {}
    with BagReader(in_bag) as reader:
        for topic, typename, t_ns, raw in reader.raw_messages():
            if topic in produced:
                continue
            if topic not in consumers:
                consumers[topic] = [i for i, s in enumerate(stages) if topic in s.input_topics]
            msg = deserialize(raw, typename) if consumers[topic] else None
            for i in consumers[topic]:
                chain.feed(i, topic, msg, t_ns)
    for i in range(len(stages)):
        chain.finish(i)
    return {s.name: recorder.calls.get(s.name, []) for s in stages}


@dataclass
class FloorNode:
    """One process of the floor run: what it takes (topic -> messages it is owed) and publishes."""

    name: str
    takes: dict[str, int]
    publishes: dict[str, str]
    """topic -> typename."""
    calls: list[Call] = field(default_factory=list)
    nice: int = BACKGROUND_NICE


def floor_nodes(plan: GraphPlan, calls: dict[str, list[Call]]) -> list[FloorNode]:
    """The floor run's processes for ``plan``: replay, the stages (with their ``calls``), record."""
    produced = {t for s in plan.stages for t in s.output_topics}
    counts = {t: n for t, n in plan.expected_counts.items() if t not in produced}  # old estimates are not replayed
    for stage_calls in calls.values():
        for call in stage_calls:
            for out in call.outputs:
                counts[out.topic] = counts.get(out.topic, 0) + 1
    replayed = plan.replayed_topics()
    nodes = [FloorNode(SOURCE, {}, {t: plan.bag_topics[t] for t in replayed})]
    for spec, stage in zip(plan.specs, plan.stages, strict=True):
        takes = {t: counts.get(t, 0) for t in stage.input_topics if t in replayed or t in counts}
        nodes.append(FloorNode(stage.name, {t: n for t, n in takes.items() if n}, dict(stage.output_topics),
                               calls[stage.name], 0 if spec.critical_path else BACKGROUND_NICE))
    nodes.append(FloorNode(SINK, {t: counts.get(t, 0) for t in plan.record_takes() if counts.get(t, 0)}, {}))
    return nodes


def _burn(seconds: float) -> None:
    """Spend ``seconds`` of this thread's CPU."""
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


class _StandIn:
    """The body of one floor process (see the module docstring)."""

    def __init__(self, node: FloorNode, plan: GraphPlan, subscribers: dict[str, int], out_bag: Path,
                 domain_id: int, wait_timeout_s: float, bare: bool) -> None:
        self.spec, self.plan, self.subscribers = node, plan, subscribers
        self.out_bag, self.wait_timeout_s, self.bare = out_bag, wait_timeout_s, bare
        self.ctx = Context()
        rclpy.init(args=[], context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node(node.name, context=self.ctx)
        self.pubs = {t: self.node.create_publisher(ros_type(typename), t, qos_for(t))
                     for t, typename in node.publishes.items()}
        self.pending: dict[str | None, deque[Call]] = {}
        for call in node.calls:
            self.pending.setdefault(call.topic, deque()).append(call)
        self.taken = dict.fromkeys(node.takes, 0)
        self.matched = not self.pubs
        self.writer: BagWriter | None = None
        if node.name == SINK and not bare:
            self.writer = BagWriter(out_bag).__enter__()
        types = {**plan.bag_topics, **{t: ty for s in plan.stages for t, ty in s.output_topics.items()}}
        for topic in node.takes:
            typename = types[topic]
            self.node.create_subscription(ros_type(typename), topic, self._on(topic, typename), qos_for(topic), raw=True)
        self.executor = new_executor(self.ctx)
        self.executor.add_node(self.node)
        self.last_input = time.monotonic()
        self.codec_cpu_s = 0.0
        """Thread CPU seconds of this process's deserializations and serializations."""

    def _await_matched(self) -> None:
        deadline = time.monotonic() + self.wait_timeout_s
        while not self.matched:
            short = {t: (p.get_subscription_count(), self.subscribers.get(t, 1)) for t, p in self.pubs.items()
                     if p.get_subscription_count() < self.subscribers.get(t, 1)}
            if not short:
                self.matched = True
                return
            if time.monotonic() >= deadline:
                raise FloorError(f"{self.spec.name}: subscribers (matched of needed) after {self.wait_timeout_s} s: "
                                 f"{ {t: f'{have} of {need}' for t, (have, need) in short.items()} }")
            time.sleep(0.002)  # matching runs on the middleware's threads (this may be a callback)

    def _emit(self, call: Call) -> None:
        _burn(call.cpu_s)
        for out in call.outputs:
            self._await_matched()
            self.pubs[out.topic].publish(out.msg if self.bare else self._codec(serialize, out.msg, out.typename))

    def _codec(self, call: Callable[[Any, str], Any], data: Any, typename: str) -> Any:
        """``call(data, typename)`` (a serialization or deserialization), its thread CPU added to ``codec_cpu_s``."""
        c0 = time.thread_time()
        out = call(data, typename)
        self.codec_cpu_s += time.thread_time() - c0
        return out

    def _on(self, topic: str, typename: str) -> Callable[[bytes], None]:
        queue = self.pending.get(topic, deque())

        def on_raw(data: bytes) -> None:
            self.taken[topic] += 1
            self.last_input = time.monotonic()
            if self.writer is not None:
                self.writer.write_raw(topic, typename, data, cdr_stamp_ns(data, typename) or 0)
                return
            if not self.bare:
                self._codec(deserialize, data, typename)
            if queue:
                self._emit(queue.popleft())

        return on_raw

    def run(self) -> dict[str, Any]:
        """Do this process's part; returns what it took per topic (``taken``) and the
        ``perf_counter`` time its part was done (``done``: its last output sent, or the bag closed)
        and the thread CPU of its codec calls (``codec_cpu_s``)."""
        if self.spec.name == SOURCE:
            self._await_matched()
            with BagReader(self.plan.in_bag) as reader:
                for topic, _, _, data in reader.raw_messages(list(self.pubs)):
                    self.pubs[topic].publish(data)
        if self.writer is not None:
            with BagReader(self.plan.in_bag) as reader:  # record's copy of the input topics
                for topic, typename, t_ns, data in reader.raw_messages(self.plan.copied_topics()):
                    self.writer.write_raw(topic, typename, data, t_ns)
        while any(self.taken[t] < n for t, n in self.spec.takes.items()):
            if time.monotonic() - self.last_input > self.wait_timeout_s:
                short = {t: f"{self.taken[t]} of {n}" for t, n in self.spec.takes.items() if self.taken[t] < n}
                raise FloorError(f"{self.spec.name}: inputs short after {self.wait_timeout_s} s without one: {short}")
            spin_for(self.executor, 0.02)
        for call in self.pending.get(None, ()):
            self._emit(call)
        if self.writer is not None:
            self.writer.close()
        done = time.perf_counter()
        for pub in self.pubs.values():
            pub.wait_for_all_acked(Duration(seconds=self.wait_timeout_s))
        spin_for(self.executor, LINGER_S)  # its readers acknowledge what they took
        return {"taken": self.taken, "done": done, "codec_cpu_s": self.codec_cpu_s}

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@dataclass
class FloorResult:
    """What :func:`run_floor` measured."""

    after_fork_s: float
    """Wall seconds from the first fork until the last process's part was done."""
    cpu_s: float
    """CPU seconds of every floor process and of this one's monitor participant, after the fork."""
    node_cpu_s: dict[str, float]
    taken: dict[str, dict[str, int]]
    """Per process, the messages it took per topic (each what it is owed)."""
    stage_cpu_s: dict[str, float]
    """Per stage, the CPU of its calls in the sequential run (what its stand-in spends)."""
    deliveries: int
    """Messages taken by a process, counted over every process (a message taken twice counts twice)."""
    done_s: dict[str, float] = field(default_factory=dict)
    """Per process, when its part was done, in seconds after the first fork."""
    codec_cpu_s: float = 0.0
    """Of ``cpu_s``, the stand-ins' deserializations of what they took and serializations of what
    they published (thread CPU, every process; 0 with ``bare``): what a free codec would save."""
    imports_s: float = IMPORTS_S

    @property
    def total_s(self) -> float:
        """The floor of a ``spin-att graph`` run: the least serial start plus the run after the forks."""
        return self.imports_s + self.after_fork_s


def _stand_in_main(node: FloorNode, plan: GraphPlan, subscribers: dict[str, int], domain_id: int,
                   wait_timeout_s: float, bare: bool) -> Callable[[], int]:
    """The body of ``node``'s process (for :func:`graph.fork_node`): its part, then its result as
    the log's last line; a failure's reason as its first line (the parent names it), status 1."""

    def main() -> int:
        try:
            stand_in = _StandIn(node, plan, subscribers, plan.out_bag, domain_id, wait_timeout_s, bare)
            try:
                part = stand_in.run()
            finally:
                stand_in.close()
        except Exception as exc:
            print(f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}", file=sys.stderr, flush=True)
            return 1
        print(json.dumps(part), flush=True)
        return 0

    return main


def run_floor(in_bag: str | Path, params: str | Path | None = None, stages: Sequence[str] | None = None,
              leave_out: Sequence[str] = (), wait_timeout_s: float = WAIT_TIMEOUT_S, bare: bool = False) -> FloorResult:
    """Record the stages' calls on ``in_bag``, then run the floor graph (see the module docstring).

    ``stages``: a subset of the graph, as ``spin-att graph --stages``; ``leave_out``: processes not
    started (a failure path: their consumers' or producers' wait runs out); ``bare``: the
    middleware alone, no stage CPU and no codec (the stand-ins publish the outputs' bytes made
    before the forks and decode nothing, record writes nothing).

    Call it in a process that has made no rclpy context (the module's command does): it forks.

    Raises:
        FloorError: a process failed or waited past ``wait_timeout_s`` (its log's first line), or
            this process runs more threads than after its imports.
    """
    params = Path(params) if params is not None else default_params_file()
    with tempfile.TemporaryDirectory(prefix="spin_att_floor_") as tmp:
        work = Path(tmp)
        plan = GraphPlan.make(in_bag, work / "out", params, graph_specs(stages), stages_from_file(params, stages), True)
        _check_threads()  # before the stages' run: it would be for nothing
        calls = record_calls(plan.in_bag, plan.stages)
        if bare:  # no stage CPU, the outputs' bytes made here (untimed)
            calls = {name: [Call(c.topic, 0.0, tuple(Output(o.topic, o.typename, serialize(o.msg, o.typename), o.log_time_ns)
                                                     for o in c.outputs)) for c in stage_calls]
                     for name, stage_calls in calls.items()}
        subscribers = plan.expected_subscribers()
        for topic in plan.monitored_topics():
            subscribers[topic] = subscribers.get(topic, 0) + 1
        nodes = [n for n in floor_nodes(plan, calls) if n.name not in leave_out]
        preload_nodes(plan, [SINK, SOURCE, *plan.node_names])  # untimed: the type supports, as the graph's forks find them
        domain_id, lock = private_domain_id()
        saved_env = dict(os.environ)
        try:
            os.environ.update(graph_dds_env(ros_env()))
            _check_threads()  # the stages' warm-up threads have ended
            gc.collect()
            gc.freeze()  # the recorded calls stay shared: no collection in a child touches (copies) them
            wall0, cpu0 = time.perf_counter(), time.process_time()
            env = dict(os.environ)
            procs = {n.name: fork_node(n.name, [], env, work / f"{n.name}.log", n.nice,
                                       _stand_in_main(n, plan, subscribers, domain_id, wait_timeout_s, bare))
                     for n in nodes}
            failed = _monitor(plan, procs, domain_id)
            cpu = {name: proc.cpu_s or 0.0 for name, proc in procs.items()}
            cpu["monitor"] = time.process_time() - cpu0
        finally:
            gc.unfreeze()
            os.environ.clear()
            os.environ.update(saved_env)
            if lock is not None:
                lock.close()
        if failed:
            lines = (work / f"{failed}.log").read_text(errors="replace").strip().splitlines() or ["(no output)"]
            raise FloorError(f"graph_floor: {failed} {exit_reason(procs[failed].returncode or 0)}: {lines[0]}")
        parts = {n.name: json.loads((work / f"{n.name}.log").read_text().strip().splitlines()[-1]) for n in nodes}
    done_s = {name: part["done"] - wall0 for name, part in parts.items()}
    taken = {name: part["taken"] for name, part in parts.items()}
    return FloorResult(max(done_s.values()), sum(cpu.values()), cpu, taken,
                       {name: sum(c.cpu_s for c in stage_calls) for name, stage_calls in calls.items()},
                       sum(sum(t.values()) for t in taken.values()), done_s,
                       sum(part["codec_cpu_s"] for part in parts.values()))


def _monitor(plan: GraphPlan, procs: dict[str, NodeProcess], domain_id: int) -> str | None:
    """The parent's participant (``spin-att graph``'s monitor takes the batch topics) until every
    process exited, or one failed: its name (the others are killed then: nothing of theirs is kept)."""
    os.nice(BACKGROUND_NICE)  # as the graph's parent, once the nodes are forked
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=domain_id)
    node = rclpy.create_node("graph_monitor", context=ctx)
    types = {t: ty for s in plan.stages for t, ty in s.output_topics.items()}
    for topic in plan.monitored_topics():
        node.create_subscription(ros_type(types[topic]), topic, lambda data: None, qos_for(topic), raw=True)
    executor = new_executor(ctx)
    executor.add_node(node)
    try:
        while True:
            codes = {name: proc.poll() for name, proc in procs.items()}
            failed = next((name for name, code in codes.items() if code), None)
            if failed is not None or None not in codes.values():
                return failed
            spin_for(executor, 0.02)
    finally:
        for proc in procs.values():
            proc.send_signal(signal.SIGKILL)
            proc.wait(STOP_TIMEOUT_S)
        executor.remove_node(node)
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def main(argv: list[str] | None = None) -> int:
    """``python -m spin_att_nodes.nodes.graph_floor IN_BAG``: print the floor (and write ``--json``)."""
    parser = argparse.ArgumentParser(prog="python -m spin_att_nodes.nodes.graph_floor", description=__doc__.splitlines()[0])
    parser.add_argument("in_bag", type=Path)
    parser.add_argument("--params", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None, help="write the result here")
    parser.add_argument("--stages", default=None, help="comma-separated subset of the graph (default: all)")
    parser.add_argument("--leave-out", default="", help="comma-separated processes not to start (a failure path)")
    parser.add_argument("--bare", action="store_true",
                        help="the deliveries and processes alone: no stage CPU, no codec, no bag written")
    parser.add_argument("--wait-timeout-s", type=float, default=WAIT_TIMEOUT_S,
                        help="how long a process waits for its subscribers or its next input (default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        result = run_floor(args.in_bag, args.params, args.stages.split(",") if args.stages else None,
                           [n for n in args.leave_out.split(",") if n], args.wait_timeout_s, args.bare)
    except (BagError, GraphError, FloorError) as exc:  # one line naming what was wrong
        print(f"graph_floor: {exc}" if not str(exc).startswith("graph_floor:") else exc, file=sys.stderr)
        return 1
    data = {**result.__dict__, "total_s": result.total_s}
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=2) + "\n")
    print(f"graph floor: {result.total_s:.2f} s ({result.imports_s:.2f} s imports + {result.after_fork_s:.2f} s after "
          f"the forks), {result.cpu_s:.2f} CPU s after the forks (codecs {result.codec_cpu_s:.2f}), "
          f"{result.deliveries} messages taken")
    for name, cpu_s in result.node_cpu_s.items():
        own = result.stage_cpu_s.get(name)
        ended = f"  done {result.done_s[name]:.2f} s after the forks" if name in result.done_s else ""
        print(f"  {name:18s} {cpu_s:6.2f} CPU s" + (f"  (its stage's calls {own:.2f})" if own is not None else "") + ended)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
