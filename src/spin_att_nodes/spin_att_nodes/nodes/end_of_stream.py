"""The end-of-stream protocol: every node announces, on ``/<node>/end``
(``spin_att_msgs/EndOfStream``, transient-local), how many messages it published per topic; a
node downstream ends its input once every upstream marker arrived and as many messages arrived on
each topic as the markers announce (or, after a timeout, with the shortfall logged)."""
from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from rclpy.node import Node

from spin_att_nodes.io.typestore import msg_type, ros_header, serialize
from spin_att_nodes.nodes.qos import qos_for
from spin_att_nodes.nodes.topics import END_TYPE, end_topic, ros_type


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
        self._markers_in = False

    def count(self, topic: str) -> None:
        """One message arrived on ``topic``."""
        self.received[topic] = self.received.get(topic, 0) + 1

    def marker(self, msg: Any) -> None:
        """An EndOfStream marker (typestore or rclpy message) arrived."""
        self.announced[str(msg.node)] = {str(t): int(c) for t, c in zip(msg.topics, msg.counts, strict=False)}
        self._markers_in = bool(self.upstream) and all(name in self.announced for name in self.upstream)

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
        """Every upstream marker arrived (never true when there is no upstream); kept by :meth:`marker`,
        since :meth:`complete` asks it for every message."""
        return self._markers_in

    def complete(self) -> bool:
        """Every marker arrived and every announced message was received."""
        return self.markers_in() and not self.missing()


class EndWatch:
    """Subscribes a node to its upstream end markers and fires ``on_complete`` exactly once.

    ``count(topic)`` must be called for every data message. After every marker arrived, a timer
    gives up on missing messages when nothing arrived for ``timeout_s`` (logged as an error, and
    kept in :attr:`missing`: the node then exits with status 1, so the loss is never silent);
    arrivals are timed on the monotonic clock (a ROS clock read costs 40 us, per message).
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
        self.missing: dict[str, Any] = {}
        """What the markers announced and did not arrive, when the wait gave up on it."""
        self._on_complete = on_complete
        self._last_arrival_ns = time.monotonic_ns()
        end_cls = ros_type(END_TYPE)
        self._subs = [
            node.create_subscription(end_cls, end_topic(name), self._on_marker, qos_for(end_topic(name)))
            for name in self.tracker.upstream
        ]
        self._timer = node.create_timer(min(1.0, max(timeout_s / 4, 0.05)), self._on_timer)

    def count(self, topic: str) -> None:
        """A data message arrived on ``topic``."""
        self.tracker.count(topic)
        self._last_arrival_ns = time.monotonic_ns()
        self._check()

    def _on_marker(self, msg: Any) -> None:
        self.tracker.marker(msg)
        self._last_arrival_ns = time.monotonic_ns()
        self._check()

    def _check(self) -> None:
        if not self.fired and self.tracker.complete():
            self._fire()

    def _on_timer(self) -> None:
        if self.fired or not self.tracker.markers_in():
            return
        idle_s = (time.monotonic_ns() - self._last_arrival_ns) * 1e-9
        if idle_s >= self.timeout_s:
            self.missing = self.tracker.missing()
            self.node.get_logger().error(f"end of stream with messages missing after {self.timeout_s} s: {self.missing}")
            self._fire()

    def _fire(self) -> None:
        self.fired = True
        self._timer.cancel()
        self._on_complete()


def publish_end(node: Node, pub: Any, counts: dict[str, int], stamp_ns: int) -> None:
    """Publish ``/<node>/end`` announcing ``counts`` (topic -> messages published)."""
    end_cls = msg_type(END_TYPE)
    topics = sorted(counts)
    marker = end_cls(
        header=ros_header(stamp_ns, ""),
        node=node.get_name(),
        topics=topics,
        counts=np.array([counts[t] for t in topics], dtype=np.uint64),
    )
    pub.publish(serialize(marker, END_TYPE))
    node.get_logger().info(f"end of stream: {dict(zip(topics, (counts[t] for t in topics), strict=True))}")
