"""Earth models shared by the simulator and the mag/HCI estimator: IGRF field and limb geometry."""
from __future__ import annotations

import numpy as np

from spin_att_nodes.constants import WGS84_A_M
from spin_att_nodes.earth.horizon import (
    earth_angular_radius_rad,
    geocentric_radius_m,
    limb_function_rad,
    nadir_angle_rad,
    ray_min_altitude_m,
    sign_changes,
)
from spin_att_nodes.earth.magfield import field_ecef_t, field_eci_t
from spin_att_nodes.gnss.frames import WGS84_B_M, enu_rotation, geodetic_to_ecef

T_2022_GPS_S = 1325030400.0  # 2022-01-01T01:00:00 GPS


def test_igrf_at_poker_flat_is_plausible_and_points_down() -> None:
    lat, lon = np.radians(65.12), np.radians(-147.48)
    b = field_ecef_t(geodetic_to_ecef(lat, lon, 200.0)[None, :], T_2022_GPS_S)[0]
    assert 55e-6 < np.linalg.norm(b) < 57.5e-6
    b_enu = enu_rotation(lat, lon) @ b
    inclination = np.degrees(np.arctan2(-b_enu[2], np.hypot(b_enu[0], b_enu[1])))
    assert 75.0 < inclination < 80.0  # steep, downward at auroral latitudes
    # weaker with altitude, roughly as (r0 / r)^3 for a dipole
    b_300 = field_ecef_t(geodetic_to_ecef(lat, lon, 300e3)[None, :], T_2022_GPS_S)[0]
    ratio = np.linalg.norm(b_300) / np.linalg.norm(b)
    assert abs(ratio - (6.36e6 / 6.66e6) ** 3) < 0.03


def test_eci_field_is_the_ecef_field_rotated() -> None:
    r = geodetic_to_ecef(np.radians([65.0, 66.0]), np.radians([-147.0, -146.0]), [250e3, 300e3])
    t = T_2022_GPS_S + np.array([0.0, 3600.0])
    b_eci = field_eci_t(r, t, T_2022_GPS_S)
    b_ecef = field_ecef_t(r, float(np.mean(t)))
    np.testing.assert_allclose(np.linalg.norm(b_eci, axis=1), np.linalg.norm(b_ecef, axis=1), rtol=1e-12)
    np.testing.assert_allclose(b_eci[0], b_ecef[0], atol=1e-15)
    ang = 7.2921151467e-5 * 3600.0
    rz = np.array([[np.cos(ang), -np.sin(ang), 0.0], [np.sin(ang), np.cos(ang), 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(b_eci[1], rz @ b_ecef[1], atol=1e-15)


def test_earth_angular_radius_and_geocentric_radius() -> None:
    assert np.isclose(geocentric_radius_m([7e6, 0.0, 0.0]), WGS84_A_M)
    assert np.isclose(geocentric_radius_m([0.0, 0.0, 7e6]), WGS84_B_M)
    r = np.array([WGS84_A_M + 300e3, 0.0, 0.0])
    assert np.isclose(earth_angular_radius_rad(r), np.arcsin(WGS84_A_M / (WGS84_A_M + 300e3)))
    assert np.isclose(earth_angular_radius_rad(r, 40e3), np.arcsin((WGS84_A_M + 40e3) / (WGS84_A_M + 300e3)))
    assert np.isclose(nadir_angle_rad([-1.0, 0.0, 0.0], r), 0.0)
    assert np.isclose(nadir_angle_rad([0.0, 1.0, 0.0], r), np.pi / 2)


def test_limb_crossings_of_a_rotating_boresight() -> None:
    # observer on the x axis; boresight turning in the x-y plane from nadir at 1 rad/s
    r = np.array([WGS84_A_M + 300e3, 0.0, 0.0])
    rho = earth_angular_radius_rad(r)
    t = np.linspace(0.0, 2.0 * np.pi, 20001)
    bore = np.stack([-np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    g = limb_function_rad(bore, np.broadcast_to(r, bore.shape))
    idx, falling = sign_changes(g)
    assert len(idx) == 2
    np.testing.assert_allclose(t[idx], [rho, 2.0 * np.pi - rho], atol=t[1])
    assert list(falling) == [False, True]  # leaves the Earth first, re-enters later


def test_ray_min_altitude_blocks_lines_through_the_earth() -> None:
    a = np.array([WGS84_A_M + 300e3, 0.0, 0.0])
    assert ray_min_altitude_m(a, [WGS84_A_M + 20e6, 0.0, 0.0]) > 299e3  # straight up
    assert ray_min_altitude_m(a, [-26e6, 0.0, 0.0]) < 0.0  # through the Earth
    tangent_far = a + 3e7 * np.array([0.0, 1.0, 0.0])
    assert np.isclose(ray_min_altitude_m(a, tangent_far), 300e3, atol=1.0)  # closest point: a itself
