"""The IGRF field of earth.magfield against a published value (NOAA NCEI calculator, IGRF-13).

The reference (tests/data/igrf/README.md) is the NCEI Geomagnetic Calculator's IGRF2020 field at
64 N, 147 W, 5 km, 2020-01-01: E 3833.1, N 12458.2, down 54700.0 nT (0.1 nT printed). ppigrf
ships IGRF-14, whose definitive 2020 model (DGRF2020) differs from IGRF-13's 2020 model by a few
nT, so the tolerance is 5 nT per component (1e-4 of the field); a frame, sign or unit error in
our ECEF/ECI rotation would be off by thousands.
"""
from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from spin_att_nodes.earth.magfield import field_ecef_t, field_eci_t
from spin_att_nodes.gnss.ephemeris import GPS_EPOCH
from spin_att_nodes.gnss.frames import ecef_to_eci, enu_rotation, geodetic_to_ecef

DATA = Path(__file__).resolve().parents[1] / "data" / "igrf" / "ncei_igrf2020_64N_147W_5km.csv"


def _reference() -> tuple[float, float, float, dt.datetime, np.ndarray]:
    row = np.loadtxt(DATA, delimiter=",", comments="#")
    year, lat, lon, h_km, east, north, down = row
    assert year == 2020.0
    return lat, lon, h_km, dt.datetime(2020, 1, 1), np.array([east, north, -down])


def test_igrf_matches_the_ncei_calculator() -> None:
    lat, lon, h_km, date, enu_ref_nt = _reference()
    lat_r, lon_r = np.radians(lat), np.radians(lon)
    r_ecef = geodetic_to_ecef(lat_r, lon_r, h_km * 1000.0)
    t_gps_s = (date - GPS_EPOCH).total_seconds()
    b_ecef = field_ecef_t(r_ecef[None], t_gps_s)[0]
    enu_nt = enu_rotation(lat_r, lon_r) @ b_ecef * 1e9
    np.testing.assert_allclose(enu_nt, enu_ref_nt, atol=5.0)


def test_igrf_in_eci_is_the_ecef_field_rotated() -> None:
    lat, lon, h_km, date, enu_ref_nt = _reference()
    lat_r, lon_r = np.radians(lat), np.radians(lon)
    r_ecef = geodetic_to_ecef(lat_r, lon_r, h_km * 1000.0)
    t_gps_s = (date - GPS_EPOCH).total_seconds()
    epoch = t_gps_s - 3600.0  # one hour of Earth rotation: 15 deg about z
    b_eci = field_eci_t(r_ecef[None], np.array([t_gps_s]), epoch)[0]
    b_ref_ecef = enu_rotation(lat_r, lon_r).T @ enu_ref_nt * 1e-9
    angle = 7.2921151467e-5 * 3600.0
    c, s = np.cos(angle), np.sin(angle)
    np.testing.assert_allclose(b_eci, np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ b_ref_ecef, atol=5e-9)
    np.testing.assert_allclose(b_eci, ecef_to_eci(b_ref_ecef, t_gps_s, epoch), atol=5e-9)
