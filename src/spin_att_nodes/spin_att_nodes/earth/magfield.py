"""Geomagnetic field from the IGRF model (:mod:`.igrf`), in ECEF and ECI, tesla.

The IGRF synthesis gives the field in geocentric spherical components (radial, south, east) at
the position's geocentric radius, colatitude and longitude; this module rotates them into
WGS-84 ECEF and into the project's ECI frame (:mod:`spin_att_nodes.gnss.frames`).
The IGRF date is taken from GPS time without the GPS-UTC leap-second offset: the secular
variation over those seconds is far below a picotesla.

Until a520820 the field came from ``ppigrf`` through geodetic coordinates (its geodetic to
geocentric conversion and back, an 8th-order series) at 0.03-0.07 s per call (pandas
interpolation of the coefficients); the direct geocentric path is the same field to ~1e-12
relative (``tests/earth/test_igrf_synthesis.py``).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.earth.igrf import field_geocentric_nt, igrf14
from spin_att_nodes.gnss.frames import ecef_to_eci

NT_TO_T = 1e-9


def field_ecef_t(r_ecef_m: ArrayLike, t_gps_s: float) -> NDArray[np.float64]:
    """IGRF main field at ECEF positions (m, shape (N, 3)) at one epoch: ECEF components, tesla."""
    r = np.atleast_2d(np.asarray(r_ecef_m, dtype=float))
    x, y, z = r[:, 0], r[:, 1], r[:, 2]
    rho = np.hypot(x, y)
    theta, phi = np.arctan2(rho, z), np.arctan2(y, x)
    b_r, b_theta, b_phi = field_geocentric_nt(np.hypot(rho, z) / 1000.0, theta, phi, igrf14(), float(t_gps_s))
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    # unit vectors in ECEF: r = (st cp, st sp, ct), theta = (ct cp, ct sp, -st), phi = (-sp, cp, 0)
    b = np.stack([b_r * st * cp + b_theta * ct * cp - b_phi * sp,
                  b_r * st * sp + b_theta * ct * sp + b_phi * cp,
                  b_r * ct - b_theta * st], axis=-1)
    return b * NT_TO_T


def field_eci_t(
    r_ecef_m: ArrayLike, t_gps_s: ArrayLike, eci_epoch_gps_s: float
) -> NDArray[np.float64]:
    """IGRF field at ECEF positions and GPS times (one per position), ECI components, tesla.

    The coefficients are evaluated at the mean of ``t_gps_s`` (a flight of minutes).
    """
    t = np.atleast_1d(np.asarray(t_gps_s, dtype=float))
    b_ecef = field_ecef_t(r_ecef_m, float(np.mean(t)))
    return ecef_to_eci(b_ecef, t, eci_epoch_gps_s)
