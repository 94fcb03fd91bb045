"""The graph's progress monitor (nodes/graph.py ``_Monitor``): the least flight time reached by the
stages under way, from the raw stamps of the stages' batch topics (the first stage's main output
in a run without any), and from their end markers; a stage that publishes only at the end does
not hold the bar at the start, the bar never goes back, and a later stage's streams are not followed. It counts the
converged attitude solutions on the plan's counted topics (what ``spin-att graph`` reports)."""
from __future__ import annotations

from types import MethodType, SimpleNamespace
from typing import Any

import numpy as np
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


def _monitor(stages: list[SimpleNamespace], counted: tuple[str, ...] = ()) -> tuple[_Node, list[int], _Monitor]:
    """A monitor over ``stages`` on a stand-in node; the progress values it reports go to the list."""
    plan = SimpleNamespace(node_names=[s.name for s in stages], stages=stages, start_ns=START_NS, end_ns=END_NS,
                           counted_topics=counted)
    plan.followed_topics = MethodType(GraphPlan.followed_topics, plan)  # the plan's choice, on these stages
    plan.monitored_topics = MethodType(GraphPlan.monitored_topics, plan)
    seen: list[int] = []
    node = _Node()
    monitor = _Monitor(node, plan, lambda t, start, end: seen.append(t))  # type: ignore[arg-type]
    return node, seen, monitor


def test_progress_is_the_least_stamp_of_the_stages_under_way() -> None:
    stages = [_stage("attitude", "/attitude/quaternion", "/attitude/batch"),
              _stage("attitude_smoother", "/attitude/smoothed/batch")]
    node, seen, _ = _monitor(stages)
    assert node.raw["/attitude/batch"] and node.raw["/attitude/smoothed/batch"]
    node.callbacks["/attitude/batch"](_stamped(START_NS + 20 * 10**9))
    node.callbacks["/attitude/batch"](_stamped(START_NS + 10 * 10**9))  # late: never backwards
    assert seen == [START_NS + 20 * 10**9] * 2  # the smoother, silent so far, does not hold it at 0
    node.callbacks["/attitude/end"](SimpleNamespace(node="attitude"))
    assert seen[-1] == END_NS
    node.callbacks["/attitude/smoothed/batch"](_stamped(START_NS + 5 * 10**9))  # the smoother's batches
    assert seen[-1] == END_NS  # behind what was shown: the bar stays


def test_a_later_stage_holds_the_bar_once_it_publishes() -> None:
    stages = [_stage("attitude", "/attitude/quaternion", "/attitude/batch"),
              _stage("mag_hci", "/attitude/mag_hci/quaternion", "/attitude/mag_hci/batch")]
    node, seen, _ = _monitor(stages)
    node.callbacks["/attitude/batch"](_stamped(START_NS + 3 * 10**9))
    node.callbacks["/attitude/mag_hci/batch"](_stamped(START_NS + 9 * 10**9))
    assert seen == [START_NS + 3 * 10**9] * 2  # the least of the two
    node.callbacks["/replay/end"](SimpleNamespace(node="replay"))  # replay's marker moves no stage
    assert seen[-1] == START_NS + 3 * 10**9
    node.callbacks["/attitude/end"](SimpleNamespace(node="attitude"))
    assert seen[-1] == START_NS + 9 * 10**9


def test_the_batch_topics_are_followed_not_the_streams() -> None:
    """With a batch stage in the run, neither the first stage's stream nor a later one's is taken."""
    stages = [_stage("tracker", "/gnss/tracks"), _stage("frames", "/tf", "/tf_static"),
              _stage("attitude", "/attitude/quaternion", "/attitude/batch")]
    node, seen, _ = _monitor(stages)
    assert set(node.raw) - {"/replay/end", "/tracker/end", "/frames/end", "/attitude/end"} == {"/attitude/batch"}
    node.callbacks["/attitude/batch"](_stamped(START_NS + 4 * 10**9))
    assert seen == [START_NS + 4 * 10**9]  # the tracker and frames, followed by their end markers only, hold nothing
    node.callbacks["/tracker/end"](SimpleNamespace(node="tracker"))
    assert seen[-1] == START_NS + 4 * 10**9
    node.callbacks["/attitude/end"](SimpleNamespace(node="attitude"))
    assert seen[-1] == END_NS


def test_without_batch_topics_the_first_stage_is_followed() -> None:
    stages = [_stage("tracker", "/gnss/tracks"), _stage("frames", "/tf", "/tf_static")]
    node, seen, _ = _monitor(stages)
    assert set(node.raw) - {"/replay/end", "/tracker/end", "/frames/end"} == {"/gnss/tracks"}
    node.callbacks["/gnss/tracks"](_stamped(START_NS + 4 * 10**9))
    assert seen == [START_NS + 4 * 10**9]
    node.callbacks["/tracker/end"](SimpleNamespace(node="tracker"))
    assert seen[-1] == END_NS


BATCH = "spin_att_msgs/msg/AttitudeBatch"


def _batch(t_ns: int, converged: bool, reason: str = "") -> bytes:
    quaternion = msg_type("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0)
    vector = msg_type("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=2.0)
    return serialize(msg_type(BATCH)(
        header=ros_header(t_ns, "eci"), eci_epoch_gps_s=0.0, window_start_rel_s=0.0, window_end_rel_s=6.0,
        q0=quaternion, omega0_body_rad_s=vector, covariance=np.zeros(36), delta_rho0_m=0.0,
        arc_prns=np.zeros(0, np.uint8), arc_ids=np.zeros(0, np.uint32), integer_ambiguities=np.zeros(0, np.int32),
        reference_prn=0, cost=1.0, iterations=3, restarts=8, ratio=1.0, success_rate=1.0, num_measurements=100,
        num_satellites=8, converged=converged, status_reason=reason), BATCH)


def test_the_counted_topics_converged_solutions_are_counted_with_their_causes() -> None:
    """A counted topic that is also followed (the GPS batches) has one subscription doing both; a
    counted one that is not followed (the smoother's solution) moves no bar."""
    stages = [SimpleNamespace(name="attitude", output_topics={"/attitude/batch": BATCH, "/attitude/quaternion": QUAT}),
              SimpleNamespace(name="attitude_smoother", output_topics={"/attitude/smoothed/quaternion": QUAT,
                                                                       "/attitude/smoothed/solution": BATCH})]
    node, seen, monitor = _monitor(stages, counted=("/attitude/batch", "/attitude/smoothed/solution"))
    assert set(node.raw) - {"/replay/end", "/attitude/end", "/attitude_smoother/end"} == {
        "/attitude/batch", "/attitude/smoothed/solution"}
    node.callbacks["/attitude/batch"](_batch(START_NS + 3 * 10**9, True))
    node.callbacks["/attitude/batch"](_batch(START_NS + 5 * 10**9, False, "no arcs"))
    node.callbacks["/attitude/smoothed/solution"](_batch(START_NS + 4 * 10**9, False, "too few batches"))
    node.callbacks["/attitude/smoothed/solution"](_batch(START_NS + 6 * 10**9, False, "too few batches"))
    assert monitor.converged == {"/attitude/batch": 1, "/attitude/smoothed/solution": 0}
    assert monitor.batch_causes.total == 3
    assert any("/attitude/smoothed/solution: batch not converged: too few batches" in line
               for line in monitor.batch_causes.summary())
    assert seen == [START_NS + 3 * 10**9, START_NS + 5 * 10**9]  # the solutions held nothing
