"""Geomagnetic field from the IGRF model (via ``ppigrf``, offline), in ECEF and ECI, tesla.

``ppigrf.igrf`` works in geodetic east/north/up components (nT); this module rotates them into
WGS-84 ECEF and into the project's ECI frame (:mod:`spin_att_nodes.gnss.frames`).
The IGRF date is taken from GPS time without the GPS-UTC leap-second offset: the secular
variation over those seconds is far below a picotesla.

``ppigrf`` reads and parses its coefficient file (``IGRF14.shc``, into pandas frames) on every
call, 0.2-0.3 s each; :func:`_ppigrf` makes that reader remember the frames it has read (the
model is evaluated from copies, so the remembered frames never change): the same field, bit for
bit, from one read per process.
"""
from __future__ import annotations

import datetime as dt
from functools import lru_cache
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.gnss.frames import ecef_to_eci, ecef_to_geodetic, enu_rotation

GPS_EPOCH = dt.datetime(1980, 1, 6)
NT_TO_T = 1e-9


def gps_s_to_datetime(t_gps_s: float) -> dt.datetime:
    """GPS seconds since 1980-01-06 as a naive datetime in the GPS time scale."""
    return GPS_EPOCH + dt.timedelta(seconds=float(t_gps_s))


@lru_cache(maxsize=1)
def _ppigrf() -> ModuleType:
    """``ppigrf``, its coefficient-file reader cached (module docstring). Imported here, not at
    module level: it imports pandas (0.8 s of every start-up)."""
    import ppigrf
    import ppigrf.ppigrf as impl

    impl.read_shc = lru_cache(maxsize=4)(impl.read_shc)  # igrf_gc looks it up on every call
    return ppigrf


def field_ecef_t(r_ecef_m: ArrayLike, t_gps_s: float) -> NDArray[np.float64]:
    """IGRF main field at ECEF positions (m, shape (N, 3)) at one epoch: ECEF components, tesla."""
    ppigrf = _ppigrf()
    r = np.atleast_2d(np.asarray(r_ecef_m, dtype=float))
    lat, lon, h = ecef_to_geodetic(r)
    b_e, b_n, b_u = ppigrf.igrf(np.degrees(lon), np.degrees(lat), h / 1000.0, gps_s_to_datetime(t_gps_s))
    b_enu = np.stack([b_e[0], b_n[0], b_u[0]], axis=-1) * NT_TO_T
    # ENU -> ECEF is the transpose of enu_rotation (rows = E, N, U unit vectors in ECEF).
    return np.einsum("nji,nj->ni", enu_rotation(lat, lon), b_enu)


def field_eci_t(
    r_ecef_m: ArrayLike, t_gps_s: ArrayLike, eci_epoch_gps_s: float
) -> NDArray[np.float64]:
    """IGRF field at ECEF positions and GPS times (one per position), ECI components, tesla.

    The coefficients are evaluated at the mean of ``t_gps_s`` (a flight of minutes).
    """
    t = np.atleast_1d(np.asarray(t_gps_s, dtype=float))
    b_ecef = field_ecef_t(r_ecef_m, float(np.mean(t)))
    return ecef_to_eci(b_ecef, t, eci_epoch_gps_s)
