"""The ``attitude`` node: :class:`spin_att_nodes.pipeline.attitude.AttitudeStage` on ROS 2.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/gnss/diff_phase`` | spin_att_msgs/DiffPhase | in | single differences (Eq. 9) |
| ``/attitude/batch`` | spin_att_msgs/AttitudeBatch | out | batch solution at each epoch t0 with covariance and integers |
| ``/attitude/quaternion`` | geometry_msgs/QuaternionStamped | out | propagated attitude, eci, 20 Hz over each converged batch |
| ``/attitude/angular_velocity`` | geometry_msgs/Vector3Stamped | out | propagated body rate, body, same times |
| ``/attitude/end`` | spin_att_msgs/EndOfStream | out | end of stream |

Parameters: the fields of :class:`~spin_att_nodes.pipeline.attitude.AttitudeConfig`.
"""
from __future__ import annotations

from spin_att_nodes.nodes.base import run_stage_node
from spin_att_nodes.pipeline.attitude import AttitudeConfig, AttitudeStage


def main(args: list[str] | None = None) -> int:
    """Console entry point ``attitude``."""
    return run_stage_node(AttitudeStage, AttitudeConfig, "attitude", args)
