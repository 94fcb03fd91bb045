"""WGS-84 geodetic/ECEF, the project's ECI frame, and ENU."""
from __future__ import annotations

import numpy as np

from spin_att_nodes.constants import OMEGA_EARTH_RAD_S, WGS84_A_M, WGS84_F
from spin_att_nodes.gnss.frames import (
    ecef_to_eci,
    ecef_to_eci_velocity,
    ecef_to_geodetic,
    eci_epoch_change_quaternion,
    eci_to_ecef,
    enu_rotation,
    geodetic_to_ecef,
)

B_M = WGS84_A_M * (1 - WGS84_F)


def test_known_points() -> None:
    np.testing.assert_allclose(geodetic_to_ecef(0.0, 0.0, 0.0), [WGS84_A_M, 0, 0], atol=1e-9)
    np.testing.assert_allclose(geodetic_to_ecef(np.pi / 2, 0.0, 100.0), [0, 0, B_M + 100.0], atol=1e-6)
    np.testing.assert_allclose(geodetic_to_ecef(0.0, np.pi / 2, -50.0), [0, WGS84_A_M - 50.0, 0], atol=1e-6)
    # Poker Flat (65.12 N, 147.48 W, h 0): the normal's z-intercept is -N e^2 sin(lat) (independent form).
    lat = np.radians(65.12)
    e2 = WGS84_F * (2 - WGS84_F)
    n_m = WGS84_A_M / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    r = geodetic_to_ecef(lat, np.radians(-147.48), 0.0)
    assert abs(np.hypot(r[0], r[1]) - n_m * np.cos(lat)) < 1e-6
    assert abs(r[2] - n_m * (1 - e2) * np.sin(lat)) < 1e-6


def test_geodetic_round_trip() -> None:
    rng = np.random.default_rng(7)
    lat = np.concatenate([rng.uniform(-np.pi / 2, np.pi / 2, 2000), [np.pi / 2, -np.pi / 2, 0.0]])
    lon = rng.uniform(-np.pi, np.pi, lat.size)
    h = np.concatenate([rng.uniform(-5e3, 2.1e7, 2000), [0.0, 1e3, 3.25e5]])
    lat2, lon2, h2 = ecef_to_geodetic(geodetic_to_ecef(lat, lon, h))
    assert np.max(np.abs(lat2 - lat)) < 1e-11
    pole = np.abs(lat) > np.pi / 2 - 1e-9
    assert np.max(np.abs(np.angle(np.exp(1j * (lon2 - lon)))[~pole])) < 1e-12
    assert np.max(np.abs(h2 - h)) < 1e-5


def test_eci_equals_ecef_at_epoch_and_rotates_east() -> None:
    r = geodetic_to_ecef(0.3, 1.1, 500.0)
    np.testing.assert_array_equal(ecef_to_eci(r, 123.0, 123.0), r)
    quarter_s = (np.pi / 2) / OMEGA_EARTH_RAD_S
    # A point on the ECEF x axis is carried eastward: a quarter turn later it lies on ECI +y.
    np.testing.assert_allclose(ecef_to_eci([WGS84_A_M, 0, 0], 10.0 + quarter_s, 10.0), [0, WGS84_A_M, 0], atol=1e-6)
    # One turn at the WGS-84 rate (2 pi / 7.2921151467e-5 = 86164.0989 s) brings the frames back together.
    np.testing.assert_allclose(ecef_to_eci(r, 86164.0989, 0.0), r, atol=0.05)


def test_eci_inverse_and_broadcast() -> None:
    rng = np.random.default_rng(1)
    r = rng.normal(size=(5, 3)) * 7e6
    t = np.linspace(0, 600, 5)
    back = eci_to_ecef(ecef_to_eci(r, t, 0.0), t, 0.0)
    np.testing.assert_allclose(back, r, rtol=0, atol=1e-8)
    many = ecef_to_eci(r[0], t, 0.0)  # one vector, many times
    assert many.shape == (5, 3)
    np.testing.assert_allclose(many[3], ecef_to_eci(r[0], t[3], 0.0))


def test_inertial_velocity_of_a_ground_point() -> None:
    """A point fixed on the equator moves at omega*a = 465.1 m/s eastward in inertial space."""
    v = ecef_to_eci_velocity([WGS84_A_M, 0, 0], [0, 0, 0], 0.0, 0.0)
    np.testing.assert_allclose(v, [0, OMEGA_EARTH_RAD_S * WGS84_A_M, 0], atol=1e-9)
    assert abs(v[1] - 465.10) < 0.01
    # And it equals the time derivative of ecef_to_eci by central difference.
    r0, v0 = np.array([4e6, -3e6, 4e6]), np.array([100.0, 2000.0, -50.0])
    dt = 1e-3
    pos = lambda t: ecef_to_eci(r0 + v0 * t, 30.0 + t, 0.0)
    np.testing.assert_allclose(ecef_to_eci_velocity(r0, v0, 30.0, 0.0), (pos(dt) - pos(-dt)) / (2 * dt), atol=1e-5)


def test_enu_rotation() -> None:
    lat, lon = np.radians(65.12), np.radians(-147.48)
    rot = enu_rotation(lat, lon)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(rot) > 0
    base = geodetic_to_ecef(lat, lon, 0.0)
    up = geodetic_to_ecef(lat, lon, 1.0) - base
    north = geodetic_to_ecef(lat + 1e-7, lon, 0.0) - base
    east = geodetic_to_ecef(lat, lon + 1e-7, 0.0) - base
    for row, d in zip(rot, (east, north, up), strict=True):
        np.testing.assert_allclose(row, d / np.linalg.norm(d), atol=1e-6)
    assert enu_rotation(np.zeros(4), np.zeros(4)).shape == (4, 3, 3)


def test_eci_epoch_change_maps_one_epochs_eci_onto_anothers() -> None:
    from spin_att_nodes.attitude import quaternion as quat

    rng = np.random.default_rng(3)
    v_ecef = rng.standard_normal((5, 3))
    t_s, e1, e2 = 1000.0, 400.0, 1300.0
    q = eci_epoch_change_quaternion(e1, e2)
    r1, r2 = ecef_to_eci(v_ecef, t_s, e1), ecef_to_eci(v_ecef, t_s, e2)
    np.testing.assert_allclose(r1 @ quat.rotation_matrix(q).T, r2, atol=1e-12)
    # a body orientation: the same body vector lands on the same inertial direction
    q_body_e1 = quat.random_uniform(rng)
    b = np.array([0.3, -0.2, 0.9])
    in_e1 = quat.rotate_body_to_eci(q_body_e1, b)
    in_e2 = quat.rotate_body_to_eci(quat.multiply(q, q_body_e1), b)
    np.testing.assert_allclose(in_e2, ecef_to_eci(eci_to_ecef(in_e1, t_s, e1), t_s, e2), atol=1e-12)
    np.testing.assert_allclose(np.degrees(2 * np.arcsin(abs(q[2]))), np.degrees(OMEGA_EARTH_RAD_S * 900.0), rtol=1e-12)
