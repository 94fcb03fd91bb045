"""``StageNode``: one :class:`spin_att_nodes.pipeline.stage.Stage` as an rclpy node, and
:func:`run_node`, the entry point of every spin_att node. The glue they share lives beside it:
``topics`` (topic contract, message classes), ``qos``, ``params`` (parameters from a frozen config
dataclass), ``end_of_stream`` and ``log_time_matching``.

A node module written on top of it is a few lines::

    from spin_att_nodes.nodes.base import run_stage_node
    from spin_att_nodes.pipeline.tracker import TrackerConfig, TrackerStage

    def main(args: list[str] | None = None) -> int:
        return run_stage_node(TrackerStage, TrackerConfig, "tracker", args)

``run_stage_node(stage_cls, config_cls, node_name, args=None) -> int`` initialises rclpy with
``args`` (default ``sys.argv``, so ``--ros-args -p name:=value`` and ``--params-file`` work),
builds a :class:`StageNode`, spins it until its end of stream (or Ctrl-C) and returns the exit
status (0 done, 2 bad parameters). ``stage_cls(config)`` must build the stage; a stage's optional
``start()`` (its warm-up, e.g. loading compiled kernels on a thread) is called right after, so
that it overlaps the node's DDS discovery and the wait for its first input.

Parameters of a StageNode:

* one per field of ``config_cls`` (same name, same default; the field's
  ``metadata["description"]`` is the parameter description). Values are converted to the field's
  annotated type (``bool``, ``int``, ``float``, ``str``, ``tuple[float, ...]`` ..., optionally
  ``| None``); the config's own validation (``__post_init__`` raising ``ValueError``) is reported
  as one log line and the node refuses to start
  (:class:`spin_att_nodes.nodes.params.NodeConfigError`);
* ``upstream`` (string array): the nodes whose ``/<node>/end`` markers end this node's input;
  default: the producers of its input topics (:data:`spin_att_nodes.nodes.topics.PRODUCERS`);
* ``exit_on_end`` (bool, default true): stop spinning once the own end marker is out;
* ``end_timeout_s`` (float, default 10): after every upstream marker arrived, give up waiting for
  announced messages that do not arrive when nothing came in for this long (logged as an error);
* ``wait_for_subscribers`` (string array, ``'/topic=N'`` entries, default none): before its first
  message on such an output topic, wait until N subscriptions matched (a volatile topic's
  messages reach only the readers matched by then; ``spin-att graph`` and the launch file list
  every output with its consumers), ``wait_timeout_s`` (float, default 30) at most, then one
  error line.

Topics of a StageNode: the stage's ``input_topics`` (raw CDR subscriptions, reliable, keep-all;
``/gps/ephemeris`` and end markers transient-local), the stage's outputs (raw CDR publishers,
created for ``output_topics`` up front and lazily for any other topic an ``Output`` names), and
``/<node_name>/end`` (``spin_att_msgs/EndOfStream``, transient-local) with the number of messages
published per output topic.

End of stream: once every upstream marker arrived and as many messages arrived on each input
topic as the markers announce, the node calls ``stage.finish()``, publishes what it returns, then
its own end marker. A message the stage cannot handle (any exception) is dropped: one warning line per distinct cause,
and at the end a summary of the causes with their counts (``pipeline/causes.py``).
The ``log_time_ns`` handed to the stage is the message's bag log time as ``spin-att process``
sees it: for topics from ``replay`` (when it is upstream) the time replay announces on
``/replay/log_times`` (:class:`spin_att_nodes.nodes.log_time_matching.LogTimeMatcher`),
otherwise the message's ``header.stamp`` (the latest one seen for header-less types).
"""
from __future__ import annotations

import abc
import faulthandler
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future

from spin_att_nodes.io.typestore import deserialize, serialize
from spin_att_nodes.nodes.end_of_stream import EndWatch, publish_end
from spin_att_nodes.nodes.log_time_matching import LogTimeSource, OrderedLogTimeMatcher, Ready, raw_callback
from spin_att_nodes.nodes.orphan import die_with_parent
from spin_att_nodes.nodes.params import (
    NodeConfigError,
    coerce_parameter,
    declare_config,
    reject_parameter_changes,
    topic_counts,
)
from spin_att_nodes.nodes.profiling import profiled
from spin_att_nodes.nodes.qos import qos_for, wait_all_acked
from spin_att_nodes.nodes.topics import END_TYPE, PRODUCERS, end_topic, ros_type, stamp_or
from spin_att_nodes.pipeline.causes import CAUSE_PREFIX, CauseLog
from spin_att_nodes.pipeline.stage import Output, Stage


class GraphNode(Node, abc.ABC):
    """An rclpy node of the spin_att graph, as :func:`run_node` runs it."""

    done: threading.Event
    """Set once the node's work is over (its own end marker is out)."""
    exit_on_end: bool
    """Stop spinning once ``done`` is set (else spin until Ctrl-C)."""

    @abc.abstractmethod
    def all_publishers(self) -> list[Any]:
        """Every publisher this node owns (for :func:`wait_all_acked`)."""


class StageNode(GraphNode):
    """An rclpy node running one :class:`Stage` on raw CDR messages (see the module docstring)."""

    def __init__(
        self,
        stage_cls: Callable[[Any], Stage],
        config_cls: type,
        node_name: str,
        **node_kwargs: Any,
    ) -> None:
        super().__init__(node_name, **node_kwargs)
        self.done = threading.Event()
        """Set once the own end marker is published."""
        self.failed = ""
        """Why the run failed here (input messages announced and missing; :func:`run_node`: status 1)."""
        self.config = declare_config(self, config_cls)
        self.stage: Stage = stage_cls(self.config)
        start = getattr(self.stage, "start", None)
        if start is not None:  # a stage's optional warm-up (e.g. its compiled kernels, on a thread): now,
            start()  # while DDS discovery and the wait for replay go on, not with the first message
        self.causes = CauseLog(self.get_logger().warning)
        default_upstream = sorted({PRODUCERS[t] for t in self.stage.input_topics if t in PRODUCERS})
        upstream = self._string_list("upstream", default_upstream, "nodes whose /<node>/end ends the input")
        self.exit_on_end = bool(
            self.declare_parameter(
                "exit_on_end", True, ParameterDescriptor(description="stop once the own end marker is out")
            ).value
        )
        end_timeout_s = float(
            self.declare_parameter(
                "end_timeout_s",
                10.0,
                ParameterDescriptor(description="after all end markers: wait this long (s) for missing messages"),
            ).value
        )
        waits = self._string_list("wait_for_subscribers", [], "'/topic=N': before the first message on an output "
                                  "topic, wait until N subscriptions matched")
        self._unmatched = topic_counts(node_name, "wait_for_subscribers", waits)
        self._wait_timeout_s = float(self.declare_parameter(
            "wait_timeout_s", 30.0, ParameterDescriptor(description="give up waiting for subscribers, s")).value)
        reject_parameter_changes(self)
        self._stage_pubs: dict[str, Any] = {}
        self.published: dict[str, int] = {}
        for topic, typename in self.stage.output_topics.items():
            self._publisher(topic, typename)
        self._end_pub = self.create_publisher(ros_type(END_TYPE), end_topic(node_name), qos_for(end_topic(node_name)))
        self._last_stamp_ns = 0
        self._end = EndWatch(self, upstream, self.stage.input_topics, end_timeout_s, self._finish)
        self._log_times = (
            LogTimeSource(self, "replay", self._handle, OrderedLogTimeMatcher(self.stage.input_topics))
            if "replay" in upstream
            else None
        )
        self._subs = [
            self.create_subscription(
                ros_type(typename), topic, raw_callback(topic, typename, self._log_times, self._handle),
                qos_for(topic), raw=True,
            )
            for topic, typename in self.stage.input_topics.items()
        ]

    def _string_list(self, name: str, default: Sequence[str], description: str) -> list[str]:
        value: Any = self.declare_parameter(
            name, list(default), ParameterDescriptor(description=description, dynamic_typing=True)
        ).value
        try:
            return list(coerce_parameter(name, tuple[str, ...], value))
        except ValueError as exc:
            raise NodeConfigError(f"node {self.get_name()!r}: {exc}") from None

    def _publisher(self, topic: str, typename: str) -> Any:
        pub = self._stage_pubs.get(topic)
        if pub is None:
            pub = self.create_publisher(ros_type(typename), topic, qos_for(topic))
            self._stage_pubs[topic] = pub
            self.published.setdefault(topic, 0)
        return pub

    def _handle(self, ready: Ready) -> None:
        for topic, (typename, data), log_time_ns in ready:
            try:
                msg = deserialize(data, typename)
                self._last_stamp_ns = stamp_or(msg, self._last_stamp_ns)
                t_ns = self._last_stamp_ns if log_time_ns is None else log_time_ns
                self.publish(self.stage.on_message(topic, msg, t_ns))
            except Exception as exc:  # a bad message costs one cause (one log line), not the node
                self.causes.warn(f"{topic}: message dropped: {type(exc).__name__}: {exc}")
            finally:
                self.causes.drain(self.stage)
            self._end.count(topic)

    def publish(self, outputs: Iterable[Output]) -> None:
        """Serialize and publish stage outputs (raw CDR); the first message on a topic of
        ``wait_for_subscribers`` waits until its subscriptions matched (:meth:`_await_matched`)."""
        for out in outputs:
            pub = self._publisher(out.topic, out.typename)
            if out.topic in self._unmatched:
                self._await_matched(out.topic, pub, self._unmatched.pop(out.topic))
            pub.publish(serialize(out.msg, out.typename))
            self.published[out.topic] += 1

    def _await_matched(self, topic: str, pub: Any, need: int) -> None:
        """Wait until ``need`` subscriptions matched ``pub``: a volatile topic's message reaches only
        the readers matched when it is sent. That a subscriber is in the ROS graph (what replay
        waits for) does not mean this node's writer has matched it yet; on the 60 s flight a
        ``/tf`` message from frames was lost that way in some runs. Past ``wait_timeout_s``: one
        error line, and the message goes to the readers there are (record then reports it missing)."""
        deadline = time.monotonic() + self._wait_timeout_s
        while (have := pub.get_subscription_count()) < need:
            if time.monotonic() >= deadline:
                self.get_logger().error(f"{topic}: {have} of {need} subscribers matched after {self._wait_timeout_s} s; "
                                        "publishing to those")
                return
            time.sleep(0.002)

    def _finish(self) -> None:
        if self._log_times is not None:
            self._handle(self._log_times.drain())
        try:
            self.publish(self.stage.finish())
        except Exception as exc:
            self.causes.warn(f"finish failed: {type(exc).__name__}: {exc}")
        finally:
            self.causes.drain(self.stage)
        for line in self.causes.summary():
            self.get_logger().warning(f"{CAUSE_PREFIX}{line}")
        publish_end(self, self._end_pub, self.published, self._last_stamp_ns)
        if self._end.missing:  # the stage finished on less than it was sent: never a silent success
            self.failed = f"input messages missing: {self._end.missing}"
        self.done.set()

    def all_publishers(self) -> list[Any]:
        """Every publisher this node owns (for :func:`wait_all_acked`)."""
        return [*self._stage_pubs.values(), self._end_pub]


def new_executor(context: Any) -> Executor:
    """The executor of every spin_att process: rclpy's ``EventsExecutor`` (one thread; the
    middleware queues each event, so nothing rebuilds a wait set per message). On the default
    60 s bag, ``spin-att graph`` (one process per node) took 29.5 s with it against 110.9 s with
    ``SingleThreadedExecutor``, with the same output bag; ``--in-process`` on ``bags/mica_small``
    took 8.9 s against 61 s with ``MultiThreadedExecutor``."""
    return EventsExecutor(context=context)


SPIN_SLICE_S = 0.02
"""How long :func:`spin_for` lets the executor run before the caller checks its condition again."""


def spin_for(executor: Executor, timeout_s: float) -> None:
    """Handle every event that comes within ``timeout_s`` (less once rclpy shuts down).

    The EventsExecutor's own loop (in C++, until a future that nobody completes times out)
    calls the callbacks; ``spin_once`` returns to Python after each one, and its round trip
    (two ``Context.ok`` checks and the loop's own) cost about as much as a raw-CDR take.
    """
    executor.spin_until_future_complete(Future(), timeout_sec=timeout_s)


def spin_until_done(node: Node, done: threading.Event) -> None:
    """Spin ``node`` on its own executor until ``done`` is set or rclpy shuts down."""
    executor = new_executor(node.context)
    executor.add_node(node)
    try:
        while node.context.ok() and not done.is_set():
            spin_for(executor, SPIN_SLICE_S)
    finally:
        executor.remove_node(node)


def run_node(make_node: Callable[[], GraphNode], args: list[str] | None = None) -> int:
    """Entry-point helper: init rclpy with ``args``, build, spin, shut down; returns the status.

    The node may expose ``close()`` (always called, also on Ctrl-C and exceptions). Exit status: 0 done
    or interrupted, 1 when the node reports ``failed`` (a non-empty reason), 2 bad parameters (one
    log line); other exceptions propagate. At the end the node logs the CPU seconds of its
    process, those of its start-up (imports, rclpy, construction) and those of threads other than
    the spinning one (the middleware's, replay's and record's workers) apart (where a graph's time goes).
    A crash of the process itself (a segmentation fault in an extension) writes the Python stack
    of every thread to standard error, the node's log under ``spin-att graph`` (``faulthandler``).
    """
    faulthandler.enable()
    die_with_parent()
    with profiled(_node_name(args)):
        return _run_node(make_node, args)


def _node_name(args: list[str] | None) -> str:
    """The executable's name (the node's default name): what a profile file is called."""
    argv = sys.argv if args is None else args
    return Path(argv[0]).name if argv else "node"


def _run_node(make_node: Callable[[], GraphNode], args: list[str] | None) -> int:
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    status = 0
    try:
        node = make_node()
        startup_cpu_s = time.process_time()
        forever = threading.Event()
        spin_until_done(node, node.done if node.exit_on_end else forever)
        if node.context.ok():
            wait_all_acked(node, node.all_publishers())
        node.get_logger().info(f"cpu: {time.process_time():.2f} s, of which start-up {startup_cpu_s:.2f} s, "
                               f"other threads (DDS, workers) {time.process_time() - time.thread_time():.2f} s; "
                               f"nice {os.nice(0)}")
        status = 1 if getattr(node, "failed", "") else 0
    except NodeConfigError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr)
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 0
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


def run_stage_node(
    stage_cls: Callable[[Any], Stage], config_cls: type, node_name: str, args: list[str] | None = None
) -> int:
    """Run ``stage_cls`` as the node ``node_name`` (the whole ``main()`` of a stage node module)."""
    return run_node(lambda: StageNode(stage_cls, config_cls, node_name), args)
