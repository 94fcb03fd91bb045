"""QoS of the graph's topics: /tf_static and /gps/ephemeris latched (transient-local), /tf not."""
from __future__ import annotations

import pytest

pytest.importorskip("rclpy")
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from spin_att_nodes.nodes.qos import qos_for


@pytest.mark.parametrize("topic, durability", [
    ("/tf_static", DurabilityPolicy.TRANSIENT_LOCAL),
    ("/gps/ephemeris", DurabilityPolicy.TRANSIENT_LOCAL),
    ("/tf", DurabilityPolicy.VOLATILE),
    ("/attitude/quaternion", DurabilityPolicy.VOLATILE),
])
def test_durability(topic: str, durability: DurabilityPolicy) -> None:
    qos = qos_for(topic)
    assert qos.durability == durability
    assert (qos.reliability, qos.history) == (ReliabilityPolicy.RELIABLE, HistoryPolicy.KEEP_ALL)
