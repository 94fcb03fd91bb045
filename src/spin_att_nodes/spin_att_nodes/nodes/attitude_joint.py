"""The ``attitude_joint`` node: :class:`spin_att_nodes.pipeline.mag_hci.JointAttitudeStage` on ROS 2.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/gnss/diff_phase`` | spin_att_msgs/DiffPhase | in | single differences (Eq. 9) |
| ``/mag/field``, ``/hci/crossings``, ``/nav/receiver_state`` | as ``mag_hci`` | in | extra measurement rows |
| ``/attitude/joint/batch`` | spin_att_msgs/AttitudeBatch | out | joint GPS + magnetometer + HCI batch solution |
| ``/attitude/joint/quaternion`` | geometry_msgs/QuaternionStamped | out | propagated attitude, eci, 20 Hz |
| ``/attitude/joint/angular_velocity`` | geometry_msgs/Vector3Stamped | out | propagated body rate, body, same times |
| ``/attitude_joint/end`` | spin_att_msgs/EndOfStream | out | end of stream |

Parameters: the fields of :class:`~spin_att_nodes.pipeline.mag_hci.JointAttitudeConfig`.
"""
from __future__ import annotations

from spin_att_nodes.nodes.base import run_stage_node
from spin_att_nodes.pipeline.mag_hci import JointAttitudeConfig, JointAttitudeStage


def main(args: list[str] | None = None) -> int:
    """Console entry point ``attitude_joint``."""
    return run_stage_node(JointAttitudeStage, JointAttitudeConfig, "attitude_joint", args)
