"""Ballistic trajectory of the default launch: apogee, flight time, energy under point-mass gravity."""
from __future__ import annotations

import numpy as np

from spin_att_nodes.constants import MU_EARTH_M3_S2, OMEGA_EARTH_RAD_S
from spin_att_nodes.gnss.frames import ecef_to_geodetic, geodetic_to_ecef
from spin_att_nodes.sim.scenario import load_scenario
from spin_att_nodes.sim.trajectory import Trajectory


def test_default_launch_reaches_325_km_in_about_10_minutes() -> None:
    tr = Trajectory(load_scenario().launch)
    assert 315e3 < tr.apogee_m < 335e3
    assert 8.5 * 60 < tr.flight_time_s < 11 * 60
    # lands back on the ellipsoid
    assert abs(ecef_to_geodetic(tr.state_ecef([tr.flight_time_s])[0])[2][0]) < 2.0


def test_coast_conserves_specific_energy_and_starts_at_rest_on_the_pad() -> None:
    sc = load_scenario()
    tr = Trajectory(sc.launch)
    t = np.linspace(sc.launch.burn_time_s + 1.0, tr.flight_time_s - 1.0, 500)
    r, v = tr.state_launch_frame(t)
    energy = 0.5 * np.sum(v * v, axis=1) - MU_EARTH_M3_S2 / np.linalg.norm(r, axis=1)
    assert np.max(np.abs(energy / energy[0] - 1.0)) < 1e-9
    pad = geodetic_to_ecef(np.radians(sc.launch.latitude_deg), np.radians(sc.launch.longitude_deg), sc.launch.height_m)
    r0, v0 = tr.state_ecef([0.0])
    np.testing.assert_allclose(r0[0], pad, atol=1e-6)
    np.testing.assert_allclose(v0[0], 0.0, atol=1e-9)
    # inertial velocity on the pad is the Earth-rotation velocity
    _, vl = tr.state_launch_frame([0.0])
    np.testing.assert_allclose(vl[0], np.cross([0.0, 0.0, OMEGA_EARTH_RAD_S], pad), atol=1e-9)


def test_eci_and_ecef_states_agree() -> None:
    sc = load_scenario()
    tr = Trajectory(sc.launch)
    t = np.array([200.0, 230.0, 260.0])
    r_ecef, _ = tr.state_ecef(t)
    r_eci, _ = tr.state_eci(t, 200.0)
    # eci coincides with ecef at 200 s; later it is ecef rotated by +omega dt about z
    ang = OMEGA_EARTH_RAD_S * (t - 200.0)
    c, s = np.cos(ang), np.sin(ang)
    expected = np.stack([c * r_ecef[:, 0] - s * r_ecef[:, 1], s * r_ecef[:, 0] + c * r_ecef[:, 1], r_ecef[:, 2]], 1)
    np.testing.assert_allclose(r_eci, expected, atol=1e-6)
