"""The graph's progress monitor (nodes/graph.py ``_Monitor``): the least flight time reached by the
stages under way, from the raw stamps of the first stage's main output and the later stages' batch
topics, and from their end markers; a stage that publishes only at the end does not hold the bar
at the start, the bar never goes back, and a later stage's streams are not followed."""
from __future__ import annotations

from types import MethodType, SimpleNamespace
from typing import Any

import pytest

pytest.importorskip("rclpy")

from spin_att_nodes.io.typestore import msg_type, ros_header, serialize
from spin_att_nodes.nodes.graph import GraphPlan, _Monitor

QUAT = "geometry_msgs/msg/QuaternionStamped"  # every stage output here: a header-stamped type
START_NS, END_NS = 1_000 * 10**9, 1_060 * 10**9


class _Node:
    """Records the subscriptions the monitor makes (topic -> callback)."""

    def __init__(self) -> None:
        self.callbacks: dict[str, Any] = {}
        self.raw: dict[str, bool] = {}

    def create_subscription(self, _cls: Any, topic: str, callback: Any, _qos: Any, raw: bool = False) -> None:
        self.callbacks[topic] = callback
        self.raw[topic] = raw


def _stage(name: str, *topics: str) -> SimpleNamespace:
    return SimpleNamespace(name=name, output_topics=dict.fromkeys(topics, QUAT))


def _stamped(t_ns: int) -> bytes:
    return serialize(msg_type(QUAT)(header=ros_header(t_ns, "eci"), quaternion=msg_type(
        "geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0)), QUAT)


def _monitor(stages: list[SimpleNamespace]) -> tuple[_Node, list[int]]:
    """A monitor over ``stages`` on a stand-in node; the progress values it reports go to the list."""
    plan = SimpleNamespace(node_names=[s.name for s in stages], stages=stages, start_ns=START_NS, end_ns=END_NS)
    plan.followed_topics = MethodType(GraphPlan.followed_topics, plan)  # the plan's choice, on these stages
    seen: list[int] = []
    node = _Node()
    _Monitor(node, plan, lambda t, start, end: seen.append(t))  # type: ignore[arg-type]
    return node, seen


def test_progress_is_the_least_stamp_of_the_stages_under_way() -> None:
    stages = [_stage("attitude", "/attitude/quaternion"), _stage("attitude_smoother", "/attitude/smoothed/batch")]
    node, seen = _monitor(stages)
    assert node.raw["/attitude/quaternion"] and node.raw["/attitude/smoothed/batch"]
    node.callbacks["/attitude/quaternion"](_stamped(START_NS + 20 * 10**9))
    node.callbacks["/attitude/quaternion"](_stamped(START_NS + 10 * 10**9))  # late: never backwards
    assert seen == [START_NS + 20 * 10**9] * 2  # the smoother, silent so far, does not hold it at 0
    node.callbacks["/attitude/end"](SimpleNamespace(node="attitude"))
    assert seen[-1] == END_NS
    node.callbacks["/attitude/smoothed/batch"](_stamped(START_NS + 5 * 10**9))  # the smoother's batches
    assert seen[-1] == END_NS  # behind what was shown: the bar stays


def test_a_later_stage_holds_the_bar_once_it_publishes() -> None:
    stages = [_stage("tracker", "/gnss/tracks"), _stage("attitude", "/attitude/quaternion", "/attitude/batch")]
    node, seen = _monitor(stages)
    node.callbacks["/attitude/batch"](_stamped(START_NS + 3 * 10**9))
    node.callbacks["/gnss/tracks"](_stamped(START_NS + 9 * 10**9))
    assert seen == [START_NS + 3 * 10**9] * 2  # the least of the two
    node.callbacks["/replay/end"](SimpleNamespace(node="replay"))  # replay's marker moves no stage
    assert seen[-1] == START_NS + 3 * 10**9
    node.callbacks["/attitude/end"](SimpleNamespace(node="attitude"))
    assert seen[-1] == START_NS + 9 * 10**9


def test_the_first_stage_and_the_batch_topics_are_followed_not_the_later_streams() -> None:
    stages = [_stage("tracker", "/gnss/tracks"), _stage("frames", "/tf", "/tf_static"),
              _stage("attitude", "/attitude/quaternion", "/attitude/batch")]
    node, seen = _monitor(stages)
    assert set(node.raw) - {"/replay/end", "/tracker/end", "/frames/end", "/attitude/end"} == {
        "/gnss/tracks", "/attitude/batch"}
    node.callbacks["/gnss/tracks"](_stamped(START_NS + 4 * 10**9))
    assert seen == [START_NS + 4 * 10**9]  # frames, followed by its end marker only, holds nothing
    node.callbacks["/tracker/end"](SimpleNamespace(node="tracker"))
    node.callbacks["/attitude/end"](SimpleNamespace(node="attitude"))
    assert seen[-1] == END_NS
