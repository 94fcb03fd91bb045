"""Log-time matching: a node downstream of ``replay`` gives each replayed message the bag log
time that replay announces for it on ``/replay/log_times``, so that its stage sees the log times
``spin-att process`` sees (:class:`LogTimeMatcher`; :class:`OrderedLogTimeMatcher` also keeps
replay's order across topics). Messages of other topics get no log time here; ``StageNode`` then
uses their ``header.stamp``."""
from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.node import Node

from spin_att_nodes.io.typestore import deserialize
from spin_att_nodes.nodes.qos import qos_for
from spin_att_nodes.nodes.topics import LOG_TIMES_TYPE, log_times_topic, ros_type, topics_topic


class LogTimeMatcher:
    """Pairs messages from a source node with the bag log times it announces (ROS-free logic).

    DDS keeps the order within one topic, not across topics. replay therefore announces, before
    any data, the topics it publishes (``/<node>/topics``) and, before each batch of messages,
    their topics and log times in order on ``/<node>/log_times`` (``spin_att_msgs/LogTimes``).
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

    One ``spin_att_msgs/LogTimes`` announces a batch of messages (replay's ``LOG_TIMES_BATCH``):
    on the 60 s flight ~150 takes per node where one ``std_msgs/Header`` per message cost each
    node taking them a callback per replayed message (record 9248, mag_hci 6000, frames 3001) and
    replay a publish per message plus a content filter per stage's reader (issue 14).
    """

    def __init__(
        self,
        node: Node,
        source: str,
        deliver: Callable[[list[tuple[str, Any, int | None]]], None],
        matcher: LogTimeMatcher | None = None,
    ):
        self.matcher = matcher if matcher is not None else LogTimeMatcher()
        self._deliver = deliver
        names = (topics_topic(source), log_times_topic(source))
        self._subs = [
            node.create_subscription(ros_type("std_msgs/msg/String"), names[0], self._on_topics, qos_for(names[0])),
            node.create_subscription(ros_type(LOG_TIMES_TYPE), names[1], self._on_times, qos_for(names[1]), raw=True),
        ]

    def data(self, topic: str, item: Any) -> None:
        """A data message arrived on ``topic``."""
        self._deliver(self.matcher.data(topic, item))

    def drain(self) -> list[tuple[str, Any, int | None]]:
        """Everything still waiting (delivered without log time by the caller)."""
        return self.matcher.drain()

    def _on_topics(self, msg: Any) -> None:
        self._deliver(self.matcher.topics(t for t in str(msg.data).split("\n") if t))

    def _on_times(self, data: bytes) -> None:
        batch = deserialize(data, LOG_TIMES_TYPE)
        ready = []
        for topic, t_ns in zip(batch.topics, batch.log_time_ns.tolist(), strict=True):
            ready += self.matcher.log_time(topic, t_ns)
        self._deliver(ready)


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
