"""``StageNode``: one :class:`spin_att_nodes.pipeline.stage.Stage` as an rclpy node, plus the glue
every spin_att node shares (QoS, message classes, parameters from a frozen config dataclass, end of
stream).

A node module written on top of it is a few lines::

    from spin_att_nodes.nodes.base import run_stage_node
    from spin_att_nodes.pipeline.tracker import TrackerConfig, TrackerStage

    def main(args: list[str] | None = None) -> int:
        return run_stage_node(TrackerStage, TrackerConfig, "tracker", args)

``run_stage_node(stage_cls, config_cls, node_name, args=None) -> int`` initialises rclpy with
``args`` (default ``sys.argv``, so ``--ros-args -p name:=value`` and ``--params-file`` work),
builds a :class:`StageNode`, spins it until its end of stream (or Ctrl-C) and returns the exit
status (0 done, 2 bad parameters). ``stage_cls(config)`` must build the stage.

Parameters of a StageNode:

* one per field of ``config_cls`` (same name, same default; the field's
  ``metadata["description"]`` is the parameter description). Values are converted to the field's
  annotated type (``bool``, ``int``, ``float``, ``str``, ``tuple[float, ...]`` ..., optionally
  ``| None``); the config's own validation (``__post_init__`` raising ``ValueError``) is reported
  as one log line and the node refuses to start (:class:`NodeConfigError`);
* ``upstream`` (string array): the nodes whose ``/<node>/end`` markers end this node's input;
  default: the producers of its input topics (:data:`PRODUCERS`);
* ``exit_on_end`` (bool, default true): stop spinning once the own end marker is out;
* ``end_timeout_s`` (float, default 10): after every upstream marker arrived, give up waiting for
  announced messages that do not arrive when nothing came in for this long (logged as an error).

Topics of a StageNode: the stage's ``input_topics`` (raw CDR subscriptions, reliable, keep-all;
``/gps/ephemeris`` and end markers transient-local), the stage's outputs (raw CDR publishers,
created for ``output_topics`` up front and lazily for any other topic an ``Output`` names), and
``/<node_name>/end`` (``spin_att_msgs/EndOfStream``, transient-local) with the number of messages
published per output topic.

End of stream: once every upstream marker arrived and as many messages arrived on each input
topic as the markers announce, the node calls ``stage.finish()``, publishes what it returns, then
its own end marker. A message the stage cannot handle (any exception) costs one error log line.
The ``log_time_ns`` handed to the stage is the message's bag log time as ``spin-att process``
sees it: for topics from ``replay`` (when it is upstream) the time replay announces on
``/replay/log_times`` (:class:`LogTimeMatcher`), otherwise the message's ``header.stamp`` (the
latest one seen for header-less types).
"""
from __future__ import annotations

import abc
import dataclasses
import importlib
import sys
import threading
import types
import typing
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription_content_filter_options import ContentFilterOptions

from spin_att_nodes.io.typestore import deserialize, header, msg_type, serialize
from spin_att_nodes.pipeline.stage import Output, Stage

END_TYPE = "spin_att_msgs/msg/EndOfStream"
"""Type of the ``/<node>/end`` markers."""
LATCHED_TOPICS = frozenset({"/gps/ephemeris"})
"""Topics published transient-local (besides the end markers)."""
PRODUCERS: dict[str, str] = {
    "/rf/bursts": "replay",
    "/gps/ephemeris": "replay",
    "/nav/receiver_state": "replay",
    "/mag/field": "replay",
    "/hci/crossings": "replay",
    "/gnss/tracks": "tracker",
    "/gnss/diff_phase": "diff_phase",
    "/attitude/batch": "attitude",
    "/attitude/quaternion": "attitude",
    "/attitude/angular_velocity": "attitude",
    "/attitude/mag_hci/batch": "mag_hci",
    "/attitude/mag_hci/quaternion": "mag_hci",
    "/attitude/joint/batch": "attitude_joint",
    "/attitude/joint/quaternion": "attitude_joint",
    "/attitude/joint/angular_velocity": "attitude_joint",
}
"""Default producer node of each graph topic (the default ``upstream`` of a StageNode)."""
TOPIC_TYPES: dict[str, str] = {
    "/rf/bursts": "spin_att_msgs/msg/RfBurst",
    "/gps/ephemeris": "spin_att_msgs/msg/GpsEphemeris",
    "/nav/receiver_state": "spin_att_msgs/msg/ReceiverState",
    "/mag/field": "sensor_msgs/msg/MagneticField",
    "/hci/crossings": "spin_att_msgs/msg/HorizonCrossing",
    "/truth/attitude": "geometry_msgs/msg/QuaternionStamped",
    "/truth/angular_velocity": "geometry_msgs/msg/Vector3Stamped",
    "/truth/tracks": "spin_att_msgs/msg/SatTrack",
    "/truth/diff_phase": "spin_att_msgs/msg/DiffPhase",
    "/truth/line_bias": "std_msgs/msg/Float64",
    "/gnss/tracks": "spin_att_msgs/msg/SatTrack",
    "/gnss/diff_phase": "spin_att_msgs/msg/DiffPhase",
    "/attitude/batch": "spin_att_msgs/msg/AttitudeBatch",
    "/attitude/quaternion": "geometry_msgs/msg/QuaternionStamped",
    "/attitude/angular_velocity": "geometry_msgs/msg/Vector3Stamped",
    "/attitude/mag_hci/batch": "spin_att_msgs/msg/AttitudeBatch",
    "/attitude/mag_hci/quaternion": "geometry_msgs/msg/QuaternionStamped",
    "/attitude/joint/batch": "spin_att_msgs/msg/AttitudeBatch",
    "/attitude/joint/quaternion": "geometry_msgs/msg/QuaternionStamped",
    "/attitude/joint/angular_velocity": "geometry_msgs/msg/Vector3Stamped",
}
"""Types of the contract topics (docs/architecture.md), e.g. for ``record`` to subscribe before discovery."""
ACK_TIMEOUT_S = 30.0
"""How long a node leaving the graph waits for its reliable messages to be acknowledged."""


class NodeConfigError(ValueError):
    """A node parameter is invalid; the message names the node and the parameter."""


def end_topic(node_name: str) -> str:
    """The end-of-stream topic of ``node_name``."""
    return f"/{node_name}/end"


def log_times_topic(node_name: str) -> str:
    """Where a source node (replay) announces the bag log time of every message it publishes."""
    return f"/{node_name}/log_times"


def topics_topic(node_name: str) -> str:
    """Where a source node (replay) announces, once, the topics it publishes with log times."""
    return f"/{node_name}/topics"


CONTROL_SUFFIXES = ("/end", "/log_times", "/topics")
"""Suffixes of graph-control topics (end markers, log-time announcements): transient-local."""


def is_control(topic: str) -> bool:
    """True for graph-control topics (``/<node>/end``, ``/<node>/log_times``, ``/<node>/topics``)."""
    return topic.endswith(CONTROL_SUFFIXES)


def is_latched(topic: str) -> bool:
    """True for transient-local topics: ``/gps/ephemeris`` and the control topics but ``/<node>/log_times``.

    ``/<node>/log_times`` carries one message per replayed message: a transient-local keep-all
    writer keeps every sample, and Fast DDS refuses to publish past its resource limit (5000
    samples), so it is volatile; its subscribers exist before replay starts (they subscribe with
    the data topics that replay waits for).
    """
    return topic in LATCHED_TOPICS or (is_control(topic) and not topic.endswith("/log_times"))


def qos_for(topic: str) -> QoSProfile:
    """Reliable keep-all QoS; transient-local for :func:`is_latched` topics."""
    durability = DurabilityPolicy.TRANSIENT_LOCAL if is_latched(topic) else DurabilityPolicy.VOLATILE
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=durability
    )


def ros_type(typename: str) -> type[Any]:
    """The rclpy message class of ``typename`` (``pkg/msg/Name``; ``pkg/Name`` also accepted)."""
    parts = typename.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise ValueError(f"message type {typename!r}: expected pkg/msg/Name")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"message type {typename!r}: not available to rclpy ({exc})") from None


def stamp_or(msg: Any, fallback_ns: int) -> int:
    """``msg.header.stamp`` in int ns, or ``fallback_ns`` for a message without a header."""
    hdr = getattr(msg, "header", None)
    if hdr is None:
        return fallback_ns
    return int(hdr.stamp.sec) * 1_000_000_000 + int(hdr.stamp.nanosec)


# ---------------------------------------------------------------------------------------------
# Parameters from a frozen config dataclass


def _unwrap_optional(hint: Any) -> tuple[Any, bool]:
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return rest[0], True
    return hint, False


def _coerce(name: str, hint: Any, value: Any) -> Any:
    """Convert a ROS parameter value to the config field type ``hint``; ValueError naming ``name``."""
    base, optional = _unwrap_optional(hint)
    if value is None:
        if optional:
            return None
        raise ValueError(f"parameter {name!r} is required")
    origin = typing.get_origin(base)
    if origin in (tuple, list):
        args = [a for a in typing.get_args(base) if a is not Ellipsis] or [str]
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            raise ValueError(f"parameter {name!r}: expected a list, got {value!r}")
        items = [_coerce(name, args[0], v) for v in value]
        return tuple(items) if origin is tuple else items
    if base is bool:
        if not isinstance(value, bool):
            raise ValueError(f"parameter {name!r}: expected true/false, got {value!r}")
        return value
    if base is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"parameter {name!r}: expected an integer, got {value!r}")
        return value
    if base is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"parameter {name!r}: expected a number, got {value!r}")
        return float(value)
    if base is str:
        if not isinstance(value, str):
            raise ValueError(f"parameter {name!r}: expected a string, got {value!r}")
        return value
    raise TypeError(f"config field {name!r}: unsupported parameter type {hint!r}")


def _ros_default(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


def declare_config(node: Node, config_cls: type) -> Any:
    """Declare one parameter per field of ``config_cls`` and build the config from them.

    Raises:
        NodeConfigError: a value has the wrong type, a required one is missing, or the
            config's own validation failed; the message names the node and the parameter.
    """
    hints = typing.get_type_hints(config_cls)
    values: dict[str, Any] = {}
    for field in dataclasses.fields(config_cls):
        if field.default is not dataclasses.MISSING:
            default = field.default
        elif field.default_factory is not dataclasses.MISSING:
            default = field.default_factory()
        else:
            default = None
        descriptor = ParameterDescriptor(
            description=str(field.metadata.get("description", f"{config_cls.__name__}.{field.name}")),
            dynamic_typing=True,
        )
        value = node.declare_parameter(field.name, _ros_default(default), descriptor).value
        try:
            values[field.name] = _coerce(field.name, hints[field.name], value)
        except ValueError as exc:
            raise NodeConfigError(f"node {node.get_name()!r}: {exc}") from None
    try:
        return config_cls(**values)
    except ValueError as exc:
        raise NodeConfigError(f"node {node.get_name()!r}: {exc}") from None


def reject_parameter_changes(node: Node) -> None:
    """Parameters are read once at start-up; refuse later changes with a clear reason."""

    def _callback(params: list[Any]) -> SetParametersResult:
        names = ", ".join(p.name for p in params)
        return SetParametersResult(successful=False, reason=f"{names}: read at start-up; restart the node")

    node.add_on_set_parameters_callback(_callback)


def wait_all_acked(node: Node, publishers: Iterable[Any], timeout_s: float = ACK_TIMEOUT_S) -> bool:
    """Wait until every subscriber acknowledged everything ``publishers`` sent (reliable QoS)."""
    ok = True
    for pub in publishers:
        if not pub.wait_for_all_acked(Duration(seconds=timeout_s)):
            node.get_logger().error(f"{pub.topic_name}: not all messages acknowledged in {timeout_s} s")
            ok = False
    return ok


# ---------------------------------------------------------------------------------------------
# End-of-stream bookkeeping shared by StageNode and record


class EndTracker:
    """Tracks upstream ``/<node>/end`` markers against the messages received per topic.

    ``complete()`` is true once every expected marker arrived and, for every topic in
    ``topics`` (None = every announced topic), at least the announced number was received.
    """

    def __init__(self, upstream: Sequence[str], topics: Iterable[str] | None) -> None:
        self.upstream = tuple(upstream)
        self.topics = None if topics is None else set(topics)
        self.received: dict[str, int] = {}
        self.announced: dict[str, dict[str, int]] = {}

    def count(self, topic: str) -> None:
        """One message arrived on ``topic``."""
        self.received[topic] = self.received.get(topic, 0) + 1

    def marker(self, msg: Any) -> None:
        """An EndOfStream marker (typestore or rclpy message) arrived."""
        self.announced[str(msg.node)] = {str(t): int(c) for t, c in zip(msg.topics, msg.counts, strict=False)}

    def expected(self) -> dict[str, int]:
        """topic -> messages announced by the markers so far (summed over producers)."""
        out: dict[str, int] = {}
        for counts in self.announced.values():
            for topic, n in counts.items():
                if self.topics is None or topic in self.topics:
                    out[topic] = out.get(topic, 0) + n
        return out

    def missing(self) -> dict[str, int]:
        """topic -> announced messages not (yet) received."""
        return {t: n - self.received.get(t, 0) for t, n in self.expected().items() if self.received.get(t, 0) < n}

    def markers_in(self) -> bool:
        """Every upstream marker arrived (never true when there is no upstream)."""
        return bool(self.upstream) and all(name in self.announced for name in self.upstream)

    def complete(self) -> bool:
        """Every marker arrived and every announced message was received."""
        return self.markers_in() and not self.missing()


class EndWatch:
    """Subscribes a node to its upstream end markers and fires ``on_complete`` exactly once.

    ``count(topic)`` must be called for every data message. After every marker arrived, a timer
    gives up on missing messages when nothing arrived for ``timeout_s`` (logged as an error).
    """

    def __init__(
        self,
        node: Node,
        upstream: Sequence[str],
        topics: Iterable[str] | None,
        timeout_s: float,
        on_complete: Callable[[], None],
    ) -> None:
        self.node = node
        self.tracker = EndTracker(upstream, topics)
        self.timeout_s = timeout_s
        self.fired = False
        self._on_complete = on_complete
        self._last_arrival_ns = node.get_clock().now().nanoseconds
        end_cls = ros_type(END_TYPE)
        self._subs = [
            node.create_subscription(end_cls, end_topic(name), self._on_marker, qos_for(end_topic(name)))
            for name in self.tracker.upstream
        ]
        self._timer = node.create_timer(min(1.0, max(timeout_s / 4, 0.05)), self._on_timer)

    def count(self, topic: str) -> None:
        """A data message arrived on ``topic``."""
        self.tracker.count(topic)
        self._last_arrival_ns = self.node.get_clock().now().nanoseconds
        self._check()

    def _on_marker(self, msg: Any) -> None:
        self.tracker.marker(msg)
        self._last_arrival_ns = self.node.get_clock().now().nanoseconds
        self._check()

    def _check(self) -> None:
        if not self.fired and self.tracker.complete():
            self._fire()

    def _on_timer(self) -> None:
        if self.fired or not self.tracker.markers_in():
            return
        idle_s = (self.node.get_clock().now().nanoseconds - self._last_arrival_ns) * 1e-9
        if idle_s >= self.timeout_s:
            self.node.get_logger().error(
                f"end of stream with messages missing after {self.timeout_s} s: {self.tracker.missing()}"
            )
            self._fire()

    def _fire(self) -> None:
        self.fired = True
        self._timer.cancel()
        self._on_complete()


class LogTimeMatcher:
    """Pairs messages from a source node with the bag log times it announces (ROS-free logic).

    DDS keeps the order within one topic, not across topics. replay therefore announces, before
    any data, the topics it publishes (``/<node>/topics``) and, before each message, the message's
    log time on ``/<node>/log_times`` (``std_msgs/Header``: frame_id = topic, stamp = log time).
    The k-th message on a topic gets that topic's k-th announced log time. Messages on other
    topics get ``None`` (the caller uses the header stamp). Until the topic list arrived every
    message is held, since it cannot be told yet which kind it is.

    Every method returns the items now ready, as ``(topic, item, log_time_ns | None)`` in order.
    """

    def __init__(self) -> None:
        self.announced: set[str] | None = None
        self._held: list[tuple[str, Any]] = []
        self._data: dict[str, deque[Any]] = {}
        self._times: dict[str, deque[int]] = {}

    def topics(self, names: Iterable[str]) -> list[tuple[str, Any, int | None]]:
        """The source's topic list arrived."""
        if self.announced is not None:
            return []
        self.announced = set(names)
        held, self._held = self._held, []
        return [r for topic, item in held for r in self.data(topic, item)]

    def data(self, topic: str, item: Any) -> list[tuple[str, Any, int | None]]:
        """A message arrived on ``topic``."""
        if self.announced is None:
            self._held.append((topic, item))
            return []
        if topic not in self.announced:
            return [(topic, item, None)]
        self._data.setdefault(topic, deque()).append(item)
        return self._flush(topic)

    def log_time(self, topic: str, t_ns: int) -> list[tuple[str, Any, int | None]]:
        """The source announced the log time of its next message on ``topic``."""
        self._times.setdefault(topic, deque()).append(int(t_ns))
        return self._flush(topic) if self.announced is not None else []

    def drain(self) -> list[tuple[str, Any, int | None]]:
        """End: everything still waiting, without log time."""
        out: list[tuple[str, Any, int | None]] = [(topic, item, None) for topic, item in self._held]
        self._held = []
        for topic, items in self._data.items():
            out += [(topic, item, None) for item in items]
            items.clear()
        return out

    def _flush(self, topic: str) -> list[tuple[str, Any, int | None]]:
        items, times = self._data.get(topic), self._times.get(topic)
        out: list[tuple[str, Any, int | None]] = []
        while items and times:
            out.append((topic, items.popleft(), times.popleft()))
        return out


class OrderedLogTimeMatcher(LogTimeMatcher):
    """A :class:`LogTimeMatcher` that also keeps the source's order *across* topics.

    ``/<source>/log_times`` is one topic, so its order is the bag's order. Messages of the
    ``wanted`` topics are released in that order: a message waits until every message announced
    before it (on the wanted topics) has been released. A stage fed by replay thus sees its
    inputs interleaved exactly as ``spin-att process`` feeds them, whatever DDS does across
    topics (e.g. a late ephemeris). Announcements of other topics are ignored.
    """

    def __init__(self, wanted: Iterable[str]) -> None:
        super().__init__()
        self.wanted = set(wanted)
        self._order: deque[tuple[str, int]] = deque()

    def log_time(self, topic: str, t_ns: int) -> list[tuple[str, Any, int | None]]:
        """The source announced its next message on ``topic`` (ignored unless wanted)."""
        if topic not in self.wanted:
            return []
        self._order.append((topic, int(t_ns)))
        return self._release() if self.announced is not None else []

    def drain(self) -> list[tuple[str, Any, int | None]]:
        """End: what can still be released in order, then everything else without log time."""
        out = self._release()
        self._order.clear()
        return out + super().drain()

    def _flush(self, topic: str) -> list[tuple[str, Any, int | None]]:
        return self._release()

    def _release(self) -> list[tuple[str, Any, int | None]]:
        out: list[tuple[str, Any, int | None]] = []
        while self._order:
            topic, t_ns = self._order[0]
            items = self._data.get(topic)
            if not items:
                break
            self._order.popleft()
            out.append((topic, items.popleft(), t_ns))
        return out


class LogTimeSource:
    """Subscribes ``node`` to a source's ``/<source>/topics`` and ``/<source>/log_times`` and feeds
    a :class:`LogTimeMatcher`; ``deliver(ready)`` gets every batch of paired messages.

    With ``only``, the log-time subscription is content-filtered to those topics (a DDS filter on
    ``frame_id``, order kept): replay announces every message it sends, and a stage that takes a
    few of its topics would otherwise handle all of them (17 000 callbacks per node on the 60 s
    flight, issue 14).
    """

    def __init__(
        self,
        node: Node,
        source: str,
        deliver: Callable[[list[tuple[str, Any, int | None]]], None],
        matcher: LogTimeMatcher | None = None,
        only: Iterable[str] | None = None,
    ):
        self.matcher = matcher if matcher is not None else LogTimeMatcher()
        self._deliver = deliver
        names = (topics_topic(source), log_times_topic(source))
        wanted = sorted(only) if only is not None else None
        filtered = (
            ContentFilterOptions(" OR ".join(f"frame_id = %{i}" for i in range(len(wanted))), [f"'{t}'" for t in wanted])
            if wanted else None
        )
        self._subs = [
            node.create_subscription(ros_type("std_msgs/msg/String"), names[0], self._on_topics, qos_for(names[0])),
            node.create_subscription(ros_type("std_msgs/msg/Header"), names[1], self._on_time, qos_for(names[1]),
                                     content_filter_options=filtered),
        ]

    def data(self, topic: str, item: Any) -> None:
        """A data message arrived on ``topic``."""
        self._deliver(self.matcher.data(topic, item))

    def drain(self) -> list[tuple[str, Any, int | None]]:
        """Everything still waiting (delivered without log time by the caller)."""
        return self.matcher.drain()

    def _on_topics(self, msg: Any) -> None:
        self._deliver(self.matcher.topics(t for t in str(msg.data).split("\n") if t))

    def _on_time(self, msg: Any) -> None:
        t_ns = int(msg.stamp.sec) * 1_000_000_000 + int(msg.stamp.nanosec)
        self._deliver(self.matcher.log_time(str(msg.frame_id), t_ns))


Ready = list[tuple[str, tuple[str, bytes], int | None]]
"""Batches of (topic, (typename, cdr_bytes), log_time_ns or None) ready to handle."""


def raw_callback(
    topic: str, typename: str, log_times: LogTimeSource | None, deliver: Callable[[Ready], None]
) -> Callable[[bytes], None]:
    """A raw-CDR subscription callback: through ``log_times`` when given, else straight on."""

    def on_raw(data: bytes) -> None:
        if log_times is not None:
            log_times.data(topic, (typename, data))
        else:
            deliver([(topic, (typename, data), None)])

    return on_raw


# ---------------------------------------------------------------------------------------------
# StageNode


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
        self.config = declare_config(self, config_cls)
        self.stage: Stage = stage_cls(self.config)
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
        reject_parameter_changes(self)
        self._stage_pubs: dict[str, Any] = {}
        self.published: dict[str, int] = {}
        for topic, typename in self.stage.output_topics.items():
            self._publisher(topic, typename)
        self._end_pub = self.create_publisher(ros_type(END_TYPE), end_topic(node_name), qos_for(end_topic(node_name)))
        self._last_stamp_ns = 0
        self._end = EndWatch(self, upstream, self.stage.input_topics, end_timeout_s, self._finish)
        self._log_times = (
            LogTimeSource(self, "replay", self._handle, OrderedLogTimeMatcher(self.stage.input_topics),
                          only=self.stage.input_topics)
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
            return list(_coerce(name, tuple[str, ...], value))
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
            except Exception as exc:  # a bad message costs one log line, not the node
                self.get_logger().error(f"{topic}: message dropped: {type(exc).__name__}: {exc}")
            self._end.count(topic)

    def publish(self, outputs: Iterable[Output]) -> None:
        """Serialize and publish stage outputs (raw CDR)."""
        for out in outputs:
            self._publisher(out.topic, out.typename).publish(serialize(out.msg, out.typename))
            self.published[out.topic] += 1

    def _finish(self) -> None:
        if self._log_times is not None:
            self._handle(self._log_times.drain())
        try:
            self.publish(self.stage.finish())
        except Exception as exc:
            self.get_logger().error(f"finish failed: {type(exc).__name__}: {exc}")
        publish_end(self, self._end_pub, self.published, self._last_stamp_ns)
        self.done.set()

    def all_publishers(self) -> list[Any]:
        """Every publisher this node owns (for :func:`wait_all_acked`)."""
        return [*self._stage_pubs.values(), self._end_pub]


def publish_end(node: Node, pub: Any, counts: dict[str, int], stamp_ns: int) -> None:
    """Publish ``/<node>/end`` announcing ``counts`` (topic -> messages published)."""
    end_cls = msg_type(END_TYPE)
    topics = sorted(counts)
    marker = end_cls(
        header=header(stamp_ns, ""),
        node=node.get_name(),
        topics=topics,
        counts=np.array([counts[t] for t in topics], dtype=np.uint64),
    )
    pub.publish(serialize(marker, END_TYPE))
    node.get_logger().info(f"end of stream: {dict(zip(topics, (counts[t] for t in topics), strict=True))}")


def new_executor(context: Any) -> Executor:
    """The executor of every spin_att process: rclpy's ``EventsExecutor`` (one thread; the
    middleware queues each event, so nothing rebuilds a wait set per message). On the default
    60 s bag, ``spin-att graph`` (one process per node) took 29.5 s with it against 110.9 s with
    ``SingleThreadedExecutor``, with the same output bag; ``--in-process`` on ``bags/mica_small``
    took 8.9 s against 61 s with ``MultiThreadedExecutor``."""
    return EventsExecutor(context=context)


def spin_until_done(node: Node, done: threading.Event) -> None:
    """Spin ``node`` on its own executor until ``done`` is set or rclpy shuts down."""
    executor = new_executor(node.context)
    executor.add_node(node)
    try:
        while node.context.ok() and not done.is_set():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)


def run_node(make_node: Callable[[], GraphNode], args: list[str] | None = None) -> int:
    """Entry-point helper: init rclpy with ``args``, build, spin, shut down; returns the status.

    The node may expose ``close()`` (always called, also on Ctrl-C and exceptions). Exit status: 0 done
    or interrupted, 1 when the node reports ``failed`` (a non-empty reason), 2 bad parameters (one
    log line); other exceptions propagate.
    """
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    status = 0
    try:
        node = make_node()
        forever = threading.Event()
        spin_until_done(node, node.done if node.exit_on_end else forever)
        if node.context.ok():
            wait_all_acked(node, node.all_publishers())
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
