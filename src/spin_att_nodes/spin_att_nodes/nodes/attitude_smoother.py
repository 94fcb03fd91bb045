"""The ``attitude_smoother`` node: :class:`spin_att_nodes.pipeline.smoother.SmootherStage` on ROS 2.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/gnss/diff_phase`` | spin_att_msgs/DiffPhase | in | single differences of the whole flight (Eq. 9) |
| ``/attitude/batch`` | spin_att_msgs/AttitudeBatch | in | batch solutions, to initialise the knots |
| ``/attitude/smoothed/solution`` | spin_att_msgs/SmoothedSolution | out | knots, global parameters, covariances, integers, quality |
| ``/attitude/smoothed/quaternion`` | geometry_msgs/QuaternionStamped | out | smoothed attitude, eci, one stream at ``output_rate_hz`` |
| ``/attitude/smoothed/angular_velocity`` | geometry_msgs/Vector3Stamped | out | smoothed body rate, body, same times |
| ``/attitude_smoother/end`` | spin_att_msgs/EndOfStream | out | end of stream |

Parameters: the fields of :class:`~spin_att_nodes.pipeline.smoother.SmootherConfig`.
"""
from __future__ import annotations

from spin_att_nodes.nodes.base import run_stage_node
from spin_att_nodes.pipeline.smoother import SmootherConfig, SmootherStage


def main(args: list[str] | None = None) -> int:
    """Console entry point ``attitude_smoother``."""
    return run_stage_node(SmootherStage, SmootherConfig, "attitude_smoother", args)
