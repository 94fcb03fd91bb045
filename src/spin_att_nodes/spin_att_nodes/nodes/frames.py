"""The ``frames`` node: :class:`spin_att_nodes.pipeline.frames.FramesStage` on ROS 2.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/attitude/quaternion``, ``.../mag_hci/...``, ``.../joint/...``, ``.../smoothed/...``, ``/truth/attitude`` | QuaternionStamped | in | attitudes |
| ``/rf/bursts``, ``/hci/crossings`` | spin_att_msgs/RfBurst, HorizonCrossing | in | antenna positions, HCI boresight |
| ``/tf`` | tf2_msgs/TFMessage | out | ``eci -> body``, ``body_mag_hci``, ``body_joint``, ``body_smoothed``, ``body_truth`` |
| ``/tf_static`` | tf2_msgs/TFMessage | out | transient-local: ``body -> antenna_<id>``, ``body -> hci`` |
| ``/frames/end`` | spin_att_msgs/EndOfStream | out | end of stream |

Parameters: ``upstream`` (default: the producers of every input topic, ``attitude_joint``
included: run by hand without it, give ``upstream:=[replay, attitude, mag_hci, attitude_smoother]``).
"""
from __future__ import annotations

from spin_att_nodes.nodes.base import run_stage_node
from spin_att_nodes.pipeline.frames import FramesConfig, FramesStage


def main(args: list[str] | None = None) -> int:
    """Console entry point ``frames``."""
    return run_stage_node(FramesStage, FramesConfig, "frames", args)
