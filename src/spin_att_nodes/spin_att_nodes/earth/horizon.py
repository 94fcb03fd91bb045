"""Earth-limb geometry: angular radius of the Earth disc, limb crossings, Earth blockage of a LOS.

The Earth is a sphere whose radius is the WGS-84 geocentric radius below the observer plus a
horizon altitude (an infrared horizon sensor sees the CO2 layer about 40 km up). A body-fixed
boresight ``u`` is inside the Earth disc when its nadir angle ``acos(u . (-r/|r|))`` is below the
angular radius ``rho = asin(R / |r|)`` (Wertz 1978, Sec. 4.2).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.constants import WGS84_A_M
from spin_att_nodes.gnss.frames import WGS84_B_M

Array = NDArray[np.float64]


def geocentric_radius_m(r_m: ArrayLike) -> Array:
    """WGS-84 ellipsoid radius below position ``r`` (ECEF or ECI, z = polar axis), m."""
    r = np.asarray(r_m, dtype=float)
    norm = np.linalg.norm(r, axis=-1)
    sin2 = (r[..., 2] / np.where(norm > 0.0, norm, 1.0)) ** 2  # the centre itself: equatorial radius
    # r_ell = a b / sqrt(b^2 cos^2 + a^2 sin^2) at geocentric latitude
    return WGS84_A_M * WGS84_B_M / np.sqrt(WGS84_B_M**2 * (1.0 - sin2) + WGS84_A_M**2 * sin2)


def earth_angular_radius_rad(r_m: ArrayLike, horizon_altitude_m: ArrayLike = 0.0) -> Array:
    """Angular radius of the Earth disc (plus ``horizon_altitude_m``, one or one per position) seen from ``r``, rad."""
    r = np.asarray(r_m, dtype=float)
    radius = geocentric_radius_m(r) + np.asarray(horizon_altitude_m, dtype=float)
    return np.arcsin(np.clip(radius / np.linalg.norm(r, axis=-1), -1.0, 1.0))


def azimuth_rad(direction: ArrayLike, r_m: ArrayLike) -> Array:
    """Azimuth of ``direction`` in the local horizontal frame at ``r`` (same frame, z = polar axis:
    east ``z x up``, north ``up x east``), clockwise from north, rad."""
    u = np.asarray(direction, dtype=float)
    r = np.asarray(r_m, dtype=float)
    up = r / np.linalg.norm(r, axis=-1, keepdims=True)
    east = np.cross([0.0, 0.0, 1.0], up)
    east /= np.linalg.norm(east, axis=-1, keepdims=True)
    north = np.cross(up, east)
    return np.arctan2(np.sum(u * east, axis=-1), np.sum(u * north, axis=-1))


def nadir_angle_rad(boresight: ArrayLike, r_m: ArrayLike) -> Array:
    """Angle between unit vector ``boresight`` and the nadir ``-r/|r|`` (same frame), rad."""
    u = np.asarray(boresight, dtype=float)
    r = np.asarray(r_m, dtype=float)
    cos = -np.sum(u * r, axis=-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(r, axis=-1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def limb_function_rad(boresight: ArrayLike, r_m: ArrayLike, horizon_altitude_m: ArrayLike = 0.0) -> Array:
    """``nadir angle - Earth angular radius``: negative while the boresight sees the Earth, rad."""
    return nadir_angle_rad(boresight, r_m) - earth_angular_radius_rad(r_m, horizon_altitude_m)


def sign_changes(g: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Indices ``i`` where ``g`` changes sign between samples i and i+1, and whether it goes
    positive -> negative there (space -> Earth for :func:`limb_function_rad`)."""
    g = np.asarray(g, dtype=float)
    idx = np.nonzero(np.signbit(g[:-1]) != np.signbit(g[1:]))[0]
    return idx, g[idx] >= 0.0


def ray_min_altitude_m(r_from_m: ArrayLike, r_to_m: ArrayLike) -> Array:
    """Smallest height above the local ellipsoid radius reached by the segment from ``r_from`` to
    ``r_to`` (e.g. rocket to GPS satellite), m; negative when the Earth blocks the line of sight."""
    a = np.asarray(r_from_m, dtype=float)
    b = np.asarray(r_to_m, dtype=float)
    d = b - a
    s = np.clip(-np.sum(a * d, axis=-1) / np.sum(d * d, axis=-1), 0.0, 1.0)
    closest = a + s[..., None] * d
    return np.linalg.norm(closest, axis=-1) - geocentric_radius_m(closest)
