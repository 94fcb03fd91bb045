"""QoS of the graph's topics, and the wait for acknowledgements before a node leaves.

Every topic is reliable and keep-all (nothing is dropped); ``/gps/ephemeris``, ``/tf_static`` and
the graph-control topics but ``/<node>/log_times`` are transient-local (:func:`is_latched`).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from spin_att_nodes.nodes.topics import is_control

LATCHED_TOPICS = frozenset({"/gps/ephemeris", "/tf_static"})
"""Topics published transient-local (besides the end markers)."""
ACK_TIMEOUT_S = 30.0
"""How long a node leaving the graph waits for its reliable messages to be acknowledged."""
DDS_PROFILES_ENV = "FASTDDS_DEFAULT_PROFILES_FILE"
"""Fast DDS reads its default XML profiles from the file this variable names."""
GRAPH_DDS_PROFILES = Path(__file__).resolve().parent.parent / "data" / "dds" / "fastdds_graph.xml"
"""The graph's Fast DDS profile: writers' heartbeat every 50 ms (the file says why)."""


def graph_dds_env(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` with ``FASTDDS_DEFAULT_PROFILES_FILE`` = :data:`GRAPH_DDS_PROFILES`, unless ``env`` names one.

    A user's own profile file wins (it is theirs to tune); without one, a node's exit (it waits
    until its messages are acknowledged) takes a heartbeat period, 3 s by Fast DDS's default.
    """
    out = dict(env)
    if not out.get(DDS_PROFILES_ENV):
        out[DDS_PROFILES_ENV] = str(GRAPH_DDS_PROFILES)
    return out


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
