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


def test_graph_dds_profile_sets_announcements_heartbeat_and_history_limits_only() -> None:
    """The shipped profile is Fast DDS XML with one default participant (announced every 250 ms),
    one default writer (50 ms heartbeat, 100000 samples) and one default reader (100000 samples)
    profile, nothing else."""
    import xml.etree.ElementTree as ET

    from spin_att_nodes.nodes.qos import GRAPH_DDS_PROFILES

    ns = {"f": "http://www.eprosima.com"}
    root = ET.parse(GRAPH_DDS_PROFILES).getroot()
    participant, *profiles = root.findall("f:profiles/*", ns)
    assert [(p.tag.split("}")[1], p.get("is_default_profile")) for p in (participant, *profiles)] == [
        ("participant", "true"), ("data_writer", "true"), ("data_reader", "true")]
    (discovery,) = participant.findall("f:rtps/f:builtin/f:discovery_config", ns)
    assert [c.tag.split("}")[1] for c in participant.iter()][1:] == [
        "rtps", "builtin", "discovery_config", "leaseAnnouncement", "sec", "nanosec"]
    assert int(discovery.findtext("f:leaseAnnouncement/f:sec", namespaces=ns) or "") == 0
    assert int(discovery.findtext("f:leaseAnnouncement/f:nanosec", namespaces=ns) or "") == 250_000_000
    for profile in profiles:
        (limits,) = profile.findall("f:topic/f:resourceLimitsQos", ns)
        assert {c.tag.split("}")[1]: int(c.text or "") for c in limits} == {
            "max_samples": 100000, "max_instances": 1, "max_samples_per_instance": 100000, "allocated_samples": 100}
        assert [c.tag.split("}")[1] for c in profile] == (["topic", "times"] if profile is profiles[0] else ["topic"])
    period = profiles[0].find("f:times/f:heartbeat_period", ns)
    assert period is not None
    assert int(period.findtext("f:sec", namespaces=ns) or "") == 0
    assert int(period.findtext("f:nanosec", namespaces=ns) or "") == 50_000_000


def test_graph_dds_env_keeps_a_users_profile() -> None:
    from spin_att_nodes.nodes.qos import DDS_PROFILES_ENV, GRAPH_DDS_PROFILES, graph_dds_env

    assert graph_dds_env({"A": "1"}) == {"A": "1", DDS_PROFILES_ENV: str(GRAPH_DDS_PROFILES)}
    assert graph_dds_env({DDS_PROFILES_ENV: ""})[DDS_PROFILES_ENV] == str(GRAPH_DDS_PROFILES)
    assert graph_dds_env({DDS_PROFILES_ENV: "/mine.xml"})[DDS_PROFILES_ENV] == "/mine.xml"
