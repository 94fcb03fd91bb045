"""``replay``: a rosbag2 bag -> topics, raw CDR bytes in log-time order, then ``/replay/end``.

| topic | type | meaning |
|---|---|---|
| every bag topic (or ``topics``) | as in the bag | the recorded bytes, unchanged; reliable, keep-all; ``/gps/ephemeris`` transient-local |
| ``/clock`` | rosgraph_msgs/Clock | the log time of the message about to be published (ROS time: UTC, Unix epoch) |
| ``/replay/topics`` | std_msgs/String | transient-local; once, before any data: the replayed topics, one per line |
| ``/replay/log_times`` | spin_att_msgs/LogTimes | volatile, keep-all; before each batch of messages: their topics and bag log times, in order |
| ``/replay/end`` | spin_att_msgs/EndOfStream | transient-local; messages published per topic, after the last one |

``/replay/topics`` and ``/replay/log_times`` let ``record`` write every message at its original log
time (:class:`spin_att_nodes.nodes.log_time_matching.LogTimeMatcher`), which the header stamp is not always
(ephemerides are logged before the first burst, their stamp is toe; header-less types).

Parameters (:class:`ReplayConfig`): ``bag`` (path, required), ``rate`` (0 = as fast as possible,
else real time x rate), ``start_offset_s`` / ``duration_s`` (window relative to the bag start;
duration 0 = to the end), ``topics`` (empty = all), ``wait_for_subscribers`` (topics that need
``min_subscribers`` matched subscriptions each before the first message; ``["*"]`` = every
replayed topic; an entry ``topic=N`` asks N for that topic, e.g. ``/rf/bursts=2``),
``wait_for_graph`` (``topic=N`` entries: N subscriptions of that topic in the ROS graph, of any
topic, e.g. the stages' outputs, which are volatile: a stage publishing before its consumer
subscribed would lose the messages; ``spin-att graph`` and the launch file list every topic of
the run with its consumers, so replay starts once the whole graph is up), ``wait_timeout_s``
(for both waits), ``publish_clock``, ``ack_every_mb`` (as fast as possible: after this many MB
wait until every subscriber acknowledged them, which bounds the memory that reliable keep-all
queues hold; an acknowledgement round can take a DDS heartbeat period).

Times are ROS time (UTC on the Unix epoch) as the bag holds them; a bag written before that
(GPS-time stamps, no time base record) is converted as it is read (:class:`.io.bag.BagReader`),
so its messages go out with ROS-time stamps too.

The node exits when done (status 0), with status 2 when the bag cannot be opened, and with
status 1 when the subscribers do not show up in time (``wait_timeout_s``). Run it with
``ros2 run spin_att_nodes replay --ros-args -p bag:=bags/mica_small -p rate:=0.0``.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from spin_att_nodes.io.bag import BagError, BagReader
from spin_att_nodes.io.typestore import msg_type, ros_time, serialize
from spin_att_nodes.nodes.base import GraphNode, run_node
from spin_att_nodes.nodes.end_of_stream import publish_end
from spin_att_nodes.nodes.params import NodeConfigError, declare_config, reject_parameter_changes, topic_counts
from spin_att_nodes.nodes.profiling import profiled
from spin_att_nodes.nodes.qos import qos_for, wait_all_acked
from spin_att_nodes.nodes.topics import END_TYPE, LOG_TIMES_TYPE, end_topic, log_times_topic, ros_type, topics_topic

CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
STRING_TYPE = "std_msgs/msg/String"
LOG_TIMES_BATCH = 64
"""Messages announced by one ``/replay/log_times`` message (read ahead from the bag, then published)."""
LOG_TIMES_BATCH_BYTES = 4_000_000
"""... or fewer, once their bytes reach this (bounds what is read ahead: 15 bursts of raw RF)."""


@dataclass(frozen=True)
class ReplayConfig:
    """Parameters of the replay node (validated on construction)."""

    bag: str = field(default="", metadata={"description": "path of the rosbag2 bag directory"})
    rate: float = field(default=0.0, metadata={"description": "0 = as fast as possible, else x real time"})
    start_offset_s: float = field(default=0.0, metadata={"description": "skip this much of the bag start, s"})
    duration_s: float = field(default=0.0, metadata={"description": "replay this long, s (0 = to the end)"})
    topics: tuple[str, ...] = field(default=(), metadata={"description": "topics to replay (empty = all)"})
    wait_for_subscribers: tuple[str, ...] = field(
        default=(), metadata={"description": "topics that need subscribers before starting ('*' = all)"}
    )
    min_subscribers: int = field(default=1, metadata={"description": "matched subscriptions per waited topic"})
    wait_for_graph: tuple[str, ...] = field(
        default=(), metadata={"description": "'topic=N': N subscriptions of each topic (any node's, e.g. a stage "
                                             "output's) in the ROS graph before starting"}
    )
    wait_timeout_s: float = field(default=30.0, metadata={"description": "give up waiting for subscribers, s"})
    publish_clock: bool = field(default=True, metadata={"description": "publish /clock from log times"})
    allow_partial: bool = field(
        default=False, metadata={"description": "go on when fewer messages can be read than the bag counts"}
    )
    ack_every_mb: float = field(
        default=64.0,
        metadata={"description": "as fast as possible: wait for acknowledgements after every N MB sent"},
    )

    def __post_init__(self) -> None:
        if not self.bag:
            raise ValueError("parameter 'bag' is required (path of a rosbag2 bag)")
        for name in ("rate", "start_offset_s", "duration_s", "wait_timeout_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"parameter {name!r} must be >= 0, got {getattr(self, name)}")
        if self.min_subscribers < 1:
            raise ValueError(f"parameter 'min_subscribers' must be >= 1, got {self.min_subscribers}")
        if not self.ack_every_mb > 0:
            raise ValueError(f"parameter 'ack_every_mb' must be > 0, got {self.ack_every_mb}")


class ReplayNode(GraphNode):
    """Publishes a bag's messages (see the module docstring); a worker thread does the replay."""

    def __init__(self, node_name: str = "replay", **node_kwargs: Any) -> None:
        super().__init__(node_name, **node_kwargs)
        self.config: ReplayConfig = declare_config(self, ReplayConfig)
        reject_parameter_changes(self)
        self.exit_on_end = True
        self.done = threading.Event()
        """Set when the replay ended (successfully or not, see ``failed``)."""
        self.failed = ""
        self.counts: dict[str, int] = {}
        self._reader = BagReader(self.config.bag, allow_partial=self.config.allow_partial)
        try:  # opened once (a bag's metadata costs 0.1-0.3 s to parse): the worker reads it
            self._reader.__enter__()
        except BagError as exc:
            raise NodeConfigError(f"node {self.get_name()!r}: parameter 'bag': {exc}") from None
        try:
            bag_topics = self._reader.topics
            self._start_ns = self._reader.start_ns
            wanted = self.config.topics or tuple(bag_topics)
            unknown = sorted(set(wanted) - set(bag_topics))
            if unknown:
                raise NodeConfigError(f"node {self.get_name()!r}: parameter 'topics': not in the bag: {unknown}")
            self._pubs = {t: self.create_publisher(ros_type(bag_topics[t][0]), t, qos_for(t)) for t in wanted}
            self._clock_pub = self.create_publisher(ros_type(CLOCK_TYPE), "/clock", 10)
            self._end_pub = self.create_publisher(ros_type(END_TYPE), end_topic(node_name), qos_for(end_topic(node_name)))
            names = (topics_topic(node_name), log_times_topic(node_name))
            self._topics_pub = self.create_publisher(ros_type(STRING_TYPE), names[0], qos_for(names[0]))
            self._times_pub = self.create_publisher(ros_type(LOG_TIMES_TYPE), names[1], qos_for(names[1]))
            waited = self.config.wait_for_subscribers
            self._waitable = {**self._pubs, "/clock": self._clock_pub, names[1]: self._times_pub}
            # an entry "topic=N" asks N subscriptions for that topic (else min_subscribers)
            self._need = {t: int(n) for t, _, n in (w.partition("=") for w in waited) if n}
            plain = [w.partition("=")[0] for w in waited]
            self._waited = list(dict.fromkeys([*self._pubs, *plain] if "*" in plain else plain))
            self._waited = [t for t in self._waited if t != "*"]
            missing = sorted(set(self._waited) - set(self._waitable))
            if missing:
                raise NodeConfigError(
                    f"node {self.get_name()!r}: parameter 'wait_for_subscribers': not replayed: {missing}"
                )
            self._graph_need = topic_counts(self.get_name(), "wait_for_graph", self.config.wait_for_graph)
        except NodeConfigError:
            self._reader.__exit__()
            raise
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{node_name}-worker", daemon=True)
        self._thread.start()

    def all_publishers(self) -> list[Any]:
        """Every publisher (for :func:`wait_all_acked`)."""
        return [*self._pubs.values(), self._clock_pub, self._topics_pub, self._times_pub, self._end_pub]

    def close(self) -> None:
        """Stop the worker thread (Ctrl-C or shutdown before the end)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)

    def _wait_for_subscribers(self) -> bool:
        deadline = time.monotonic() + self.config.wait_timeout_s
        while not self._stop.is_set():
            need = self.config.min_subscribers
            short = [t for t in self._waited if self._waitable[t].get_subscription_count() < self._need.get(t, need)]
            short += [t for t, n in self._graph_need.items() if self.count_subscribers(t) < n]
            if not short:
                return True
            if time.monotonic() >= deadline:
                self.failed = f"no subscribers after {self.config.wait_timeout_s} s on {short}"
                self.get_logger().error(self.failed)
                return False
            self._stop.wait(0.02)
        return False

    def _run(self) -> None:
        with profiled(threading.current_thread().name):
            self._run_replay()

    def _run_replay(self) -> None:
        try:
            if self._wait_for_subscribers():
                self._replay()
                if not self._stop.is_set():
                    publish_end(self, self._end_pub, self.counts, self._last_ns)
        except Exception as exc:  # reported and ends the node, never a silent thread death
            self.failed = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"replay failed: {self.failed}")
        finally:
            self._reader.__exit__()  # also when the subscribers never came
            self.done.set()

    def _publish(self, pub: Any, data: bytes) -> bool:
        """Publish; while the writer's history is full (a subscriber is behind), wait and retry.

        Backpressure for as fast as possible: a reliable keep-all writer refuses samples beyond
        its resource limit until the slowest subscriber acknowledged some. False once stopped.
        """
        while not self._stop.is_set():
            try:
                pub.publish(data)
                return True
            except _rclpy.RCLError:
                pub.wait_for_all_acked(Duration(seconds=0.5))
        return False

    def _replay(self) -> None:
        cfg = self.config
        start_ns = self._start_ns + round(cfg.start_offset_s * 1e9)
        stop_ns = start_ns + round(cfg.duration_s * 1e9) if cfg.duration_s > 0 else None
        topic_list = msg_type(STRING_TYPE)(data="\n".join(self._pubs))
        self._topics_pub.publish(serialize(topic_list, STRING_TYPE))
        self.counts = dict.fromkeys(self._pubs, 0)
        self._last_ns = start_ns
        self._wall0 = time.monotonic()
        self._last_clock: int | None = None
        self._unacked_bytes = 0
        batch: list[tuple[str, int, bytes]] = []
        size = 0
        for topic, _typename, t_ns, data in self._reader.raw_messages(list(self._pubs), start_ns, stop_ns):
            batch.append((topic, t_ns, data))
            size += len(data)
            if len(batch) >= LOG_TIMES_BATCH or size >= LOG_TIMES_BATCH_BYTES:
                if not self._publish_batch(batch, start_ns):
                    return
                batch, size = [], 0
        self._publish_batch(batch, start_ns)

    def _publish_batch(self, batch: list[tuple[str, int, bytes]], start_ns: int) -> bool:
        """Announce the batch's topics and log times, then publish its messages; False once stopped."""
        cfg = self.config
        if not batch or self._stop.is_set():
            return not self._stop.is_set()
        times = msg_type(LOG_TIMES_TYPE)(topics=[t for t, _, _ in batch],
                                         log_time_ns=np.array([t_ns for _, t_ns, _ in batch], dtype=np.int64))
        if not self._publish(self._times_pub, serialize(times, LOG_TIMES_TYPE)):
            return False
        for topic, t_ns, data in batch:
            if self._stop.is_set():
                return False
            if cfg.rate > 0:
                delay = (t_ns - start_ns) * 1e-9 / cfg.rate - (time.monotonic() - self._wall0)
                if delay > 0 and self._stop.wait(delay):
                    return False
            if cfg.publish_clock and t_ns != self._last_clock:
                clock = msg_type(CLOCK_TYPE)(clock=ros_time(t_ns))
                if not self._publish(self._clock_pub, serialize(clock, CLOCK_TYPE)):
                    return False
                self._last_clock = t_ns
            if not self._publish(self._pubs[topic], data):
                return False
            self.counts[topic] += 1
            self._last_ns = t_ns
            self._unacked_bytes += len(data)
            if cfg.rate == 0 and self._unacked_bytes >= cfg.ack_every_mb * 1e6:
                wait_all_acked(self, [*self._pubs.values(), self._times_pub])
                self._unacked_bytes = 0
        return True


def main(args: list[str] | None = None) -> int:
    """``replay`` executable."""
    return run_node(ReplayNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
