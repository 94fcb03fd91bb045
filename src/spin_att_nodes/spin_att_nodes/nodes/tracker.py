"""The ``tracker`` node: :class:`spin_att_nodes.pipeline.tracker.TrackerStage` on ROS 2.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/rf/bursts`` | spin_att_msgs/RfBurst | in | raw samples of every antenna, one burst |
| ``/gps/ephemeris`` | spin_att_msgs/GpsEphemeris | in | broadcast orbits (transient local), aiding |
| ``/nav/receiver_state`` | spin_att_msgs/ReceiverState | in | secondary receiver state, aiding |
| ``/gnss/tracks`` | spin_att_msgs/SatTrack | out | smoothed tracks, one per burst, antenna and PRN considered |
| ``/tracker/end`` | spin_att_msgs/EndOfStream | out | end of stream |

Parameters: the fields of :class:`~spin_att_nodes.pipeline.tracker.TrackerConfig`.
"""
from __future__ import annotations

from spin_att_nodes.nodes.base import run_stage_node
from spin_att_nodes.pipeline.tracker import TrackerConfig, TrackerStage


def main(args: list[str] | None = None) -> int:
    """Console entry point ``tracker``."""
    return run_stage_node(TrackerStage, TrackerConfig, "tracker", args)
