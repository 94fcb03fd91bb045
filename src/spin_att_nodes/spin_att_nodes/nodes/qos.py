"""QoS of the graph's topics, and the wait for acknowledgements before a node leaves.

Every topic is reliable and keep-all (nothing is dropped); ``/gps/ephemeris``, ``/tf_static`` and
the graph-control topics but ``/<node>/log_times`` are transient-local (:func:`is_latched`).
"""
from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from spin_att_nodes.nodes.topics import is_control

LATCHED_TOPICS = frozenset({"/gps/ephemeris", "/tf_static"})
"""Topics published transient-local (besides the end markers)."""
ACK_TIMEOUT_S = 30.0
"""How long a node leaving the graph waits for its reliable messages to be acknowledged."""


def is_latched(topic: str) -> bool:
    """True for transient-local topics: ``/gps/ephemeris``, ``/tf_static``, the control topics but ``/<node>/log_times``.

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


def wait_all_acked(node: Node, publishers: Iterable[Any], timeout_s: float = ACK_TIMEOUT_S) -> bool:
    """Wait until every subscriber acknowledged everything ``publishers`` sent (reliable QoS)."""
    ok = True
    for pub in publishers:
        if not pub.wait_for_all_acked(Duration(seconds=timeout_s)):
            node.get_logger().error(f"{pub.topic_name}: not all messages acknowledged in {timeout_s} s")
            ok = False
    return ok
