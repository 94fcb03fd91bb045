"""pipeline/frames.py: attitude messages -> /tf, mountings -> /tf_static (once each)."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.typestore import header, msg_type, ros_stamp_ns
from spin_att_nodes.pipeline.frames import FramesStage, rotation_from_x


@pytest.mark.parametrize("d", [[0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0.3, -0.4, 0.5], [-1, 1e-13, 0]])
def test_rotation_from_x_turns_x_onto_the_direction(d: list[float]) -> None:
    q = rotation_from_x(np.array(d, dtype=float))
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-15)
    np.testing.assert_allclose(quat.rotate_body_to_eci(q, np.array([1.0, 0, 0])), np.array(d) / np.linalg.norm(d),
                               atol=1e-12)


def test_one_transform_per_attitude_message_and_statics_once() -> None:
    stage = FramesStage()
    qs = msg_type("geometry_msgs/msg/QuaternionStamped")
    q = msg_type("geometry_msgs/msg/Quaternion")(x=0.1, y=0.2, z=0.3, w=np.sqrt(1 - 0.14))
    t_gps = 1_325_030_400 * 10**9
    (out,) = stage.on_message("/attitude/mag_hci/quaternion", qs(header=header(t_gps, "eci"), quaternion=q), 0)
    (tf,) = out.msg.transforms
    assert (out.topic, tf.header.frame_id, tf.child_frame_id) == ("/tf", "eci", "body_mag_hci")
    assert out.log_time_ns == ros_stamp_ns(tf) == t_gps + (315_964_800 - 18) * 10**9
    assert (tf.transform.rotation.x, tf.transform.rotation.w) == (q.x, q.w)
    hci = msg_type("spin_att_msgs/msg/HorizonCrossing")(header=header(t_gps, "body"), sensor_id=0, edge=0,
                                                          boresight_body=[0.0, 1.0, 0.0], timing_sigma_s=1e-3)
    (static,) = stage.on_message("/hci/crossings", hci, 0)
    assert static.topic == "/tf_static" and [t.child_frame_id for t in static.msg.transforms] == ["hci"]
    assert stage.on_message("/hci/crossings", hci, 0) == []  # a mounting is published once
    assert stage.on_message("/mag/field", hci, 0) == [] and stage.finish() == []
