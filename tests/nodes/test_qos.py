"""QoS of the graph's topics: /tf_static and /gps/ephemeris latched (transient-local), /tf not."""
from __future__ import annotations

import os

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
    """The shipped profile is Fast DDS XML with one default participant (announced every 250 ms,
    without type propagation),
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
        "rtps", "propertiesPolicy", "properties", "property", "name", "value",
        "builtin", "discovery_config", "leaseAnnouncement", "sec", "nanosec"]
    (prop,) = participant.findall("f:rtps/f:propertiesPolicy/f:properties/f:property", ns)
    assert (prop.findtext("f:name", namespaces=ns), prop.findtext("f:value", namespaces=ns)) == (
        "fastdds.type_propagation", "disabled")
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


PARTICIPANT_THREADS = """
import os, rclpy
rclpy.init()
node = rclpy.create_node("threads_probe")
names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
print(sum(n.startswith("dds.tls") for n in names), sum(n.startswith("dds.") for n in names) > 0)
"""


@pytest.mark.parametrize("with_profile", [True, False])
def test_the_graph_profiles_participant_runs_no_type_lookup_service(with_profile: bool, domain_id: int) -> None:
    """Type propagation off: Fast DDS creates no TypeLookup service, whose reply thread
    (dds.tls.replies) crashed a node at start-up with a general protection fault in
    libfastdds 3.2.2 (kernel log, one graph run of ~50). The nodes' types are ROS types, matched
    by name; ROS's own type description service stays. Without the profile the threads are there."""
    import subprocess
    import sys

    from spin_att_nodes.nodes.qos import DDS_PROFILES_ENV, GRAPH_DDS_PROFILES

    env = {k: v for k, v in os.environ.items() if k != DDS_PROFILES_ENV}
    env["ROS_DOMAIN_ID"] = str(domain_id)
    if with_profile:
        env[DDS_PROFILES_ENV] = str(GRAPH_DDS_PROFILES)
    run = subprocess.run([sys.executable, "-c", PARTICIPANT_THREADS], env=env, capture_output=True, text=True,
                         timeout=120, check=True)
    tls, dds = run.stdout.split()
    assert dds == "True" and (int(tls) == 0) == with_profile
