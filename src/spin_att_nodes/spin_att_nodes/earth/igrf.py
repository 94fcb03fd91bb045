"""The International Geomagnetic Reference Field (IGRF-14): coefficients and synthesis, in nT.

The main field is ``B = -grad V`` of the internal potential (IGRF-14, Alken et al. for IAGA
V-MOD, doi:10.5281/zenodo.14012302)::

    V(r, theta, phi) = a sum_{n=1}^{13} (a / r)^(n+1) sum_{m=0}^{n} (g_n^m cos(m phi) + h_n^m sin(m phi)) P_n^m(cos theta)

with ``a = 6371.2 km`` and ``P_n^m`` Schmidt semi-normalised associated Legendre functions, so
(geocentric radial, south ``theta`` and east ``phi`` components)::

    B_r     =  sum (n + 1) (a / r)^(n+2) (g cos(m phi) + h sin(m phi)) P_n^m
    B_theta = -sum         (a / r)^(n+2) (g cos(m phi) + h sin(m phi)) dP_n^m / dtheta
    B_phi   = -sum m       (a / r)^(n+2) (h cos(m phi) - g sin(m phi)) P_n^m / sin(theta)

The Gauss coefficients ``g, h`` are tabulated every 5 years (``data/igrf/IGRF14.shc``, whose
last column is the 2025 model carried to 2030 by its secular variation) and are linear in
time between the epochs: the model's linear secular variation. Each epoch ``Y.0`` is 1 January
of year ``Y``, 00:00 in the time scale of the date given (GPS time here, :mod:`.magfield`).

The Legendre functions use the recursion of Wertz, *Spacecraft Attitude Determination and
Control*, App. G (that of ``ppigrf``, against which ``tests/earth/test_igrf_synthesis.py`` checks
this module to rounding), vectorised over the orders of a degree and the positions.
"""
from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.gnss.ephemeris import GPS_EPOCH

Array = NDArray[np.float64]

REFERENCE_RADIUS_KM = 6371.2
"""IGRF's reference radius ``a``, km."""
COEFFICIENT_FILE = Path(__file__).resolve().parent.parent / "data" / "igrf" / "IGRF14.shc"


class IgrfError(ValueError):
    """A date outside the coefficient table."""


def _year_start_gps_s(year_frac: float) -> float:
    """Decimal year ``Y.f`` as seconds since 1980-01-06 in the same time scale: 1 January of
    ``Y`` plus ``f`` times the days of that year."""
    year = int(year_frac)
    days = (dt.datetime(year + 1, 1, 1) - dt.datetime(year, 1, 1)).days
    return (dt.datetime(year, 1, 1) - GPS_EPOCH).total_seconds() + (year_frac - year) * days * 86400.0


@dataclass(frozen=True)
class Coefficients:
    """The Gauss coefficients of a spherical-harmonic (.shc) file: degree ``n`` and order ``m``
    (K,) of each term (m >= 0), and ``g``, ``h`` (T, K) at the epochs ``epoch_gps_s`` (T,), nT."""

    n: NDArray[np.int64]
    m: NDArray[np.int64]
    epoch_gps_s: Array
    g: Array
    h: Array

    @staticmethod
    def read(path: Path) -> Coefficients:
        """Parse an .shc file: comment lines ``#``, a parameter line, the epochs (decimal years),
        then ``n m c_1 .. c_T`` per line, ``m < 0`` the ``h`` coefficient of order ``|m|``."""
        rows = [line.split() for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]
        epochs = np.array([_year_start_gps_s(float(y)) for y in rows[1]])
        table = {(int(r[0]), int(r[1])): np.array(r[2:], dtype=float) for r in rows[2:]}
        keys = [k for k in table if k[1] >= 0]
        if any(table[k].size != epochs.size for k in table):
            raise IgrfError(f"{path}: a coefficient line does not have {epochs.size} epochs")
        g = np.stack([table[k] for k in keys], axis=1)
        h = np.stack([table[k[0], -k[1]] if k[1] else np.zeros(epochs.size) for k in keys], axis=1)
        n, m = (np.array(v, dtype=np.int64) for v in zip(*keys, strict=True))
        return Coefficients(n, m, epochs, g, h)

    def at(self, t_gps_s: float) -> tuple[Array, Array]:
        """``g``, ``h`` (K,) at one date (GPS seconds), linear between the tabulated epochs.

        Raises:
            IgrfError: the date is outside the table.
        """
        e = self.epoch_gps_s
        if not e[0] <= t_gps_s <= e[-1]:
            raise IgrfError(f"IGRF: date {t_gps_s:.0f} GPS s is outside the coefficient table ({e[0]:.0f} to {e[-1]:.0f})")
        i = min(int(np.searchsorted(e, t_gps_s, side="right")) - 1, e.size - 2)
        w = (t_gps_s - e[i]) / (e[i + 1] - e[i])
        return self.g[i] + w * (self.g[i + 1] - self.g[i]), self.h[i] + w * (self.h[i + 1] - self.h[i])


@lru_cache(maxsize=1)
def igrf14() -> Coefficients:
    """The IGRF-14 coefficients (read once per process)."""
    return Coefficients.read(COEFFICIENT_FILE)


@lru_cache(maxsize=4)
def _schmidt_factors(n_max: int) -> Array:
    """``S_n^m`` (n_max + 1, n_max + 1) turning Gauss-normalised into Schmidt semi-normalised
    functions: ``S_n^0 = S_{n-1}^0 (2n - 1) / n``, ``S_n^m = S_n^{m-1} sqrt((n - m + 1)(1 + [m = 1]) / (n + m))``."""
    s = np.zeros((n_max + 1, n_max + 1))
    s[0, 0] = 1.0
    for n in range(1, n_max + 1):
        s[n, 0] = s[n - 1, 0] * (2.0 * n - 1) / n
        for m in range(1, n + 1):
            s[n, m] = s[n, m - 1] * math.sqrt((n - m + 1) * (int(m == 1) + 1.0) / (n + m))
    return s


def schmidt_legendre(theta_rad: ArrayLike, n_max: int) -> tuple[Array, Array]:
    """Schmidt semi-normalised ``P_n^m(cos theta)`` and ``dP_n^m / dtheta``, each
    (n_max + 1, n_max + 1, N) indexed ``[n, m]`` (zero for m > n), for colatitudes (N,), rad.

    Gauss-normalised recursion (Wertz): ``P_n^n = sin P_{n-1}^{n-1}``,
    ``P_n^m = cos P_{n-1}^m - K_n^m P_{n-2}^m`` with ``K_n^m = ((n-1)^2 - m^2) / ((2n-1)(2n-3))``
    (``K_1^0 = 0``), the derivatives by the product rule; then the factors ``S_n^m``.
    """
    theta = np.atleast_1d(np.asarray(theta_rad, dtype=float))
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    p = np.zeros((n_max + 1, n_max + 1, theta.size))
    dp = np.zeros_like(p)
    p[0, 0] = 1.0
    for n in range(1, n_max + 1):
        p[n, n] = sin_t * p[n - 1, n - 1]
        dp[n, n] = sin_t * dp[n - 1, n - 1] + cos_t * p[n - 1, n - 1]
        m = np.arange(n)
        p[n, :n] = cos_t * p[n - 1, :n]
        dp[n, :n] = cos_t * dp[n - 1, :n] - sin_t * p[n - 1, :n]
        if n > 1:
            k = (((n - 1) ** 2 - m**2) / ((2 * n - 1) * (2 * n - 3)))[:, None]
            p[n, :n] -= k * p[n - 2, :n]
            dp[n, :n] -= k * dp[n - 2, :n]
    s = _schmidt_factors(n_max)[:, :, None]
    return p * s, dp * s


def field_geocentric_nt(
    r_km: ArrayLike, theta_rad: ArrayLike, phi_rad: ArrayLike, coefficients: Coefficients, t_gps_s: float
) -> tuple[Array, Array, Array]:
    """The field (module docstring) at geocentric radius (km), colatitude and east longitude
    (rad), each (N,), at one date: ``B_r``, ``B_theta`` (south), ``B_phi`` (east), each (N,), nT."""
    r = np.atleast_1d(np.asarray(r_km, dtype=float))
    theta = np.atleast_1d(np.asarray(theta_rad, dtype=float))
    phi = np.atleast_1d(np.asarray(phi_rad, dtype=float))
    g, h = coefficients.at(t_gps_s)
    n, m = coefficients.n, coefficients.m
    p_all, dp_all = schmidt_legendre(theta, int(n.max()))
    p, dp = p_all[n, m].T, dp_all[n, m].T  # (N, K)
    ratio = (REFERENCE_RADIUS_KM / r)[:, None] ** (n + 2)  # (N, K)
    cos_mp, sin_mp = np.cos(phi[:, None] * m), np.sin(phi[:, None] * m)
    even = ratio * (g * cos_mp + h * sin_mp)
    odd = ratio * (h * cos_mp - g * sin_mp)
    b_r = (p * even) @ (n + 1.0)
    b_theta = -np.sum(dp * even, axis=1)
    b_phi = -((p * odd) @ m.astype(float)) / np.sin(theta)
    return b_r, b_theta, b_phi
