"""The tracker's aided PRN selection reaches down to the Earth's limb (issue 12: the 300 s flight).

From a rocket hundreds of km up, the limb is far below the local horizon (17 deg at 300 km) and a
coning antenna sees satellites there; a mask on the local elevation missed them. The independent
check: the satellites whose line of sight clears the ellipsoid (``ray_min_altitude_m``).
"""
from __future__ import annotations

import numpy as np

from conftest import SMALL_BAG
from spin_att_nodes.earth.horizon import ray_min_altitude_m
from spin_att_nodes.gnss.ephemeris import EphemerisSet, satellite_state
from spin_att_nodes.gnss.frames import ecef_to_geodetic, enu_rotation
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import ephemeris_from_msg, ns_to_gps_s, receiver_state_from_msg
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.pipeline.tracker import TrackerConfig, TrackerStage


def test_aided_selection_is_every_satellite_above_the_earths_limb() -> None:
    stage = TrackerStage(TrackerConfig())
    ephs = []
    with BagReader(SMALL_BAG) as reader:
        for topic, _, t_ns, msg in reader.messages(["/gps/ephemeris", "/nav/receiver_state"]):
            if topic == "/gps/ephemeris":
                stage.on_message(topic, msg, t_ns)
                ephs.append(ephemeris_from_msg(msg))
            else:
                stage._states.append(receiver_state_from_msg(msg))
                t0 = ns_to_gps_s(stamp_ns(msg))  # the last state: inside the bracketing span
    t0 -= 1.0
    aid = stage._aiding(t0, 5.714e6, 130279)
    assert aid is not None
    pos = stage._receiver_at(t0)[0]  # type: ignore[index]
    eph_set = EphemerisSet(ephs)
    above_limb, below_horizon = set(), set()
    up = enu_rotation(*ecef_to_geodetic(pos)[:2])[2]
    for prn in eph_set.prns():
        sat = satellite_state(eph_set.select(prn, t0), np.array([t0 - 0.07]))[0][0]
        if ray_min_altitude_m(pos, sat) > 0.0:
            above_limb.add(prn)
            if (sat - pos) @ up / np.linalg.norm(sat - pos) < np.sin(np.radians(-5.0)):
                below_horizon.add(prn)
    assert set(aid) == above_limb
    assert below_horizon  # satellites more than 5 deg below the local horizon, and still selected
