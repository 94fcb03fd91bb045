"""The graph's topic contract: which node produces which topic with which type, the names of the
graph-control topics (``/<node>/end``, ``/<node>/log_times``, ``/<node>/topics``), and the rclpy
message class of a type name."""
from __future__ import annotations

import importlib
from typing import Any

END_TYPE = "spin_att_msgs/msg/EndOfStream"
LOG_TIMES_TYPE = "spin_att_msgs/msg/LogTimes"
"""The type of ``/<source>/log_times``: the topics and bag log times of the next messages, in order."""
"""Type of the ``/<node>/end`` markers."""

PRODUCERS: dict[str, str] = {
    "/rf/bursts": "replay",
    "/gps/ephemeris": "replay",
    "/nav/receiver_state": "replay",
    "/mag/field": "replay",
    "/hci/crossings": "replay",
    "/truth/attitude": "replay",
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
    "/attitude/smoothed/solution": "attitude_smoother",
    "/attitude/smoothed/quaternion": "attitude_smoother",
    "/attitude/smoothed/angular_velocity": "attitude_smoother",
    "/tf": "frames",
    "/tf_static": "frames",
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
    "/attitude/smoothed/solution": "spin_att_msgs/msg/SmoothedSolution",
    "/attitude/smoothed/quaternion": "geometry_msgs/msg/QuaternionStamped",
    "/attitude/smoothed/angular_velocity": "geometry_msgs/msg/Vector3Stamped",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}
"""Types of the contract topics (docs/architecture.md), e.g. for ``record`` to subscribe before discovery."""


def end_topic(node_name: str) -> str:
    """The end-of-stream topic of ``node_name``."""
    return f"/{node_name}/end"


def log_times_topic(node_name: str) -> str:
    """Where a source node (replay) announces the bag log time of every message it publishes
    (:data:`LOG_TIMES_TYPE`, one per batch of messages, before them)."""
    return f"/{node_name}/log_times"


def topics_topic(node_name: str) -> str:
    """Where a source node (replay) announces, once, the topics it publishes with log times."""
    return f"/{node_name}/topics"


CONTROL_SUFFIXES = ("/end", "/log_times", "/topics")
"""Suffixes of graph-control topics (end markers, log-time announcements): transient-local."""


def is_control(topic: str) -> bool:
    """True for graph-control topics (``/<node>/end``, ``/<node>/log_times``, ``/<node>/topics``)."""
    return topic.endswith(CONTROL_SUFFIXES)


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
