"""The ``diff_phase`` node: :class:`spin_att_nodes.pipeline.diff_phase.DiffPhaseStage` on ROS 2.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/gnss/tracks`` | spin_att_msgs/SatTrack | in | smoothed tracks per burst, antenna, PRN |
| ``/gps/ephemeris`` | spin_att_msgs/GpsEphemeris | in | broadcast orbits (transient local) |
| ``/nav/receiver_state`` | spin_att_msgs/ReceiverState | in | secondary receiver position |
| ``/gnss/diff_phase`` | spin_att_msgs/DiffPhase | out | single differences, one per burst and PRN |
| ``/diff_phase/end`` | spin_att_msgs/EndOfStream | out | end of stream |

Parameters: the fields of :class:`~spin_att_nodes.pipeline.diff_phase.DiffPhaseConfig`.
"""
from __future__ import annotations

from spin_att_nodes.nodes.base import run_stage_node
from spin_att_nodes.pipeline.diff_phase import DiffPhaseConfig, DiffPhaseStage


def main(args: list[str] | None = None) -> int:
    """Console entry point ``diff_phase``."""
    return run_stage_node(DiffPhaseStage, DiffPhaseConfig, "diff_phase", args)
