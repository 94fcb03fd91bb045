"""WGS-84 geodetic, ECEF, local ENU and the project's ECI frame.

``eci`` is the inertial frame that coincides with WGS-84 ECEF at ``eci_epoch_gps_s``
(docs/architecture.md): ``r_eci = Rz(+OMEGA_E (t - t_epoch)) r_ecef`` with
``Rz(a) = [[c, -s, 0], [s, c, 0], [0, 0, 1]]``. Precession, nutation and polar motion over a
flight of minutes are far below the attitude errors of interest and are not modelled.
All functions broadcast over leading axes; vectors are the last axis (size 3).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.constants import OMEGA_EARTH_RAD_S, WGS84_A_M, WGS84_F

WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
"""WGS-84 semi-minor axis, m."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""WGS-84 first eccentricity squared."""
_EP2 = WGS84_E2 / (1.0 - WGS84_E2)


def geodetic_to_ecef(lat_rad: ArrayLike, lon_rad: ArrayLike, h_m: ArrayLike) -> NDArray[np.float64]:
    """Geodetic latitude, longitude (rad) and ellipsoidal height (m) to ECEF (m), shape (..., 3)."""
    lat, lon, h = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (lat_rad, lon_rad, h_m)))
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    n_m = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat**2)
    x = (n_m + h) * cos_lat * np.cos(lon)
    y = (n_m + h) * cos_lat * np.sin(lon)
    z = (n_m * (1.0 - WGS84_E2) + h) * sin_lat
    return np.stack([x, y, z], axis=-1)


def ecef_to_geodetic(
    r_ecef_m: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """ECEF (m, shape (..., 3)) to geodetic (lat_rad, lon_rad, h_m).

    Bowring's parametric-latitude iteration; three passes reach < 1e-12 rad (sub-micrometre) from
    the Earth's surface to GPS altitude.
    """
    r = np.asarray(r_ecef_m, dtype=float)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    beta = np.arctan2(z, (1.0 - WGS84_F) * p)
    for _ in range(3):
        lat = np.arctan2(
            z + _EP2 * WGS84_B_M * np.sin(beta) ** 3,
            p - WGS84_E2 * WGS84_A_M * np.cos(beta) ** 3,
        )
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    n_m = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat**2)
    # h from the projection onto the normal: well conditioned at all latitudes.
    h = p * cos_lat + z * sin_lat - WGS84_A_M**2 / n_m
    return lat, lon, h


def _rotate_z(v: NDArray[np.float64], angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rz(angle) v with Rz(a) = [[c, -s, 0], [s, c, 0], [0, 0, 1]], broadcast."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    x2, y2, z2 = np.broadcast_arrays(c * x - s * y, s * x + c * y, z)
    return np.stack([x2, y2, z2], axis=-1)


def _earth_angle_rad(t_gps_s: ArrayLike, eci_epoch_gps_s: float) -> NDArray[np.float64]:
    return OMEGA_EARTH_RAD_S * (np.asarray(t_gps_s, dtype=float) - float(eci_epoch_gps_s))


def ecef_to_eci(r_ecef_m: ArrayLike, t_gps_s: ArrayLike, eci_epoch_gps_s: float) -> NDArray[np.float64]:
    """ECEF position (m) at GPS time ``t_gps_s`` into the ECI frame frozen at ``eci_epoch_gps_s``."""
    return _rotate_z(np.asarray(r_ecef_m, dtype=float), _earth_angle_rad(t_gps_s, eci_epoch_gps_s))


def eci_to_ecef(r_eci_m: ArrayLike, t_gps_s: ArrayLike, eci_epoch_gps_s: float) -> NDArray[np.float64]:
    """Inverse of :func:`ecef_to_eci` (also valid for any vector, e.g. a line of sight)."""
    return _rotate_z(np.asarray(r_eci_m, dtype=float), -_earth_angle_rad(t_gps_s, eci_epoch_gps_s))


def eci_epoch_change_quaternion(from_epoch_gps_s: float, to_epoch_gps_s: float) -> NDArray[np.float64]:
    """[x, y, z, w] of the rotation from eci of one epoch to eci of another.

    Both frames coincide with ECEF at their own epoch, so ``r_to = Rz(OMEGA_E (from - to)) r_from``
    for any vector. A body orientation ``q`` in eci(from) is
    ``quaternion.multiply(result, q)`` in eci(to).
    """
    half = 0.5 * OMEGA_EARTH_RAD_S * (float(from_epoch_gps_s) - float(to_epoch_gps_s))
    return np.array([0.0, 0.0, np.sin(half), np.cos(half)])


def ecef_to_eci_velocity(
    r_ecef_m: ArrayLike, v_ecef_m_s: ArrayLike, t_gps_s: ArrayLike, eci_epoch_gps_s: float
) -> NDArray[np.float64]:
    """Inertial velocity in ECI: ``Rz(OMEGA_E dt) (v_ecef + omega x r_ecef)``, m/s."""
    r = np.asarray(r_ecef_m, dtype=float)
    v = np.asarray(v_ecef_m_s, dtype=float)
    omega_cross_r = np.stack(
        np.broadcast_arrays(-OMEGA_EARTH_RAD_S * r[..., 1], OMEGA_EARTH_RAD_S * r[..., 0], 0.0 * r[..., 2]),
        axis=-1,
    )
    return _rotate_z(v + omega_cross_r, _earth_angle_rad(t_gps_s, eci_epoch_gps_s))


def enu_rotation(lat_rad: ArrayLike, lon_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotation ECEF -> local ENU, shape (..., 3, 3): rows are the east, north, up unit vectors."""
    lat = np.asarray(lat_rad, dtype=float)
    lon = np.asarray(lon_rad, dtype=float)
    lat, lon = np.broadcast_arrays(lat, lon)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(lat)
    east = np.stack([-so, co, zero], axis=-1)
    north = np.stack([-sl * co, -sl * so, cl], axis=-1)
    up = np.stack([cl * co, cl * so, sl], axis=-1)
    return np.stack([east, north, up], axis=-2)
