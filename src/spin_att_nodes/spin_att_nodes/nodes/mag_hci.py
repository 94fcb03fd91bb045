"""The ``mag_hci`` node: :class:`spin_att_nodes.pipeline.mag_hci.MagHciStage` on ROS 2.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/mag/field`` | sensor_msgs/MagneticField | in | body-frame field, tesla |
| ``/hci/crossings`` | spin_att_msgs/HorizonCrossing | in | Earth-limb crossing times |
| ``/nav/receiver_state`` | spin_att_msgs/ReceiverState | in | rocket position |
| ``/attitude/mag_hci/batch`` | spin_att_msgs/AttitudeBatch | out | batch solution at the window middle, covariance, quality |
| ``/attitude/mag_hci/quaternion`` | geometry_msgs/QuaternionStamped | out | propagated attitude, eci, 20 Hz over each converged batch |
| ``/mag_hci/end`` | spin_att_msgs/EndOfStream | out | end of stream |

Parameters: the fields of :class:`~spin_att_nodes.pipeline.mag_hci.MagHciConfig`.
"""
from __future__ import annotations

from spin_att_nodes.nodes.base import run_stage_node
from spin_att_nodes.pipeline.mag_hci import MagHciConfig, MagHciStage


def main(args: list[str] | None = None) -> int:
    """Console entry point ``mag_hci``."""
    return run_stage_node(MagHciStage, MagHciConfig, "mag_hci", args)
