"""``record``: topics -> a rosbag2 MCAP bag (metadata.yaml version 9, zstd chunks), byte for byte.

| topic | type | meaning |
|---|---|---|
| ``topics`` (or every discovered topic) | any type the typestore knows | written raw, in arrival order |
| ``/clock`` | rosgraph_msgs/Clock | log time of header-less messages (not recorded unless listed) |
| ``/<node>/end`` for ``expect_end_from`` | spin_att_msgs/EndOfStream | ends the recording |
| ``/<log_times_from>/topics``, ``/<log_times_from>/log_times`` | std_msgs/String, std_msgs/Header | the source's topics and per-message log times |

Log time of a recorded message: for the topics of the ``log_times_from`` node (replay) the bag log
time that node announces for it on ``/<node>/log_times`` (exact, so replay -> record reproduces the
bag: same bytes, log times and order); for any other topic its ``header.stamp`` (read from the CDR
bytes; the stage outputs), or the latest ``/clock`` (else the node clock) for a header-less type.

Parameters (:class:`RecordConfig`): ``output`` (bag directory to create, required), ``topics``
(empty = every topic that appears, polled every ``discovery_period_s``, except ``/clock``,
``/rosout``, ``/parameter_events`` and the graph-control topics ``/<node>/end``, ``/<node>/topics``,
``/<node>/log_times``: they are not data and are not recorded unless listed explicitly),
``expect_end_from`` (node names; when every marker arrived and the announced counts were received
the bag is finalized and the node exits; empty = record until Ctrl-C), ``log_times_from``
(``auto`` = ``replay`` when ``expect_end_from`` lists it, else none; ``""`` = header stamps only),
``end_timeout_s``, ``compress``, ``copy_from`` / ``copy_topics`` (topics written straight from
that bag, same bytes and log times, on a worker thread from the start; ``spin-att graph`` copies
every input topic this way, as ``spin-att process`` does, and records the stage outputs from DDS:
``nodes.graph.GraphPlan.copied_topics``).

The bag is finalized on normal end, on SIGINT and on exceptions. A record killed with SIGKILL
leaves an MCAP without summary and no metadata.yaml: ``spin-att recover BAG`` rewrites its complete
chunks into a valid bag.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

from rclpy.qos import DurabilityPolicy

from spin_att_nodes.io.bag import BagError, BagReader, BagWriter
from spin_att_nodes.io.typestore import cdr_stamp_ns, msg_type
from spin_att_nodes.nodes.base import GraphNode, run_node
from spin_att_nodes.nodes.end_of_stream import EndWatch
from spin_att_nodes.nodes.log_time_matching import LogTimeSource, Ready, raw_callback
from spin_att_nodes.nodes.params import NodeConfigError, declare_config, reject_parameter_changes
from spin_att_nodes.nodes.qos import is_latched, qos_for
from spin_att_nodes.nodes.replay import CLOCK_TYPE
from spin_att_nodes.nodes.topics import TOPIC_TYPES, is_control, ros_type

NEVER_DISCOVERED = frozenset({"/clock", "/rosout", "/parameter_events"})
"""Topics ``record`` does not pick up by discovery (list them in ``topics`` to record them)."""


@dataclass(frozen=True)
class RecordConfig:
    """Parameters of the record node (validated on construction)."""

    output: str = field(default="", metadata={"description": "bag directory to create"})
    topics: tuple[str, ...] = field(default=(), metadata={"description": "topics to record (empty = discover all)"})
    expect_end_from: tuple[str, ...] = field(
        default=(), metadata={"description": "nodes whose /<node>/end markers end the recording"}
    )
    end_timeout_s: float = field(
        default=10.0, metadata={"description": "after all end markers: wait this long (s) for missing messages"}
    )
    log_times_from: str = field(
        default="auto", metadata={"description": "node announcing log times ('auto': replay if expected, '': none)"}
    )
    compress: bool = field(default=True, metadata={"description": "zstd chunk compression"})
    discovery_period_s: float = field(default=0.2, metadata={"description": "topic discovery period, s"})
    copy_from: str = field(default="", metadata={"description": "bag to copy copy_topics from, unchanged"})
    copy_topics: tuple[str, ...] = field(
        default=(), metadata={"description": "topics copied from copy_from (bytes, log times), not subscribed"}
    )

    def __post_init__(self) -> None:
        if not self.output:
            raise ValueError("parameter 'output' is required (bag directory to create)")
        if self.copy_topics and not self.copy_from:
            raise ValueError("parameter 'copy_topics' needs 'copy_from' (the bag to copy them from)")
        if not self.end_timeout_s > 0:
            raise ValueError(f"parameter 'end_timeout_s' must be > 0, got {self.end_timeout_s}")
        if not self.discovery_period_s > 0:
            raise ValueError(f"parameter 'discovery_period_s' must be > 0, got {self.discovery_period_s}")


class RecordNode(GraphNode):
    """Writes subscribed topics to a bag (see the module docstring)."""

    def __init__(self, node_name: str = "record", **node_kwargs: Any) -> None:
        super().__init__(node_name, **node_kwargs)
        self.config: RecordConfig = declare_config(self, RecordConfig)
        reject_parameter_changes(self)
        self.exit_on_end = bool(self.config.expect_end_from)
        self.done = threading.Event()
        """Set once the bag is finalized."""
        self.failed = ""
        """Why the bag is short (messages announced by an end marker that never came: status 1)."""
        self._lock = threading.Lock()
        self._copy_reader = self._open_copy() if self.config.copy_topics else None
        try:
            self._writer: BagWriter | None = BagWriter(self.config.output, compress=self.config.compress)
            self._writer.__enter__()
        except (BagError, OSError) as exc:
            if self._copy_reader is not None:
                self._copy_reader.__exit__()
            raise NodeConfigError(f"node {self.get_name()!r}: parameter 'output': {exc}") from None
        self._copy_thread = self._start_copy()
        self._subs: dict[str, Any] = {}
        self._clock_ns: int | None = None
        self._clock_sub = self.create_subscription(ros_type(CLOCK_TYPE), "/clock", self._on_clock, 10)
        explicit = self.config.topics or None
        self._end = EndWatch(self, self.config.expect_end_from, explicit, self.config.end_timeout_s, self.close)
        source = self.config.log_times_from
        if source == "auto":
            source = "replay" if "replay" in self.config.expect_end_from else ""
        self._log_times = LogTimeSource(self, source, self._write) if source else None
        for topic in self.config.topics:
            typename = TOPIC_TYPES.get(topic)
            if typename is not None:
                self._subscribe(topic, typename, qos_for(topic))
        self._discover()
        self._timer = self.create_timer(self.config.discovery_period_s, self._discover)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return dict(self._writer.counts) if self._writer is not None else dict(self._final_counts)

    @property
    def subscribed(self) -> list[str]:
        """Topics being recorded (known now; discovery adds more)."""
        return sorted(t for t, sub in self._subs.items() if sub is not None)

    def all_publishers(self) -> list[Any]:
        """record publishes nothing."""
        return []

    def _open_copy(self) -> BagReader:
        """``copy_from``, open (the copy reads it): it must open and hold every ``copy_topics``
        topic (NodeConfigError naming them)."""
        cfg = self.config
        reader = BagReader(cfg.copy_from, allow_partial=True)
        try:
            reader.__enter__()
        except BagError as exc:
            raise NodeConfigError(f"node {self.get_name()!r}: parameter 'copy_from': {exc}") from None
        missing = sorted(set(cfg.copy_topics) - set(reader.topics))
        if missing:
            reader.__exit__()
            raise NodeConfigError(f"node {self.get_name()!r}: parameter 'copy_topics': not in {cfg.copy_from}: {missing}")
        return reader

    def _start_copy(self) -> threading.Thread | None:
        """Copy ``copy_topics`` on a worker thread (None when there are none)."""
        if self._copy_reader is None:
            return None
        thread = threading.Thread(target=self._copy, args=(self._copy_reader,), name=f"{self.get_name()}-copy",
                                  daemon=True)
        thread.start()
        return thread

    def _copy(self, source: BagReader) -> None:
        """Write ``copy_topics`` from ``copy_from``: the same bytes at the same log times.

        A message that cannot be read ends the copy with one error line; the output's counts then
        fall short of the input's, which ``spin-att graph`` reports by topic.
        """
        cfg = self.config
        try:
            for topic, typename, t_ns, data in source.raw_messages(list(cfg.copy_topics)):
                with self._lock:
                    if self._writer is None:
                        return
                    self._writer.write_raw(topic, typename, data, t_ns)
        except Exception as exc:  # reported; the counts say what is missing
            self.get_logger().error(f"copying {list(cfg.copy_topics)} from {cfg.copy_from} stopped: "
                                    f"{type(exc).__name__}: {exc}")
        finally:
            source.__exit__()

    def close(self) -> None:
        """Finalize the bag (idempotent); called on end of stream, SIGINT and exceptions.

        The copy of ``copy_topics`` is finished first (it only reads a local file).
        """
        if self._copy_thread is not None and self._copy_thread is not threading.current_thread():
            self._copy_thread.join()
        if self._log_times is not None and self._writer is not None:
            left = self._log_times.drain()
            if left:
                self.get_logger().warning(f"{len(left)} messages written without their announced log time")
            self._write(left)
        with self._lock:
            if self._writer is None:
                return
            self._final_counts = dict(self._writer.counts)
            self._writer.close()
            self._writer = None
        self.get_logger().info(f"bag {self.config.output} finalized: {self._final_counts}")
        end = getattr(self, "_end", None)  # None: closed while it was being built
        if end is not None and end.missing:  # finalized with what came; the exit status says it is short
            self.failed = f"messages missing: {end.missing}"
        self.done.set()

    def _wanted(self, topic: str) -> bool:
        if self.config.topics:
            return topic in self.config.topics
        return topic not in NEVER_DISCOVERED and not is_control(topic)

    def _discover(self) -> None:
        for topic, typenames in self.get_topic_names_and_types():
            if topic in self._subs or not self._wanted(topic) or not typenames:
                continue
            self._subscribe(topic, typenames[0], self._matching_qos(topic))

    def _matching_qos(self, topic: str) -> Any:
        """Transient-local only when every publisher offers it (else the QoS would not match)."""
        qos = qos_for(topic)
        infos = self.get_publishers_info_by_topic(topic)
        if is_latched(topic) and not all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
            qos.durability = DurabilityPolicy.VOLATILE
        elif infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        return qos

    def _subscribe(self, topic: str, typename: str, qos: Any) -> None:
        try:
            msg_type(typename)
            cls = ros_type(typename)
        except (KeyError, ValueError) as exc:
            self.get_logger().error(f"{topic}: not recorded, unknown type {typename}: {exc}")
            self._subs[topic] = None
            return
        callback = raw_callback(topic, typename, self._log_times, self._write)
        self._subs[topic] = self.create_subscription(cls, topic, callback, qos, raw=True)
        self.get_logger().info(f"recording {topic} ({typename})")

    def _on_clock(self, msg: Any) -> None:
        self._clock_ns = int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)

    def _write(self, ready: Ready) -> None:
        for topic, (typename, data), log_time_ns in ready:
            if log_time_ns is None:
                log_time_ns = cdr_stamp_ns(data, typename)
            if log_time_ns is None:
                log_time_ns = self._clock_ns if self._clock_ns is not None else self.get_clock().now().nanoseconds
            with self._lock:
                if self._writer is None:
                    return
                self._writer.write_raw(topic, typename, data, log_time_ns)
            self._end.count(topic)


def main(args: list[str] | None = None) -> int:
    """``record`` executable."""
    return run_node(RecordNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
