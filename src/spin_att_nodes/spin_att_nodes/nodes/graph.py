"""The whole node graph ``replay -> tracker -> diff_phase -> attitude (-> mag_hci) -> record``
over one bag, as separate OS processes or in one process (behind ``spin-att graph``).

The graph (which stages, in which order) comes from ``pipeline/registry.py``. Every node reads
the user's parameter file (``--params-file``) plus a generated one that sets what a run needs:

* ``replay``: ``bag``, the ``topics`` a stage takes, ``wait_for_subscribers`` with every
  replayed topic's number of subscribers (``topic=N``: the stages taking it), so no
  node misses the first messages, and ``wait_for_graph`` with every topic of the run and its
  subscribers (:meth:`GraphPlan.expected_subscribers`: the stages' outputs too); ``publish_clock`` false: every log time a node needs comes on
  ``/replay/log_times`` and every stage output has a header stamp, so ``/clock`` (one message per
  log time, to record) would be 17 000 publications and callbacks for nothing on the 60 s flight;
* ``record``: ``output``, the ``topics`` to record from DDS (every stage output),
  ``copy_topics`` (the input topics, less ``/rf/bursts`` with ``drop_raw``: copied from
  ``copy_from``, the input bag, as ``spin-att process`` copies them, the same bytes at the same
  log times; :meth:`GraphPlan.copied_topics`), ``log_times_from`` (none: it takes no replayed
  topic) and ``expect_end_from`` (replay and every stage): the bag is finalized once every
  ``/<node>/end`` marker arrived with all the messages it announced.

One process per node: every node process is forked from the ``spin-att graph`` process, which
has imported rclpy, numpy and the stage modules once (0.45-0.53 CPU s that each node's own
interpreter paid again), before any rclpy context or DDS participant exists; each child then
runs its node's ``main`` as the executable does (:func:`fork_node`). Record and replay are
forked first, before the stages' imports (scipy's, and numba's on the JIT), which this process then loads
for the stage nodes while those two start up; replay waits until it sees every topic's subscribers in the ROS graph (the stages consuming it,
plus record: its ``wait_for_graph``) and its own writers matched, so no node publishes before
its consumers exist. Every node but the tracker's runs at a lower priority
(:data:`BACKGROUND_NICE`): the tracker's work sets the run's length, the others have time to spare.
A monitor node (in the parent, created after the forks, which then gives way as well) follows the run.
The run ends by itself when record has finalized the bag; every node exits. The monitor also
follows the stages' outputs and end markers for the progress bar.

Each process run gets a private ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE``
(``LOCALHOST`` unless set) from :func:`spin_att_nodes.rosenv.ros_env`, and the graph's Fast DDS
profile (50 ms heartbeats, :func:`spin_att_nodes.nodes.qos.graph_dds_env`) unless the user names one.
"""
from __future__ import annotations

import contextlib
import gc
import importlib
import inspect
import os
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import rclpy
import yaml
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    GetParameterTypes,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.context import Context
from rclpy.node import Node
from rclpy.type_support import check_for_type_support
from type_description_interfaces.srv import GetTypeDescription

from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.typestore import cdr_stamp_ns, deserialize, typestore
from spin_att_nodes.nodes.base import SPIN_SLICE_S, StageNode, new_executor, spin_for
from spin_att_nodes.nodes.orphan import PARENT_ENV
from spin_att_nodes.nodes.qos import graph_dds_env, qos_for
from spin_att_nodes.nodes.record import RecordNode
from spin_att_nodes.nodes.replay import ReplayNode
from spin_att_nodes.nodes.runner import InProcessGraph
from spin_att_nodes.nodes.topics import END_TYPE, LOG_TIMES_TYPE, TOPIC_TYPES, end_topic, log_times_topic, ros_type
from spin_att_nodes.pipeline.causes import CauseLog
from spin_att_nodes.pipeline.process import RAW_TOPIC, count_batch, proc_stat
from spin_att_nodes.pipeline.registry import SINK, SOURCE, StageSpec, preload_shared
from spin_att_nodes.pipeline.stage import Stage
from spin_att_nodes.rosenv import reserve_domain_id, ros_env

FAILURE_POLL_S = 0.1
"""How often the run checks for a node that exited with an error."""
STOP_TIMEOUT_S = 15.0
"""After Ctrl-C or a failure: how long a node may take to exit on SIGINT (then SIGTERM, SIGKILL)."""
STALL_TIMEOUT_S = 60.0
"""A node still running this long after every node upstream of it exited, idle all that time
(:data:`STALL_CPU_FRACTION`), waits for end markers or messages that can no longer come: the run
stops with an error naming it (:meth:`_Processes.stalled`) instead of waiting for ever. A node's
own wait for missing messages (``end_timeout_s``, 10 s) ends well before."""
STALL_CPU_FRACTION = 0.05
"""Below this share of one core over :data:`STALL_TIMEOUT_S` a node counts as idle (a node at
work uses a whole core; one waiting on its executor, a few thousandths)."""
BACKGROUND_NICE = 10
"""The niceness of every node process but the critical-path stage's (``StageSpec.critical_path``,
the tracker), which keeps this process's.

Nine processes share two cores, and the scheduler shares a core fairly among those that are
runnable: on the 60 s flight replay publishes the whole bag in ~0.7 s, and while record, frames,
mag_hci and the GPS stages worked through it the tracker's thread waited in the run queue for
1.1-1.8 s of its ~4.5 s of bursts (``/proc/<pid>/task/<tid>/schedstat``), with every later stage
waiting for its output. At nice 10 (a weight of 110 against 1024) the others take what the tracker
leaves: it waited 0.33-0.5 s, and its 120 bursts took 3.4-3.5 s instead of 4.4-5.1 s. The nodes
stay in this process's session (their own process group, so a terminal's Ctrl-C still reaches
only this process): with the kernel's autogroup scheduling each session is a group shared
fairly with the others, and niceness counts only inside one."""


class GraphError(RuntimeError):
    """The graph could not run to the end; the message says which node and why."""


@dataclass
class GraphPlan:
    """Everything a run needs: nodes, their generated parameters, the expected subscribers."""

    in_bag: Path
    out_bag: Path
    params_file: Path | None
    specs: list[StageSpec]
    stages: list[Stage]
    drop_raw: bool = False
    allow_partial: bool = False
    bag_topics: dict[str, str] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    expected_counts: dict[str, int] = field(default_factory=dict)
    """The input bag's own message count per topic (what record must end up with)."""
    leap_seconds_source: str | None = None
    """The input bag's leap-second source (kept in the output's time base record)."""
    counted_topics: tuple[str, ...] = ()
    """Stage outputs whose converged solutions ``spin-att graph`` reports (its attitude batches and
    solutions): its monitor counts them from its own copies of the messages (:class:`GraphOutcome`)."""

    @classmethod
    def make(
        cls, in_bag: str | Path, out_bag: str | Path, params_file: str | Path | None,
        specs: Sequence[StageSpec], stages: Sequence[Stage], drop_raw: bool = False,
    ) -> GraphPlan:
        """Plan a run; reads the input bag's topics and time span."""
        plan = cls(Path(in_bag), Path(out_bag), Path(params_file) if params_file else None,
                   list(specs), list(stages), drop_raw)
        with BagReader(plan.in_bag) as reader:
            plan.bag_topics = {t: typename for t, (typename, _) in reader.topics.items()}
            plan.start_ns, plan.end_ns = reader.start_ns, reader.end_ns
            plan.expected_counts, plan.leap_seconds_source = reader.expected_counts, reader.leap_seconds_source
        if plan.out_bag.exists():
            raise GraphError(f"{plan.out_bag}: output bag already exists")
        return plan

    @property
    def node_names(self) -> list[str]:
        """The stage nodes, in graph order."""
        return [s.name for s in self.specs]

    def recorded_topics(self) -> list[str]:
        """What record writes: the input topics (as ``process`` copies them) and every stage output."""
        produced = {t for s in self.stages for t in s.output_topics}
        inputs = [t for t in self.bag_topics if t not in produced and not (self.drop_raw and t == RAW_TOPIC)]
        return sorted(set(inputs) | produced)

    def replayed_topics(self) -> list[str]:
        """What replay publishes: the input topics that a stage takes (not old estimates)."""
        produced = {t for s in self.stages for t in s.output_topics}
        taken = {t for s in self.stages for t in s.input_topics}
        return sorted(t for t in self.bag_topics if t in taken and t not in produced)

    def copied_topics(self) -> list[str]:
        """What record copies from the input bag itself: every recorded input topic.

        ``spin-att process`` copies them bag to bag, and the output holds the input's own bytes at
        its own log times either way (replay publishes the recorded bytes unchanged, record writes
        what it takes unchanged). Through DDS, the input topics no stage takes would be published,
        announced, taken and matched for nobody (on the 60 s flight /truth/tracks,
        /truth/diff_phase, /truth/angular_velocity and /truth/line_bias: 8158 of the 17406
        messages), and the ones a stage takes would cost record a take each and replay a reader
        more (/mag/field, /truth/attitude, the ephemerides, receiver states and crossings: 9128
        messages, and without ``drop_raw`` the 31 MB of bursts). Every topic a node takes still
        goes through DDS; record takes the stage outputs.
        """
        produced = {o for s in self.stages for o in s.output_topics}
        return sorted(t for t in self.recorded_topics() if t in self.bag_topics and t not in produced)

    def record_takes(self) -> list[str]:
        """What record takes from DDS: the recorded topics it does not copy (the stage outputs)."""
        copied = set(self.copied_topics())
        return [t for t in self.recorded_topics() if t not in copied]

    def expected_subscribers(self) -> dict[str, int]:
        """topic -> subscriptions the graph must show before replay starts (stages + record).

        record subscribes up front to the contract topics and the stage outputs; it finds any
        other input topic by discovery once replay offers it (replay waits for that itself).
        """
        produced = {t for s in self.stages for t in s.output_topics}
        recorded = {t for t in self.record_takes() if t in TOPIC_TYPES or t in produced}
        topics = recorded | {t for s in self.stages for t in s.input_topics}
        return {t: sum(t in s.input_topics for s in self.stages) + (t in recorded) for t in sorted(topics)}

    def replay_waits_for(self) -> list[str]:
        """replay's ``wait_for_subscribers``: ``topic=N`` with N = the stages taking it (record
        copies the input topics: :meth:`copied_topics`).

        Also ``/replay/log_times``, which every stage fed by replay subscribes to.
        """
        replayed = self.replayed_topics()
        waits = [f"{t}={sum(t in s.input_topics for s in self.stages)}" for t in replayed]
        fed = sum(any(t in s.input_topics for t in replayed) for s in self.stages)
        return [*waits, f"{log_times_topic(SOURCE)}={fed}"]

    def followed_topics(self) -> dict[str, list[str]]:
        """Stage -> the outputs ``spin-att graph``'s monitor follows for the progress bar: its
        first batch topic; in a run without batch topics, the first stage's first output.

        The bar is the least flight time that the stages under way reached, so where a batch
        stage runs, the first stage's stream (``/gnss/tracks``: 3840 messages on the 60 s flight,
        every one a delivery to this process and a reader more for the tracker) would move it
        only before the first batch, 6 s of flight.
        """
        batches = {s.name: sorted(t for t in s.output_topics if t.endswith("/batch"))[:1] for s in self.stages}
        if not any(batches.values()) and self.stages:
            return {self.stages[0].name: sorted(self.stages[0].output_topics)[:1]}
        return {name: topics for name, topics in batches.items() if topics}

    def monitored_topics(self) -> list[str]:
        """The stage outputs ``spin-att graph``'s monitor subscribes to: :meth:`followed_topics`
        and :attr:`counted_topics`."""
        followed = [t for topics in self.followed_topics().values() for t in topics]
        return sorted({*followed, *self.counted_topics})

    def generated_params(self, monitor: bool = False) -> dict[str, Any]:
        """The per-run parameter file (replay, record and the stages' upstream and subscriber
        waits), loaded after the user's file. ``monitor``: ``spin-att graph``'s monitor node
        subscribes to :meth:`monitored_topics` too, and a stage's first message on such a topic
        waits for it as well (a count of matched subscriptions that the monitor's alone could
        reach would let the first messages go out before record matched: seen on the 60 s flight;
        and the monitor's counts of converged solutions miss none)."""
        expected = self.expected_subscribers()
        for topic in self.monitored_topics() if monitor else ():
            expected[topic] = expected.get(topic, 0) + 1
        return {
            SOURCE: {"ros__parameters": {
                "bag": str(self.in_bag), "topics": self.replayed_topics(),
                "wait_for_subscribers": self.replay_waits_for(),
                "wait_for_graph": [f"{t}={n}" for t, n in expected.items()],
                "allow_partial": self.allow_partial,
                "publish_clock": False,
            }},
            SINK: {"ros__parameters": {
                "output": str(self.out_bag),
                "topics": self.record_takes(),
                "log_times_from": "",  # it takes no replayed topic: the stage outputs are logged at their stamps
                "expect_end_from": self.node_upstream()[SINK],
                "copy_from": str(self.in_bag), "copy_topics": self.copied_topics(),
            }},
            **{s.name: {"ros__parameters": {"upstream": self.upstream(s), "wait_for_subscribers": [
                f"{t}={expected[t]}" for t in sorted(s.output_topics) if t in expected]}} for s in self.stages},
        }

    def node_upstream(self) -> dict[str, list[str]]:
        """Node -> the nodes whose end markers end its input: each stage's :meth:`upstream`, and for
        record replay and every stage."""
        return {**{s.name: self.upstream(s) for s in self.stages}, SINK: [SOURCE, *self.node_names]}

    def upstream(self, stage: Stage) -> list[str]:
        """The nodes of this run that publish an input topic of ``stage`` (replay: the replayed ones)."""
        replayed = set(self.replayed_topics())
        sources = {SOURCE: replayed, **{s.name: set(s.output_topics) for s in self.stages if s is not stage}}
        return [name for name, topics in sources.items() if topics & set(stage.input_topics)]

    def ros_args(self, generated_file: Path) -> list[str]:
        """``--ros-args --params-file ...`` for every node of the run."""
        args = ["--ros-args"]
        if self.params_file is not None:
            args += ["--params-file", str(self.params_file)]
        return [*args, "--params-file", str(generated_file)]


def private_domain_id() -> tuple[int, IO[bytes] | None]:
    """A ROS_DOMAIN_ID for this run and the lock that keeps it private (close it after the run).

    ``$SPIN_ATT_DOMAIN_ID`` if set (no lock), else :func:`spin_att_nodes.rosenv.reserve_domain_id`.
    """
    override = os.environ.get("SPIN_ATT_DOMAIN_ID")
    if override:
        return int(override), None
    return reserve_domain_id()


class _Monitor:
    """A node that follows the run for the progress bar.

    Progress = the least flight time reached by the stages under way: the latest stamp on each
    stage's ``*/batch`` topic (:meth:`GraphPlan.followed_topics`; in a run without one, on the
    first stage's main output), the bag end once a stage's end marker is out. A stage without a
    batch topic counts by its end marker only: following every stream (``/gnss/tracks``,
    ``/tf``, ``/gnss/diff_phase``, the smoothed attitude: 12 900 of the 17 400 messages on the
    60 s flight) cost this process their takes and each of those stages a reader more, for a bar
    that the batches already hold back.
    A stage counts from its first output on, so one that publishes only at the end does not
    hold the bar at the start for the whole run;
    the bar never goes back (a batch stage's first output, stamped at its window middle, comes
    after the tracker is well past it).
    The outputs come raw, their stamps read from the CDR bytes (no message object per message).

    It also counts the converged solutions on the plan's :attr:`GraphPlan.counted_topics` (the
    few attitude batches and solutions, deserialized): the same messages as record's, so the
    report need not read the output bag back for them (0.19 s on the 60 s flight, spent after
    the graph is over).
    """

    def __init__(self, node: Node, plan: GraphPlan, progress: Callable[[int, int, int], Any] | None) -> None:
        self.node = node
        self.plan = plan
        self.ended: set[str] = set()
        self.converged: dict[str, int] = {}
        self.batch_causes = CauseLog(lambda line: None)
        self._progress = progress
        self._reached: dict[str, int] = {}
        self._shown_ns = plan.start_ns
        for name in [SOURCE, *plan.node_names]:
            node.create_subscription(ros_type(END_TYPE), end_topic(name), self._on_end, qos_for(end_topic(name)))
        follower = {t: name for name, topics in plan.followed_topics().items() for t in topics}
        types = {t: typename for stage in plan.stages for t, typename in stage.output_topics.items()}
        for topic in plan.monitored_topics():
            node.create_subscription(ros_type(types[topic]), topic,
                                     self._on_output(follower.get(topic), topic, types[topic]), qos_for(topic), raw=True)

    def _on_output(self, name: str | None, topic: str, typename: str) -> Callable[[bytes], None]:
        counted = topic in self.plan.counted_topics

        def on_raw(data: bytes) -> None:
            if counted:
                count_batch(topic, deserialize(data, typename), self.converged, self.batch_causes)
            if name is None:
                return
            stamp_ns = cdr_stamp_ns(data, typename)
            if stamp_ns is None:
                return
            self._reached[name] = max(self._reached.get(name, stamp_ns), stamp_ns)
            self._report()

        return on_raw

    def _on_end(self, msg: Any) -> None:
        self.ended.add(str(msg.node))
        if str(msg.node) in self.plan.node_names:
            self._reached[str(msg.node)] = self.plan.end_ns
        self._report()

    def _report(self) -> None:
        if self._progress is not None:
            self._shown_ns = max(self._shown_ns, min(self._reached.values(), default=self.plan.start_ns))
            self._progress(self._shown_ns, self.plan.start_ns, self.plan.end_ns)


def _write_generated(plan: GraphPlan, directory: Path) -> Path:
    path = directory / "graph_params.yaml"
    path.write_text(yaml.safe_dump(plan.generated_params(monitor=True), sort_keys=False))
    return path


# ---------------------------------------------------------------------------------------------
# in one process


def run_in_process(
    plan: GraphPlan, domain_id: int, progress: Callable[[int, int, int], Any] | None = None,
    stop_requested: Callable[[], bool] = lambda: False,
) -> dict[str, int]:
    """Run the graph in this process on one executor; returns record's counts.

    ``stop_requested`` is polled between callbacks; true stops the run as Ctrl-C does (raises
    KeyboardInterrupt outside any callback, so record's writes are never cut in the middle).

    Raises:
        GraphError: a node failed to start or the subscribers did not show up in time.
    """
    os.environ.update(graph_dds_env(os.environ))  # read when the first participant is created
    with tempfile.TemporaryDirectory(prefix="spin_att_graph_") as tmp:
        generated = _write_generated(plan, Path(tmp))
        with InProcessGraph(domain_id=domain_id, args=plan.ros_args(generated)) as graph:
            ctx = graph.context
            record = graph.add(RecordNode(context=ctx))
            for spec in plan.specs:
                stage_cls, config_cls = spec.load()
                graph.add(StageNode(stage_cls, config_cls, spec.name, context=ctx))
            _Monitor(graph.add(rclpy.create_node("graph_monitor", context=ctx)), plan, progress)
            replay = graph.add(ReplayNode(context=ctx))  # waits for the whole graph itself (wait_for_graph)
            graph.spin_until(lambda: stop_requested() or record.done.is_set() or bool(replay.failed),
                             float("inf"))  # a failed replay sends no end marker: record would wait forever
            if stop_requested():
                raise KeyboardInterrupt
            failed = {n.get_name(): str(getattr(n, "failed", "")) for n in graph.nodes if getattr(n, "failed", "")}
            if failed:  # replay gave up on its subscribers, or announced messages never came (the bag is short)
                raise GraphError("; ".join(f"{name}: {why}" for name, why in failed.items()))
            return record.counts


# ---------------------------------------------------------------------------------------------
# one OS process per node


NODE_INTERFACES: tuple[type[Any], ...] = (
    ParameterEvent, DescribeParameters, GetParameters, GetParameterTypes, ListParameters, SetParameters,
    SetParametersAtomically, GetTypeDescription)
"""The interfaces of every rclpy node's own topics and services (``/parameter_events``, the
parameter services, ``~/get_type_description``), whose type support each node would load again."""


def preload_nodes(plan: GraphPlan, names: Sequence[str]) -> None:
    """Import once, before forking the nodes ``names``, what their processes would each import
    again: each one's module, the stages' shared imports (``registry.preload_shared``, for stage
    nodes), the typestore that every node deserializes with (0.1-0.2 CPU s each to build), the
    message classes of the graph's topics with their C type support, and that of every node's own
    interfaces (:data:`NODE_INTERFACES`): a process's first publisher, subscription or service of a
    package loads its type-support libraries (and rosidl's Python generator, with its parser),
    10-35 ms per package, ~0.1 s per node; and fill ``inspect``'s module-file map, which each
    node's first log line would fill again."""
    typestore()
    for name in names:
        node_main(name)
    if set(names) & set(plan.node_names):
        preload_shared()
    control = {END_TYPE, LOG_TIMES_TYPE, "std_msgs/msg/String", "rosgraph_msgs/msg/Clock"}
    for typename in sorted({*plan.bag_topics.values(), *TOPIC_TYPES.values(), *control}):
        with contextlib.suppress(KeyError, ValueError, ImportError):  # a bag type no node handles
            check_for_type_support(ros_type(typename))
    for interface in NODE_INTERFACES:
        check_for_type_support(interface)
    # rclpy's logger reads its caller's source line (inspect.getframeinfo): a process's first log
    # call from a file not yet mapped maps every loaded module to its file (a realpath each),
    # 56-64 CPU ms with what is loaded here; mapped here before the first fork (47 ms), with the
    # node modules that log (imported with this module), a forked node's first call costs 1.4-1.6 ms
    inspect.getmodule(inspect.currentframe())


def node_main(name: str) -> Callable[[], int]:
    """The ``main`` of node ``name``: ``spin_att_nodes.nodes.<name>:main``, what its executable
    (``ros2 run spin_att_nodes <name>``, setup.py's console script) runs."""
    main: Callable[[], int] = importlib.import_module(f"spin_att_nodes.nodes.{name}").main
    return main


def exit_reason(returncode: int) -> str:
    """``exited with status N``, or for a negative ``subprocess`` return code ``was killed by
    SIGSEGV (Segmentation fault)``: what a user reads when a node process fails."""
    if returncode >= 0:
        return f"exited with status {returncode}"
    try:
        sig = signal.Signals(-returncode)
    except ValueError:
        return f"was killed by signal {-returncode}"
    return f"was killed by {sig.name} ({signal.strsignal(sig) or sig.name})"


class NodeProcess:
    """One node's OS process, forked from ``spin-att graph`` (:func:`fork_node`): a child of
    this process, so its exit status and CPU time come from ``wait4``."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None
        """Exit status once it exited (negative: killed by that signal), as ``subprocess`` gives it."""
        self.cpu_s: float | None = None
        """User + system CPU seconds of the whole process, once it exited."""
        self.exited_at: float | None = None
        """``time.monotonic()`` when :meth:`poll` first found it exited."""

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status, usage = os.wait4(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
                self.cpu_s = usage.ru_utime + usage.ru_stime
                self.exited_at = time.monotonic()
        return self.returncode

    def cpu_so_far_s(self) -> float | None:
        """User + system CPU seconds while it runs (``/proc/<pid>/stat``; None where unreadable)."""
        fields = proc_stat(self.pid)
        if fields is None:
            return None
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def wait(self, timeout_s: float) -> int | None:
        deadline = time.monotonic() + timeout_s
        while self.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)


def fork_node(name: str, args: list[str], env: dict[str, str], log: Path, nice: int = 0,
              main: Callable[[], int] | None = None) -> NodeProcess:
    """Start node ``name`` as its own OS process: a fork of this one, which has imported rclpy,
    numpy and the stage modules already, running the node's ``main`` as its executable would
    (``main``: another body for it, e.g. ``graph_floor``'s stand-ins).

    The child is what ``subprocess.Popen([executable, *args], env=env, stdout=log,
    stderr=STDOUT, process_group=0)`` would start under ``nice -n <nice>``, without the interpreter
    start and the imports: its own process group in this session (:data:`BACKGROUND_NICE`), ``nice``
    added to its niceness, ``env`` as its environment, stdin from /dev/null, stdout and stderr
    into ``log``, Python's default signal handlers, ``sys.argv`` = ``[name, *args]``; its exit
    status is ``main``'s (1 and the traceback in the log for an exception). It leaves with
    ``os._exit`` once ``main`` has shut rclpy down and its output is flushed: the interpreter's
    own teardown (every module, in every node) is skipped. No rclpy context or DDS participant
    may exist in this process yet: each child creates its own.
    """
    main = main or node_main(name)
    sys.stdout.flush()
    sys.stderr.flush()
    log_fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    pid = os.fork()
    if pid:
        os.close(log_fd)
        return NodeProcess(pid)
    status = 1
    try:
        os.setpgid(0, 0)
        if nice:
            os.nice(nice)
        null_fd = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null_fd, 0)
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        os.close(null_fd)
        os.close(log_fd)
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115 (fresh objects: no lock of the parent's)
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.environ.clear()
        os.environ.update(env)
        sys.argv = [name, *args]
        status = main()
    except KeyboardInterrupt:  # Ctrl-C before rclpy took over SIGINT (as run_node: an interrupt is status 0)
        status = 0
    except BaseException:  # the traceback goes to the node's log, as from a process that died of it
        traceback.print_exc()
    finally:
        with contextlib.suppress(BaseException):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(status)


class _Processes:
    """The node processes of a run, with their logs."""

    def __init__(self, log_dir: Path, env: dict[str, str]) -> None:
        self.log_dir = log_dir
        self.env = env
        self.procs: dict[str, NodeProcess] = {}
        self._idle_since: dict[str, tuple[float, float]] = {}  # node -> (monotonic time, CPU s) of its watch's start

    def start(self, name: str, args: list[str], nice: int = 0) -> None:
        self.procs[name] = fork_node(name, args, self.env, self.log_dir / f"{name}.log", nice)

    def failed(self) -> dict[str, int]:
        """Nodes that exited with a non-zero status."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() not in (None, 0) and p.returncode is not None}

    def running(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is None]

    def stalled(self, upstream: dict[str, list[str]], now: float) -> tuple[str, list[str], float] | None:
        """A running node whose ``upstream`` nodes all exited with status 0 and which has been idle
        (under :data:`STALL_CPU_FRACTION` of a core) for :data:`STALL_TIMEOUT_S` since the later of
        their exit and the last time it worked: (node, its upstream, seconds since they ended), else None.

        Its input can no longer come: every upstream node waits, before it exits, until its
        messages were acknowledged, so a node still waiting then lost them (or their end markers)
        in the middleware. Called every :data:`FAILURE_POLL_S`; each node's watch restarts when
        it used more CPU than an idle node would.
        """
        for name, proc in self.procs.items():
            ups = [self.procs[u] for u in upstream.get(name, ()) if u in self.procs]
            if not ups or proc.poll() is not None or any(u.poll() != 0 for u in ups):
                continue
            ended = max(u.exited_at or now for u in ups)
            cpu = proc.cpu_so_far_s()
            if cpu is None:
                continue
            since, cpu0 = self._idle_since.setdefault(name, (ended, cpu))
            if cpu - cpu0 > STALL_CPU_FRACTION * max(now - since, FAILURE_POLL_S):
                self._idle_since[name] = (now, cpu)  # it works: watch from now
            elif now - since >= STALL_TIMEOUT_S:
                return name, upstream[name], now - ended
        return None

    def cpu_s(self) -> dict[str, float]:
        """CPU seconds of each node process that exited."""
        return {n: p.cpu_s for n, p in self.procs.items() if p.cpu_s is not None}

    def log_tail(self, name: str, lines: int = 8) -> str:
        text = (self.log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()
        return "\n".join(f"  [{name}] {line}" for line in text[-lines:])

    def stop(self) -> None:
        """SIGINT every running node (record finalizes its bag), then SIGTERM, then SIGKILL what is left."""
        for sig, grace_s in ((signal.SIGINT, STOP_TIMEOUT_S), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            running = [p for p in self.procs.values() if p.poll() is None]
            for proc in running:
                proc.send_signal(sig)
            deadline = time.monotonic() + grace_s
            for proc in running:
                proc.wait(max(deadline - time.monotonic(), 0.1))


class GraphOutcome(NamedTuple):
    """What :func:`run_processes` found."""

    stage_cpu_s: dict[str, float]
    """Each node's CPU seconds."""
    converged: dict[str, int]
    """Converged solutions per :attr:`GraphPlan.counted_topics` topic (the monitor's count)."""
    batch_causes: list[str]
    """The solutions that did not converge, by cause (``CauseLog.summary``)."""


def run_processes(
    plan: GraphPlan, domain_id: int, log_dir: Path, progress: Callable[[int, int, int], Any] | None = None
) -> GraphOutcome:
    """Run every node as its own OS process until record exits; returns each node's CPU seconds
    and the monitor's counts of converged solutions.

    Every node process is forked from this one (:func:`fork_node`) before this process creates
    its own rclpy context (record and replay, then the stages, each group after its preload):
    replay waits until it sees every subscriber in the graph
    (its ``wait_for_graph``, :meth:`GraphPlan.generated_params`; it exits with an error when
    they do not come within its ``wait_timeout_s``). Node logs go to ``log_dir/<node>.log``. On
    Ctrl-C or a failing node the others get SIGINT (record finalizes the bag) and the exception
    propagates.

    Once the nodes are forked, this process lowers its own priority by :data:`BACKGROUND_NICE`
    for good (when its monitor took every track message, at the tracker's priority it took the
    tracker's core from it: the tracker's thread waited 0.38-0.80 s in the run queue against
    0.23-0.39 s, 4 interleaved runs on the 60 s flight; it still takes the batches).

    Raises:
        GraphError: a node exited with an error (its log tail is in the message; replay's when
            the subscribers did not show up in time).
    """
    env = graph_dds_env(ros_env())
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env[PARENT_ENV] = str(os.getpid())  # the nodes die with this process (nodes/orphan.py)
    env.setdefault("CI", "true")  # the nodes' own output stays plain lines in the logs
    log_dir.mkdir(parents=True, exist_ok=True)
    generated = _write_generated(plan, log_dir)
    args = plan.ros_args(generated)
    critical = {s.name for s in plan.specs if s.critical_path}
    upstream = plan.node_upstream()
    procs = _Processes(log_dir, env)
    try:
        # record and replay first (no stage module, no numba): their start-up and discovery run
        # while this process loads the stages' imports for the others (replay started 0.7 s
        # earlier, 2.0-2.2 s into the run against 2.8-3.0 s, 4 interleaved rounds)
        for group in ((SINK, SOURCE), tuple(plan.node_names)):
            preload_nodes(plan, group)
            gc.freeze()  # what is loaded now stays shared: no collection in a node touches (and copies) it
            for name in group:  # replay waits for the others itself (wait_for_graph)
                procs.start(name, args, 0 if name in critical else BACKGROUND_NICE)
    except BaseException:
        procs.stop()
        raise
    os.nice(BACKGROUND_NICE)  # the monitor gives way to the tracker too (the docstring)
    os.environ.update(graph_dds_env(os.environ))  # the monitor's participant is the graph's too (its profile)
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=domain_id)
    node = rclpy.create_node("graph_monitor", context=ctx)
    executor = new_executor(ctx)
    executor.add_node(node)
    _monitor = _Monitor(node, plan, progress)  # its subscriptions drive the progress bar

    def spin_until(predicate: Callable[[], bool], timeout_s: float) -> bool:
        now = time.monotonic()
        deadline, next_check = now + timeout_s, now
        while not predicate():
            now = time.monotonic()
            if now >= next_check:  # every 0.1 s, not per message (a waitpid per node each time)
                next_check = now + FAILURE_POLL_S
                bad = procs.failed()
                if bad:
                    name = next(iter(bad))
                    raise GraphError(f"node {name} {exit_reason(bad[name])}:\n{procs.log_tail(name)}")
                stall = procs.stalled(upstream, now)
                if stall is not None:
                    name, ups, ago_s = stall
                    raise GraphError(f"node {name} stalled: {', '.join(ups)} ended {ago_s:.0f} s ago and it has been "
                                     f"idle since, waiting for input that can no longer come (lost in the middleware; "
                                     f"what record received is kept):\n{procs.log_tail(name)}")
            if now > deadline:
                return False
            spin_for(executor, SPIN_SLICE_S)
        return True

    try:
        spin_until(lambda: procs.procs[SINK].poll() is not None, float("inf"))
        status = procs.procs[SINK].returncode
        if status:  # ended (the wait above), with an error
            raise GraphError(f"node {SINK} {exit_reason(status)}:\n{procs.log_tail(SINK)}")
        spin_until(lambda: not procs.running(), STOP_TIMEOUT_S)
    finally:
        procs.stop()
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        rclpy.shutdown(context=ctx)
    return GraphOutcome(procs.cpu_s(), dict(_monitor.converged), _monitor.batch_causes.summary())
