"""GPS broadcast ephemeris: RINEX 2/3 navigation files, record selection, IS-GPS-200 orbit.

* :func:`read_rinex_nav` parses GPS records of RINEX 2.x (``N``) and 3.x (``N``, GPS or mixed)
  navigation files and drops unhealthy and bogus records (logged, one warning each).
* :class:`EphemerisSet` picks, for a PRN and time, the healthy record with the nearest toe whose
  fit interval covers the time.
* :func:`satellite_state` evaluates the broadcast orbit of IS-GPS-200 Table 20-IV (position and
  its analytic time derivative, ECEF at the transmit instant) and the SV clock correction of
  IS-GPS-200 20.3.3.3.3.1 (polynomial + relativistic term - TGD for L1 C/A single frequency).
* :func:`light_time_solution` solves the receive/transmit light-time equation with the Sagnac
  rotation into the ECEF frame of the receive instant.

Times are absolute GPS seconds (``t_gps_s``, since 1980-01-06); ``toe_s``/``toc_s`` are seconds
of the full GPS ``week``.
"""
from __future__ import annotations

import dataclasses
import functools
import logging
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.constants import (
    C_M_S,
    F_REL_S_SQRT_M,
    MU_EARTH_M3_S2,
    OMEGA_EARTH_RAD_S,
    SECONDS_PER_WEEK,
)
from spin_att_nodes.gnss.frames import eci_to_ecef

LOG = logging.getLogger(__name__)

SHIPPED_NAV_DIR = Path(__file__).resolve().parent.parent / "data" / "ephemeris"
"""Directory of the RINEX navigation files shipped with the package (see its README.md)."""

HALF_WEEK_S = SECONDS_PER_WEEK / 2.0
GPS_EPOCH = datetime(1980, 1, 6)
DEFAULT_FIT_INTERVAL_H = 4.0
"""Fit interval used when a file gives 0 ("not known"), IS-GPS-200 20.3.3.4.3.1."""
EXTENDED_FIT_FLAG_H = 6.0
"""Fit interval used when a file gives the fit-interval *flag* 1 instead of hours (shortest
extended interval of IS-GPS-200 Table 20-XII)."""
NEIGHBOUR_WINDOW_S = 4 * 3600.0
"""Records of one PRN whose toe are this close are compared with each other (bogus check)."""
NEIGHBOUR_POS_TOL_M = 5_000.0
"""Largest position disagreement with a neighbouring record that still counts as consistent."""
NEIGHBOUR_CLOCK_TOL_S = 1e-6
"""Largest clock disagreement (300 m) with a neighbouring record that still counts as consistent."""
KEPLER_TOL_RAD = 1e-14
KEPLER_MAX_ITER = 30
LIGHT_TIME_ITER = 6


class EphemerisError(ValueError):
    """Bad ephemeris input: an unreadable RINEX file (names file and line) or a bad field."""


@dataclass(frozen=True)
class Ephemeris:
    """One GPS L1 C/A broadcast ephemeris; fields as ``spin_att_msgs/msg/GpsEphemeris``."""

    prn: int
    week: int
    toe_s: float
    toc_s: float
    af0_s: float
    af1_s_s: float
    af2_s_s2: float
    tgd_s: float
    iode: int
    iodc: int
    health: int
    ura_m: float
    fit_interval_h: float
    sqrt_a_sqrt_m: float
    eccentricity: float
    i0_rad: float
    omega0_rad: float
    omega_rad: float
    m0_rad: float
    delta_n_rad_s: float
    idot_rad_s: float
    omega_dot_rad_s: float
    cuc_rad: float
    cus_rad: float
    crc_m: float
    crs_m: float
    cic_rad: float
    cis_rad: float

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise EphemerisError(f"{f.name}: ephemeris field is not finite ({v!r})")
        checks = (
            ("prn", 1 <= self.prn <= 32, "must be in 1..32"),
            ("week", 0 <= self.week <= 65535, "must be a full GPS week in 0..65535"),
            ("toe_s", 0.0 <= self.toe_s < SECONDS_PER_WEEK, "must be in [0, 604800)"),
            ("toc_s", 0.0 <= self.toc_s < SECONDS_PER_WEEK, "must be in [0, 604800)"),
            ("fit_interval_h", self.fit_interval_h > 0.0, "must be > 0"),
            ("sqrt_a_sqrt_m", self.sqrt_a_sqrt_m > 0.0, "must be > 0"),
            ("eccentricity", 0.0 <= self.eccentricity < 1.0, "must be in [0, 1)"),
        )
        for name, ok, why in checks:
            if not ok:
                raise EphemerisError(f"{name}: {why}, got {getattr(self, name)!r} (PRN {self.prn})")

    @property
    def toe_gps_s(self) -> float:
        """Absolute GPS time of ephemeris, s (``week * 604800 + toe_s``)."""
        return self.week * SECONDS_PER_WEEK + self.toe_s

    @property
    def toc_gps_s(self) -> float:
        """Absolute GPS time of clock, s; toc is taken in the week that puts it nearest toe."""
        return self.toe_gps_s + float(_wrap_half_week(self.toc_s - self.toe_s))

    @property
    def fit_half_s(self) -> float:
        """Half the fit interval, s: the record is valid for ``|t - toe| <= fit_half_s``."""
        return self.fit_interval_h * 1800.0


def _wrap_half_week(dt_s: ArrayLike) -> NDArray[np.float64]:
    """IS-GPS-200 20.3.3.4.3: bring a time difference into [-302400, 302400) s (week crossover)."""
    dt = np.asarray(dt_s, dtype=float)
    return dt - SECONDS_PER_WEEK * np.floor((dt + HALF_WEEK_S) / SECONDS_PER_WEEK)


# --------------------------------------------------------------------------------------------
# RINEX
# --------------------------------------------------------------------------------------------

_FLOAT_RE = re.compile(r"[dD]")


def _field(text: str, path: Path, lineno: int, required: bool = True) -> float:
    s = text.strip()
    if not s:
        if required:
            raise EphemerisError(f"{path}:{lineno}: missing value in navigation record")
        return 0.0
    try:
        return float(_FLOAT_RE.sub("E", s))
    except ValueError:
        raise EphemerisError(f"{path}:{lineno}: cannot parse number {s!r}") from None


def _header(lines: Sequence[str], path: Path) -> tuple[float, int]:
    """Return (version, index of the first data line)."""
    version: float | None = None
    for i, line in enumerate(lines):
        label = line[60:].strip()
        if label == "RINEX VERSION / TYPE":
            try:
                version = float(line[:9])
            except ValueError:
                raise EphemerisError(f"{path}:{i + 1}: cannot parse RINEX version {line[:9]!r}") from None
            file_type = line[20:21].upper()
            system = line[40:41].upper()
            if file_type != "N" or (version >= 3.0 and system not in ("G", "M", " ")):
                raise EphemerisError(f"{path}:{i + 1}: not a GPS navigation file (type {line[20:60].strip()!r})")
            if not 2.0 <= version < 4.0:
                raise EphemerisError(f"{path}:{i + 1}: unsupported RINEX version {version}")
        elif label == "END OF HEADER":
            if version is None:
                raise EphemerisError(f"{path}:{i + 1}: no RINEX VERSION / TYPE line before END OF HEADER")
            return version, i + 1
    raise EphemerisError(f"{path}:{len(lines)}: no END OF HEADER line")


def rinex_leap_seconds(path: str | Path) -> int | None:
    """GPS - UTC from a RINEX navigation header's ``LEAP SECONDS`` line (its first field), None without one.

    Raises:
        EphemerisError: the file cannot be read or the value is not an integer.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii", errors="replace").splitlines()
    except OSError as exc:
        raise EphemerisError(f"{path}: cannot read navigation file: {exc.strerror}") from None
    for i, line in enumerate(lines):
        label = line[60:].strip()
        if label == "END OF HEADER":
            break
        if label == "LEAP SECONDS":
            try:
                return int(line[:6])
            except ValueError:
                raise EphemerisError(f"{path}:{i + 1}: cannot parse LEAP SECONDS {line[:6]!r}") from None
    return None


def _calendar_to_gps_s(year: int, month: int, day: int, hour: int, minute: int, second: float) -> float:
    return (datetime(year, month, day, hour, minute) - GPS_EPOCH).total_seconds() + second


def _parse_record(rec: Sequence[tuple[int, str]], version: float, path: Path) -> Ephemeris:
    """Parse one 8-line GPS record (RINEX 2: 3X,4D19.12 continuation; RINEX 3: 4X,4D19.12)."""
    first_no, first = rec[0]
    if len(rec) < 8:
        raise EphemerisError(f"{path}:{first_no}: navigation record has {len(rec)} lines, expected 8")
    try:
        if version >= 3.0:
            prn = int(first[1:3])
            y, mo, d, h, mi = (int(first[p : p + w]) for p, w in ((4, 4), (9, 2), (12, 2), (15, 2), (18, 2)))
            sec = float(first[21:23])
            col0, width = 23, 19
            cont0 = 4
        else:
            prn = int(first[0:2])
            yy, mo, d, h, mi = (int(first[p : p + 3]) for p in (2, 5, 8, 11, 14))
            y = yy + (2000 if yy < 80 else 1900)
            sec = float(first[17:22])
            col0, width = 22, 19
            cont0 = 3
        toc_gps_s = _calendar_to_gps_s(y, mo, d, h, mi, sec)
    except ValueError:
        raise EphemerisError(f"{path}:{first_no}: cannot parse PRN/epoch {first[:23]!r}") from None
    vals: list[float] = [_field(first[col0 + k * width : col0 + (k + 1) * width], path, first_no) for k in range(3)]
    for j, (no, line) in enumerate(rec[1:8], start=1):
        for k in range(4):
            optional = (j == 5 and k == 3) or (j == 7 and k >= 1)
            vals.append(_field(line[cont0 + k * width : cont0 + (k + 1) * width], path, no, not optional))
    (af0, af1, af2, iode, crs, dn, m0, cuc, e, cus, sqrt_a, toe, cic, om0, cis, i0, crc, om, omdot,
     idot, _l2codes, week, _l2p, ura, health, tgd, iodc, _ttx, fit) = vals[:29]
    if fit == 0.0:
        fit = DEFAULT_FIT_INTERVAL_H
    elif fit == 1.0:
        fit = EXTENDED_FIT_FLAG_H
    # Some writers give the week of transmission, not of toe: take the week putting toe nearest toc.
    week_i = round(week)
    week_i += round((toc_gps_s - (week_i * SECONDS_PER_WEEK + toe)) / SECONDS_PER_WEEK)
    try:
        eph = Ephemeris(
            prn=prn, week=week_i, toe_s=toe, toc_s=toc_gps_s % SECONDS_PER_WEEK,
            af0_s=af0, af1_s_s=af1, af2_s_s2=af2, tgd_s=tgd, iode=round(iode), iodc=round(iodc),
            health=round(health), ura_m=ura, fit_interval_h=fit, sqrt_a_sqrt_m=sqrt_a, eccentricity=e,
            i0_rad=i0, omega0_rad=om0, omega_rad=om, m0_rad=m0, delta_n_rad_s=dn, idot_rad_s=idot,
            omega_dot_rad_s=omdot, cuc_rad=cuc, cus_rad=cus, crc_m=crc, crs_m=crs, cic_rad=cic, cis_rad=cis,
        )
    except EphemerisError as exc:
        raise EphemerisError(f"{path}:{first_no}: {exc}") from None
    return eph


def _records(lines: Sequence[str], start: int, path: Path) -> list[list[tuple[int, str]]]:
    """Group data lines into records: a record starts at a line with a PRN in columns 1-2."""
    records: list[list[tuple[int, str]]] = []
    for i in range(start, len(lines)):
        line = lines[i]
        if not line.strip():
            continue
        if line[:2].strip():
            records.append([])
        elif not records:
            raise EphemerisError(f"{path}:{i + 1}: continuation line before any navigation record")
        records[-1].append((i + 1, line))
    return records


def _time_label(t_gps_s: float) -> str:
    week = int(t_gps_s // SECONDS_PER_WEEK)
    sow = t_gps_s - week * SECONDS_PER_WEEK
    return f"week {week} sow {sow:.0f}"


def _consistent(a: Ephemeris, b: Ephemeris) -> bool:
    """Two records of one PRN predict the same orbit and clock at ``a``'s toe (within tolerance)."""
    t = np.array([a.toe_gps_s])
    pa, _, ca, _ = satellite_state(a, t)
    pb, _, cb, _ = satellite_state(b, t)
    return bool(
        np.linalg.norm(pa - pb) <= NEIGHBOUR_POS_TOL_M and abs(ca[0] + a.tgd_s - cb[0] - b.tgd_s) <= NEIGHBOUR_CLOCK_TOL_S
    )


def _bogus(records: Sequence[Ephemeris]) -> list[bool]:
    """Flag records that disagree with every other record of their PRN within 4 h of their toe.

    A record is physically implausible for GPS (semi-major axis outside 20 000..30 000 km,
    eccentricity >= 0.1) or contradicted by all its neighbours (healthy or not). A record with no
    neighbour cannot be checked and is kept.
    """
    flags = []
    for i, eph in enumerate(records):
        a_m = eph.sqrt_a_sqrt_m**2
        if not (20e6 < a_m < 30e6) or eph.eccentricity >= 0.1:
            flags.append(True)
            continue
        neighbours = [
            other for j, other in enumerate(records)
            if j != i and other.toe_gps_s != eph.toe_gps_s and abs(other.toe_gps_s - eph.toe_gps_s) <= NEIGHBOUR_WINDOW_S
        ]
        flags.append(bool(neighbours) and not any(_consistent(eph, other) for other in neighbours))
    return flags


def read_rinex_nav(path: str | Path) -> list[Ephemeris]:
    """Read the GPS records of a RINEX 2.x or 3.x navigation file.

    Duplicates (same PRN, toe and IODE) are kept once. Bogus records (see :func:`_bogus`) are
    dropped with one logged warning each, naming PRN and toe; unhealthy records (health != 0)
    with one warning per PRN naming it and the toe range.

    Raises:
        EphemerisError: the file cannot be read or a record cannot be parsed (names file and line).
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii", errors="replace").splitlines()
    except OSError as exc:
        raise EphemerisError(f"{path}: cannot read navigation file: {exc.strerror}") from None
    version, start = _header(lines, path)
    parsed: list[Ephemeris] = []
    seen: set[tuple[int, float, int]] = set()
    for rec in _records(lines, start, path):
        if version >= 3.0 and rec[0][1][0] != "G":
            continue  # other constellations (GLONASS, Galileo, ...) in a mixed file
        eph = _parse_record(rec, version, path)
        key = (eph.prn, eph.toe_gps_s, eph.iode)
        if key not in seen:
            seen.add(key)
            parsed.append(eph)
    by_prn: dict[int, list[Ephemeris]] = {}
    for eph in parsed:
        by_prn.setdefault(eph.prn, []).append(eph)
    out: list[Ephemeris] = []
    for prn in sorted(by_prn):
        records = sorted(by_prn[prn], key=lambda e: (e.toe_gps_s, e.iode))
        unhealthy: list[Ephemeris] = []
        for eph, bogus in zip(records, _bogus(records), strict=True):
            if bogus:
                LOG.warning("%s: rejected bogus ephemeris PRN %d toe %s (IODE %d, health %d): inconsistent "
                            "with neighbouring records", path.name, prn, _time_label(eph.toe_gps_s), eph.iode,
                            eph.health)
            elif eph.health != 0:
                unhealthy.append(eph)
            else:
                out.append(eph)
        if unhealthy:
            LOG.warning("%s: rejected %d unhealthy ephemeris record(s) of PRN %d (health %s), toe %s to %s",
                        path.name, len(unhealthy), prn, sorted({e.health for e in unhealthy}),
                        _time_label(unhealthy[0].toe_gps_s), _time_label(unhealthy[-1].toe_gps_s))
    return out


# --------------------------------------------------------------------------------------------
# Selection
# --------------------------------------------------------------------------------------------


class EphemerisSet:
    """Healthy ephemerides by PRN, with nearest-toe selection inside the fit interval."""

    def __init__(self, ephemerides: Iterable[Ephemeris] = ()) -> None:
        self._by_prn: dict[int, list[Ephemeris]] = {}
        for eph in ephemerides:
            self.add(eph)

    def add(self, eph: Ephemeris) -> None:
        """Add one record; a repeat of a known (PRN, toe, IODE) replaces the old one."""
        lst = self._by_prn.setdefault(eph.prn, [])
        lst[:] = [e for e in lst if (e.toe_gps_s, e.iode) != (eph.toe_gps_s, eph.iode)]
        lst.append(eph)
        lst.sort(key=lambda e: (e.toe_gps_s, e.iode))

    def prns(self) -> list[int]:
        """PRNs with at least one healthy record, ascending."""
        return sorted(p for p, lst in self._by_prn.items() if any(e.health == 0 for e in lst))

    def __len__(self) -> int:
        return sum(len(v) for v in self._by_prn.values())

    def select(self, prn: int, t_gps_s: float) -> Ephemeris | None:
        """The healthy record of ``prn`` with the nearest toe whose fit interval covers ``t_gps_s``.

        Ties go to the later toe (the newer upload). None when no record covers the time.
        """
        best: Ephemeris | None = None
        best_key = (math.inf, 0.0)
        for eph in self._by_prn.get(prn, ()):
            dt = abs(t_gps_s - eph.toe_gps_s)
            if eph.health != 0 or dt > eph.fit_half_s:
                continue
            key = (dt, -eph.toe_gps_s)
            if key < best_key:
                best, best_key = eph, key
        return best

    def span_gps_s(self) -> tuple[float, float]:
        """(earliest, latest) GPS time covered by some healthy record's fit interval.

        Raises:
            EphemerisError: the set holds no healthy record.
        """
        healthy = [e for lst in self._by_prn.values() for e in lst if e.health == 0]
        if not healthy:
            raise EphemerisError("ephemeris: no healthy record loaded")
        return (min(e.toe_gps_s - e.fit_half_s for e in healthy), max(e.toe_gps_s + e.fit_half_s for e in healthy))


# --------------------------------------------------------------------------------------------
# Broadcast orbit and clock
# --------------------------------------------------------------------------------------------


_ORBIT_FIELDS = (
    "sqrt_a_sqrt_m", "eccentricity", "i0_rad", "omega0_rad", "omega_rad", "m0_rad", "delta_n_rad_s",
    "idot_rad_s", "omega_dot_rad_s", "cuc_rad", "cus_rad", "crc_m", "crs_m", "cic_rad", "cis_rad",
    "toe_s", "toe_gps_s", "toc_gps_s", "af0_s", "af1_s_s", "af2_s_s2", "tgd_s",
)
"""The Ephemeris attributes :func:`satellite_state` reads."""


@functools.lru_cache(maxsize=256)
def _stacked(ephs: tuple[Ephemeris, ...]) -> dict[str, NDArray[np.float64]]:
    """Each orbit/clock parameter of ``ephs`` as an (S, 1) column (cached: a burst reuses its records)."""
    return {name: np.array([[getattr(e, name)] for e in ephs], dtype=float) for name in _ORBIT_FIELDS}


def satellite_state(
    eph: Ephemeris | Sequence[Ephemeris], t_tx_gps_s: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Broadcast-orbit satellite state at GPS transmit time(s) ``t_tx_gps_s`` (IS-GPS-200 Table 20-IV).

    ``eph`` is one record, with times (N,); or a sequence of S records evaluated in one call, with
    times (N,) shared by all or (S, N) one row per record.

    Returns:
        pos_ecef_m (N, 3) and vel_ecef_m_s (N, 3) in the ECEF frame of the transmit instant (antenna
        phase centre), clock_bias_s (N,) = af0 + af1 dt + af2 dt^2 + F e sqrt(A) sin E - TGD, and
        clock_drift_s_s (N,), its time derivative; with S records (S, N, 3), (S, N, 3), (S, N), (S, N).
        Week crossovers are handled (20.3.3.4.3).
    """
    if isinstance(eph, Ephemeris):
        t1 = np.atleast_1d(np.asarray(t_tx_gps_s, dtype=float))
        pos, vel, clock, drift = satellite_state((eph,), t1[None])
        return pos[0], vel[0], clock[0], drift[0]
    p = _stacked(tuple(eph))
    t = np.atleast_1d(np.asarray(t_tx_gps_s, dtype=float))
    tk = _wrap_half_week(t - p["toe_gps_s"])
    a = p["sqrt_a_sqrt_m"] ** 2
    e = p["eccentricity"]
    n = np.sqrt(MU_EARTH_M3_S2 / a**3) + p["delta_n_rad_s"]
    mk = p["m0_rad"] + n * tk
    ek = mk.copy()
    for _ in range(KEPLER_MAX_ITER):  # Newton on Kepler's equation M = E - e sin E
        step = (ek - e * np.sin(ek) - mk) / (1.0 - e * np.cos(ek))
        ek -= step
        if np.max(np.abs(step), initial=0.0) < KEPLER_TOL_RAD:
            break
    sin_e, cos_e = np.sin(ek), np.cos(ek)
    one_m_ecos = 1.0 - e * cos_e
    ek_dot = n / one_m_ecos
    sq = np.sqrt(1.0 - e * e)
    nu = np.arctan2(sq * sin_e, cos_e - e)
    nu_dot = ek_dot * sq / one_m_ecos
    phi = nu + p["omega_rad"]
    s2, c2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    cus, cuc, crs, crc, cis, cic = (p[k] for k in ("cus_rad", "cuc_rad", "crs_m", "crc_m", "cis_rad", "cic_rad"))
    du = cus * s2 + cuc * c2
    dr = crs * s2 + crc * c2
    di = cis * s2 + cic * c2
    u = phi + du
    r = a * one_m_ecos + dr
    inc = p["i0_rad"] + di + p["idot_rad_s"] * tk
    u_dot = nu_dot * (1.0 + 2.0 * (cus * c2 - cuc * s2))
    r_dot = a * e * sin_e * ek_dot + 2.0 * nu_dot * (crs * c2 - crc * s2)
    inc_dot = p["idot_rad_s"] + 2.0 * nu_dot * (cis * c2 - cic * s2)
    su, cu = np.sin(u), np.cos(u)
    xp, yp = r * cu, r * su
    xp_dot = r_dot * cu - r * u_dot * su
    yp_dot = r_dot * su + r * u_dot * cu
    om_dot = p["omega_dot_rad_s"] - OMEGA_EARTH_RAD_S
    om = p["omega0_rad"] + om_dot * tk - OMEGA_EARTH_RAD_S * p["toe_s"]
    so, co = np.sin(om), np.cos(om)
    si, ci = np.sin(inc), np.cos(inc)
    x = xp * co - yp * ci * so
    y = xp * so + yp * ci * co
    z = yp * si
    vx = xp_dot * co - yp_dot * ci * so + yp * si * so * inc_dot - y * om_dot
    vy = xp_dot * so + yp_dot * ci * co - yp * si * co * inc_dot + x * om_dot
    vz = yp_dot * si + yp * ci * inc_dot
    dt_clk = _wrap_half_week(t - p["toc_gps_s"])
    rel = F_REL_S_SQRT_M * e * p["sqrt_a_sqrt_m"]
    clock = p["af0_s"] + p["af1_s_s"] * dt_clk + p["af2_s_s2"] * dt_clk**2 + rel * sin_e - p["tgd_s"]
    drift = p["af1_s_s"] + 2.0 * p["af2_s_s2"] * dt_clk + rel * cos_e * ek_dot
    return np.stack([x, y, z], axis=-1), np.stack([vx, vy, vz], axis=-1), clock, drift


class LightTime(NamedTuple):
    """Result of :func:`light_time_solution`; every array has N rows."""

    sat_ecef_m: NDArray[np.float64]
    """Satellite position at transmit, rotated into the ECEF frame of the receive instant (Sagnac)."""
    sat_vel_ecef_m_s: NDArray[np.float64]
    """Satellite ECEF velocity at transmit, rotated the same way."""
    range_m: NDArray[np.float64]
    """Geometric range |sat_ecef_m - rx_ecef_m|."""
    t_tx_gps_s: NDArray[np.float64]
    """True GPS transmit time, ``t_rx - range / c``; an absolute float, so only good to ~1e-7 s
    (2^-23 s at 1e9 s): take the signal delay from ``range_m``, not from ``t_rx - t_tx``."""
    sat_clock_s: NDArray[np.float64]
    """SV clock correction at transmit (incl. relativistic term, - TGD)."""
    sat_clock_drift_s_s: NDArray[np.float64]
    """Its rate."""


def light_time_solution(eph: Ephemeris | Sequence[Ephemeris], rx_ecef_m: ArrayLike, t_rx_gps_s: ArrayLike) -> LightTime:
    """Solve ``t_tx = t_rx - |Rz(-w tau) r_sat(t_tx) - r_rx(t_rx)| / c`` (tau = t_rx - t_tx).

    ``rx_ecef_m`` (N, 3) is the receiver position at true GPS receive time ``t_rx_gps_s`` (N,).
    The ECEF frame of the transmit instant is inertial over tau, so the Sagnac rotation is
    :func:`eci_to_ecef` over tau. The fixed-point iteration contracts by v/c ~ 1e-5 per pass, so
    a few passes reach far below a picosecond. With a sequence of S records all satellites are
    solved at once and every field gains a leading axis of S; then ``t_rx_gps_s`` may also be
    (S, N) and ``rx_ecef_m`` (S, N, 3), one row per record.
    """
    ephs = (eph,) if isinstance(eph, Ephemeris) else tuple(eph)
    t_rx = np.atleast_1d(np.asarray(t_rx_gps_s, dtype=float))
    rx, _ = np.broadcast_arrays(np.asarray(rx_ecef_m, dtype=float), t_rx[..., None])
    tau = np.full(np.broadcast_shapes((len(ephs), 1), t_rx.shape), 0.075)
    for _ in range(LIGHT_TIME_ITER):
        t_tx = t_rx - tau
        pos, vel, clk, drift = satellite_state(ephs, t_tx)
        sat_rx = eci_to_ecef(pos, tau, 0.0)
        rng = np.linalg.norm(sat_rx - rx, axis=-1)
        tau = rng / C_M_S
    # Everything returned belongs to the last t_tx; tau moved by far below 1e-15 s in that pass.
    lt = LightTime(sat_rx, eci_to_ecef(vel, t_rx - t_tx, 0.0), rng, t_tx, clk, drift)
    return LightTime(*(f[0] for f in lt)) if isinstance(eph, Ephemeris) else lt
