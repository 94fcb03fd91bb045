"""ROS conventions of an output bag, read with the ``mcap`` library (CRC checks on), not rosbags:
ROS-time stamps, /tf and /tf_static, one stream per estimate, rosbag2-faithful MCAP.

In ``make test`` the bag is ``spin-att process bags/mica_small`` (10 s of the default flight;
``processed_small``). The same checks on another bag, e.g. the 60 s demo output:
``SPIN_ATT_CONVENTIONS_BAG=out/demo/bag make test PYTEST_ARGS="-k conventions"``.
"""
from __future__ import annotations

import json
import os
from collections import defaultdict
from datetime import date
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from spin_att_nodes.io.gpstime import TIME_BASE_KEY, utc_datetime
from spin_att_nodes.io.typestore import deserialize, has_header, ros_stamp_ns
from spin_att_nodes.rosenv import workspace_install
from spin_att_nodes.sim.scenario import load_scenario

FLIGHT_DAY = date(2022, 1, 1)
STREAM_KEY = {  # topics with several streams in one topic: the key of one stream
    "spin_att_msgs/msg/SatTrack": lambda m: (m.antenna_id, m.prn),
    "spin_att_msgs/msg/DiffPhase": lambda m: m.prn,
    "spin_att_msgs/msg/GpsEphemeris": lambda m: m.prn,
}


@pytest.fixture(scope="module")
def bag(request: pytest.FixtureRequest) -> Path:
    other = os.environ.get("SPIN_ATT_CONVENTIONS_BAG")
    return Path(other) if other else Path(request.getfixturevalue("processed_small"))


@pytest.fixture(scope="module")
def content(bag: Path) -> dict[str, Any]:
    """Every message of the bag's MCAP file, decoded, plus its summary and metadata records."""
    (path,) = bag.glob("*.mcap")
    msgs: dict[str, list[tuple[int, str, Any]]] = defaultdict(list)
    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            msgs[channel.topic].append((message.log_time, schema.name, deserialize(message.data, schema.name)))
        summary = reader.get_summary()
        records = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return {"msgs": msgs, "summary": summary, "records": records,
            "yaml": yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]}


def _stamps(typename: str, msg: Any) -> list[int]:
    if typename == "tf2_msgs/msg/TFMessage":
        return [ros_stamp_ns(t) for t in msg.transforms]
    return [ros_stamp_ns(msg)] if has_header(typename) else []


def test_every_stamp_and_log_time_is_on_the_flight_day_in_utc(content: dict[str, Any]) -> None:
    n = 0
    for topic, items in content["msgs"].items():
        for log_ns, typename, msg in items:
            for t in [log_ns, *_stamps(typename, msg)]:
                assert utc_datetime(t).date() == FLIGHT_DAY, (topic, t)
                n += 1
    assert n > 5000
    base = json.loads(content["yaml"]["custom_data"][TIME_BASE_KEY])
    assert (base["stamps"], base["gps_minus_utc_s"]) == ("ros_utc_unix", 18)


def test_tf_equals_the_attitude_topics(content: dict[str, Any]) -> None:
    msgs = content["msgs"]
    tf: dict[str, dict[int, Any]] = defaultdict(dict)
    for _, _, msg in msgs["/tf"]:
        for t in msg.transforms:
            assert t.header.frame_id == "eci"
            assert (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z) == (0, 0, 0)
            tf[t.child_frame_id][ros_stamp_ns(t)] = t.transform.rotation
    for topic, child in (("/attitude/quaternion", "body"), ("/attitude/mag_hci/quaternion", "body_mag_hci"),
                         ("/truth/attitude", "body_truth")):
        want = {ros_stamp_ns(m): m.quaternion for _, _, m in msgs[topic]}
        assert len(want) > 100 and set(tf[child]) == set(want), child
        q_tf = np.array([[q.x, q.y, q.z, q.w] for q in (tf[child][t] for t in sorted(want))])
        q_att = np.array([[q.x, q.y, q.z, q.w] for q in (want[t] for t in sorted(want))])
        np.testing.assert_allclose(q_tf, q_att, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(q_tf, axis=1), 1.0, rtol=0, atol=1e-9)


def test_tf_static_has_the_antennas_and_the_hci(content: dict[str, Any]) -> None:
    static = {t.child_frame_id: t for _, _, m in content["msgs"]["/tf_static"] for t in m.transforms}
    assert set(static) == {"antenna_A", "antenna_B", "hci"}
    assert {t.header.frame_id for t in static.values()} == {"body"}
    # the scenario's antennas (data/scenarios/mica_ideal.yaml: 0.3 m apart on body x, 0.4 m up z)
    scenario = load_scenario().antennas
    for antenna_id, xyz in zip(scenario.ids, scenario.positions_body_m, strict=True):
        v = static[f"antenna_{antenna_id}"].transform.translation
        r = static[f"antenna_{antenna_id}"].transform.rotation
        np.testing.assert_allclose([v.x, v.y, v.z], xyz, rtol=0, atol=1e-12)
        assert (r.x, r.y, r.z, r.w) == (0, 0, 0, 1)
    np.testing.assert_allclose(np.subtract(*scenario.positions_body_m), (0.3, 0.0, 0.0), rtol=0, atol=1e-12)
    q = static["hci"].transform.rotation
    boresight = content["msgs"]["/hci/crossings"][0][2].boresight_body
    from spin_att_nodes.attitude.quaternion import rotate_body_to_eci  # the x axis of hci, in body
    np.testing.assert_allclose(rotate_body_to_eci(np.array([q.x, q.y, q.z, q.w]), np.array([1.0, 0, 0])),
                               boresight, rtol=0, atol=1e-12)


def test_no_topic_has_a_duplicate_stamp(content: dict[str, Any]) -> None:
    checked = 0
    for topic, items in content["msgs"].items():
        seen: set[Any] = set()
        for _, typename, msg in items:
            if typename == "tf2_msgs/msg/TFMessage":  # one stream per child frame
                keys = [(t.child_frame_id, ros_stamp_ns(t)) for t in msg.transforms]
            elif has_header(typename):
                keys = [(STREAM_KEY.get(typename, lambda m: None)(msg), ros_stamp_ns(msg))]
            else:
                continue
            for key in keys:
                assert key not in seen, (topic, key)
                seen.add(key)
                checked += 1
    for topic in ("/attitude/quaternion", "/attitude/angular_velocity", "/attitude/mag_hci/quaternion", "/tf"):
        assert content["msgs"][topic]
    assert checked > 5000


def test_the_mcap_carries_what_rosbag2_writes(content: dict[str, Any]) -> None:
    record = yaml.safe_load(content["records"]["rosbag2"]["serialized_metadata"])
    assert record["custom_data"] == content["yaml"]["custom_data"]
    assert set(record["custom_data"]) == {TIME_BASE_KEY, "spin_att.run_info"}
    assert record["version"] == 9
    # topic_type_hash per channel as rosbag2_storage_mcap writes it: the RIHS01 hash rosidl put in
    # the type description JSON of each installed package (ros2_ws/install, the venv's share/)
    shares = [p / "share" for p in workspace_install().iterdir()] + [Path(os.sys.prefix) / "share"]
    hashes = {m["topic_metadata"]["name"]: m["topic_metadata"]["type_description_hash"]
              for m in content["yaml"]["topics_with_message_count"]}
    for channel in content["summary"].channels.values():
        typename = content["summary"].schemas[channel.schema_id].name
        pkg, _, name = typename.split("/")
        (desc,) = [s / pkg / "msg" / f"{name}.json" for s in shares if (s / pkg / "msg" / f"{name}.json").is_file()][:1]
        rihs = json.loads(desc.read_text())["type_hashes"][0]
        assert rihs["type_name"] == typename
        assert channel.metadata["topic_type_hash"] == rihs["hash_string"] == hashes[channel.topic], channel.topic
