"""The IGRF synthesis of earth/igrf.py and earth/magfield.py against ppigrf (the implementation
they replaced) and against the Legendre functions of scipy.

* Geocentric components: the same as ``ppigrf.igrf_gc`` to rounding (1e-12 of the field).
* ECEF: the path until a520820 went through ppigrf's geodetic components and back. ppigrf turns
  the geocentric components into geodetic ones by a turn about east of ``psi = sin(delta)``
  where the angle is ``delta`` itself (``delta``: geodetic minus geocentric latitude, at most
  3.4e-3 rad), so its field direction is off by ``delta - sin(delta) ~ delta^3 / 6``, at most
  6.3e-9 rad (3e-9 rad at the launch site, 64 N): the documented difference of the new path, which
  rotates the geocentric components into ECEF exactly (left: 3e-12 rad, ppigrf's series for the
  geodetic latitude). Magnitudes agree to rounding.
"""
from __future__ import annotations

import datetime as dt
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import ppigrf
import pytest
from scipy.special import lpmv

from spin_att_nodes.earth import igrf
from spin_att_nodes.earth.magfield import field_ecef_t
from spin_att_nodes.gnss.ephemeris import GPS_EPOCH
from spin_att_nodes.gnss.frames import enu_rotation, geodetic_to_ecef

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "replay"))
import old_paths  # tests/replay's old code paths: the field until a520820

T_GPS_S = (1_325_030_400.0, 1_325_030_400.0 + 3.7e7, 1.0e9, 5.0e8, 1.4e9)  # 2022, 2023, 2011, 1995, 2024


def _points(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    return rng.uniform(-1.5, 1.5, n), rng.uniform(-math.pi, math.pi, n), rng.uniform(-1e3, 1e6, n)


def _datetime(t_gps_s: float) -> dt.datetime:
    return GPS_EPOCH + dt.timedelta(seconds=t_gps_s)


@pytest.mark.parametrize("t_gps_s", T_GPS_S)
def test_geocentric_components_equal_ppigrf(t_gps_s: float) -> None:
    lat, lon, h = _points(50)
    r_km = 6371.2 + h / 1000.0
    theta = math.pi / 2 - lat
    ours = np.array(igrf.field_geocentric_nt(r_km, theta, lon, igrf.igrf14(), t_gps_s))
    ref = np.array(ppigrf.igrf_gc(r_km, np.degrees(theta), np.degrees(lon), _datetime(t_gps_s)))[:, 0]
    scale = np.linalg.norm(ref, axis=0)
    assert np.max(np.abs(ours - ref) / scale) < 1e-12


@pytest.mark.parametrize("t_gps_s", T_GPS_S[:3])
def test_ecef_field_is_ppigrfs_less_its_small_angle_error(t_gps_s: float) -> None:
    lat, lon, h = _points(200)
    r = geodetic_to_ecef(lat, lon, h)
    ours, old = field_ecef_t(r, t_gps_s), old_paths.field_ecef_t_ppigrf(r, t_gps_s)
    norm = np.linalg.norm(old, axis=1)
    np.testing.assert_allclose(np.linalg.norm(ours, axis=1), norm, rtol=1e-13)
    angle = np.linalg.norm(np.cross(old, ours), axis=1) / norm**2
    delta = lat - np.arctan2(r[:, 2], np.hypot(r[:, 0], r[:, 1]))  # geodetic - geocentric latitude
    assert np.abs(delta).max() > 3e-3 and angle.max() > 5e-9  # the points reach the worst case
    east = enu_rotation(lat, lon)[:, 0]  # the error is a turn about the east axis: its share of B turns
    turned = np.sqrt(1.0 - (np.einsum("ni,ni->n", east, old) / norm) ** 2)
    np.testing.assert_allclose(angle, np.abs(delta - np.sin(delta)) * turned, rtol=0.0, atol=3e-12)
    assert angle.max() < 6.5e-9


def test_schmidt_legendre_against_scipy() -> None:
    theta = np.array([0.1, 0.7, 1.3, 2.0, 3.0])
    p, dp = igrf.schmidt_legendre(theta, 13)
    step = 1e-6
    p_hi, _ = igrf.schmidt_legendre(theta + step, 13)
    p_lo, _ = igrf.schmidt_legendre(theta - step, 13)
    for n in range(14):
        for m in range(n + 1):
            # scipy includes the Condon-Shortley phase (-1)^m; Schmidt: sqrt(2 (n-m)! / (n+m)!) for m > 0
            norm = 1.0 if m == 0 else math.sqrt(2.0 * math.factorial(n - m) / math.factorial(n + m))
            np.testing.assert_allclose(p[n, m], (-1) ** m * norm * lpmv(m, n, np.cos(theta)), rtol=1e-11, atol=1e-14)
            np.testing.assert_allclose(dp[n, m], (p_hi[n, m] - p_lo[n, m]) / (2 * step), rtol=1e-6, atol=1e-8)
    assert not np.any(p[np.triu_indices(14, 1)])


def test_coefficients_are_the_table_at_the_epochs_and_linear_between() -> None:
    c = igrf.igrf14()
    assert c.n.size == 104 and c.epoch_gps_s.size == 27
    assert c.g[0, 0] == -31543.0 and c.h[0, 0] == 0.0 and c.h[0, 1] == 5922.0  # IGRF 1900: g10, h10, h11
    for i in (0, 13, 26):
        g, h = c.at(float(c.epoch_gps_s[i]))
        np.testing.assert_array_equal(g, c.g[i])
        np.testing.assert_array_equal(h, c.h[i])
    mid = 0.5 * (c.epoch_gps_s[24] + c.epoch_gps_s[25])
    np.testing.assert_allclose(c.at(float(mid))[0], 0.5 * (c.g[24] + c.g[25]), rtol=1e-14)
    assert c.epoch_gps_s[24] == (dt.datetime(2020, 1, 1) - GPS_EPOCH).total_seconds()


def test_a_date_outside_the_table_is_one_clear_error() -> None:
    c = igrf.igrf14()
    with pytest.raises(igrf.IgrfError, match="outside the coefficient table"):
        c.at(float(c.epoch_gps_s[-1]) + 1.0)
    with pytest.raises(igrf.IgrfError, match="outside the coefficient table"):
        field_ecef_t(np.array([[6.4e6, 0.0, 0.0]]), -3e9)


def test_a_table_with_a_short_line_is_refused(tmp_path: pytest.TempPathFactory) -> None:
    path = tmp_path / "bad.shc"  # type: ignore[operator]
    path.write_text("# x\n1 1 2 2 1 2000.0 2005.0\n 2000.0 2005.0\n 1 0 -29000 -29100\n 1 1 -1700\n")
    with pytest.raises(igrf.IgrfError, match="does not have 2 epochs"):
        igrf.Coefficients.read(path)


def test_the_field_needs_neither_ppigrf_nor_pandas() -> None:
    code = ("import sys, numpy as np; from spin_att_nodes.earth.magfield import field_ecef_t; "
            "field_ecef_t(np.array([[-2.3e6, -1.4e6, 5.9e6]]), 1.3e9); "
            "print(sorted({'ppigrf', 'pandas', 'scipy'} & {m.split('.')[0] for m in sys.modules}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
