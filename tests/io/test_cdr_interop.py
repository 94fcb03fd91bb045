"""rosbags CDR <-> rclpy CDR, both ways, for every spin_att_msgs type and the standard graph types."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.io.samplebag import field_differences, random_message
from spin_att_nodes.io.typestore import deserialize, serialize, typestore

pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message

from spin_att_nodes.nodes.topics import ros_type

TYPES = [
    *sorted(t for t in typestore().types if t.startswith("spin_att_msgs/")),
    "sensor_msgs/msg/MagneticField",
    "geometry_msgs/msg/QuaternionStamped",
    "geometry_msgs/msg/Vector3Stamped",
    "std_msgs/msg/Float64",
    "rosgraph_msgs/msg/Clock",
]


@pytest.mark.parametrize("typename", TYPES)
@pytest.mark.parametrize("seq_len", [0, 5])
def test_rosbags_bytes_decode_in_rclpy_and_back(typename: str, seq_len: int) -> None:
    rng = np.random.default_rng(11 + seq_len)
    msg = random_message(typename, rng, seq_len=seq_len)
    ours = serialize(msg, typename)
    theirs = deserialize_message(ours, ros_type(typename))
    assert field_differences(theirs, msg, typename) == []
    back = deserialize(serialize_message(theirs), typename)
    assert field_differences(back, msg, typename) == []


def test_rclpy_built_message_decodes_in_rosbags() -> None:
    cls = ros_type("spin_att_msgs/msg/SatTrack")
    msg = cls()
    msg.header.stamp.sec = 1_400_000_000
    msg.header.stamp.nanosec = 123
    msg.header.frame_id = "A"
    msg.antenna_id = "A"
    msg.prn = 7
    msg.status = cls.STATUS_WEAK
    msg.status_reason = "below threshold"
    msg.doppler_hz = [1.5, -2.25, 3.0]
    msg.data_bits = [1, -1]
    got = deserialize(serialize_message(msg), "spin_att_msgs/msg/SatTrack")
    assert (got.header.stamp.sec, got.header.stamp.nanosec, got.header.frame_id) == (1_400_000_000, 123, "A")
    assert (got.antenna_id, got.prn, got.status, got.status_reason) == ("A", 7, 1, "below threshold")
    assert got.doppler_hz.tolist() == [1.5, -2.25, 3.0]
    assert got.data_bits.tolist() == [1, -1]
    assert got.carrier_phase_cycles.size == 0


def test_truncated_cdr_is_a_serde_error() -> None:
    from rosbags.serde import SerdeError

    data = serialize(random_message("spin_att_msgs/msg/DiffPhase", np.random.default_rng(2), 5), "spin_att_msgs/msg/DiffPhase")
    with pytest.raises(SerdeError, match="DiffPhase: cannot deserialize"):
        deserialize(data[: len(data) // 2], "spin_att_msgs/msg/DiffPhase")
    with pytest.raises(SerdeError, match="encapsulation"):
        deserialize(b"\x07\x00\x00\x00" + data[4:], "spin_att_msgs/msg/DiffPhase")


@pytest.mark.parametrize("typename", TYPES)
def test_serialized_length_is_padded_like_dds(typename: str) -> None:
    rng = np.random.default_rng(4)
    for seq_len in range(4):
        msg = random_message(typename, rng, seq_len=seq_len)
        data = serialize(msg, typename)
        assert len(data) % 4 == 0
        assert len(data) - len(bytes(typestore().serialize_cdr(msg, typename))) < 4
        assert field_differences(deserialize(data, typename), msg, typename) == []


@pytest.mark.parametrize("frame_id", ["", "/rf/bursts", "/gps/ephemeris", "/attitude/mag_hci/quaternion", "é"])
@pytest.mark.parametrize("t_ros_ns", [0, 1_700_000_000_123_456_789, -1_500_000_001])
def test_packed_header_is_the_serialized_one_and_reads_back(frame_id: str, t_ros_ns: int) -> None:
    """The hand-packed Header (header_cdr) is byte for byte the typestore's and rclpy decodes it."""
    from spin_att_nodes.io.typestore import HEADER_TYPE, header_cdr, ros_header

    packed = header_cdr(t_ros_ns, frame_id)
    assert packed == serialize(ros_header(t_ros_ns, frame_id), HEADER_TYPE)
    theirs = deserialize_message(packed, ros_type(HEADER_TYPE))
    assert (theirs.frame_id, theirs.stamp.sec * 1_000_000_000 + theirs.stamp.nanosec) == (frame_id, t_ros_ns)
