"""io.typestore.header_float64_cdr (the simulator's many header + float64 messages, all at once)
against rosbags' serializer, message by message, for frame ids of every padding length."""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.io.typestore import deserialize, header_float64_cdr, msg_type, ros_header, serialize


def _vector3(v: np.ndarray) -> Any:
    return msg_type("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))


MAKERS: dict[str, tuple[int, Callable[[Any, np.ndarray], Any]]] = {
    "geometry_msgs/msg/QuaternionStamped": (4, lambda h, v: msg_type("geometry_msgs/msg/QuaternionStamped")(
        header=h, quaternion=msg_type("geometry_msgs/msg/Quaternion")(
            x=float(v[0]), y=float(v[1]), z=float(v[2]), w=float(v[3])))),
    "geometry_msgs/msg/Vector3Stamped": (3, lambda h, v: msg_type("geometry_msgs/msg/Vector3Stamped")(
        header=h, vector=_vector3(v))),
    "sensor_msgs/msg/MagneticField": (12, lambda h, v: msg_type("sensor_msgs/msg/MagneticField")(
        header=h, magnetic_field=_vector3(v), magnetic_field_covariance=v[3:].copy())),
}


@pytest.mark.parametrize("typename", sorted(MAKERS))
@pytest.mark.parametrize("frame_id", ["", "a", "eci", "body", "body_truth", "antenna_A12"])
def test_bytes_equal_rosbags_message_by_message(typename: str, frame_id: str) -> None:
    k, make = MAKERS[typename]
    rng = np.random.default_rng(len(frame_id) + k)
    t_ros_ns = np.concatenate([[0, 1_999_999_999, 2**31 * 1_000_000_000 - 1],
                               rng.integers(1_600_000_000, 1_800_000_000, 20) * 1_000_000_000
                               + rng.integers(0, 1_000_000_000, 20)]).astype(np.int64)
    values = rng.standard_normal((len(t_ros_ns), k)) * 10.0 ** rng.uniform(-9, 9, (len(t_ros_ns), k))
    values[0] = [-0.0, np.inf, np.nan, 5e-324, *values[0, 4:]][:k]
    got = header_float64_cdr(t_ros_ns, frame_id, values)
    assert len(got) == len(t_ros_ns)
    for t, v, data in zip(t_ros_ns, values, got, strict=True):
        assert data == serialize(make(ros_header(int(t), frame_id), v), typename)
        back = deserialize(data, typename)
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == divmod(int(t), 1_000_000_000)
        assert back.header.frame_id == frame_id
