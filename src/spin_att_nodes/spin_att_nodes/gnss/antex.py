"""Receiver-antenna phase-centre calibrations in ANTEX 1.4 (IGS, Rothacher & Schmid, antex14.txt).

An entry gives, per frequency, the phase-centre offset (PCO, ``NORTH / EAST / UP`` in mm, from the
antenna reference point) and the phase-centre variation (PCV, mm) on a zenith-angle grid
(``ZEN1 / ZEN2 / DZEN``), either azimuth-independent (the ``NOAZI`` row) or also on an azimuth
grid (``DAZI`` > 0: one row per azimuth 0, DAZI, ..., 360 deg, clockwise from north). The range
the antenna measures, in the RTKLIB convention (``antmodel``: ``dant = -off . e + pcv``), is

    rho_measured = rho_ARP - PCO . e + PCV(zenith, azimuth),

with ``e`` the unit line of sight from the antenna to the satellite. On the spinning body the
antenna frame is: up (U) along the boresight, north (N) along body x projected normal to the
boresight, east ``E = N x U`` (so ``E, N, U`` is right-handed); zenith angle = off-boresight
angle, azimuth = ``atan2(e . E, e . N)``. Values between grid points are bilinear (azimuth
periodic); zenith angles beyond ZEN2 take the ZEN2 value.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
FREQUENCY_L1 = "G01"


class AntexError(ValueError):
    """An ANTEX file or entry is unreadable or missing; the message names the file and line."""


@dataclass(frozen=True)
class AntennaPattern:
    """One antenna's L1 calibration: PCO (m, N/E/U) and PCV (m) on its grid."""

    antenna_type: str
    pco_neu_m: Array
    zenith_deg: Array
    azimuth_deg: Array | None
    """None: azimuth-independent (NOAZI only)."""
    pcv_m: Array
    """(n_azimuth, n_zenith), or (n_zenith,) when ``azimuth_deg`` is None."""

    def pcv_at_m(self, zenith_deg: ArrayLike, azimuth_deg: ArrayLike) -> Array:
        """PCV at the given angles (bilinear on the grid), m."""
        z = np.clip(np.asarray(zenith_deg, dtype=float), self.zenith_deg[0], self.zenith_deg[-1])
        if self.azimuth_deg is None:
            return np.interp(z, self.zenith_deg, self.pcv_m)
        az = np.remainder(np.asarray(azimuth_deg, dtype=float), 360.0)
        dz = self.zenith_deg[1] - self.zenith_deg[0]
        da = self.azimuth_deg[1] - self.azimuth_deg[0]
        iz = np.clip(np.floor((z - self.zenith_deg[0]) / dz).astype(int), 0, len(self.zenith_deg) - 2)
        ia = np.clip(np.floor(az / da).astype(int), 0, len(self.azimuth_deg) - 2)
        fz = (z - self.zenith_deg[iz]) / dz
        fa = (az - self.azimuth_deg[ia]) / da
        g = self.pcv_m
        return ((1 - fa) * ((1 - fz) * g[ia, iz] + fz * g[ia, iz + 1])
                + fa * ((1 - fz) * g[ia + 1, iz] + fz * g[ia + 1, iz + 1]))

class PhaseCentreModel(Protocol):
    """Anything with a PCO (N, E, U, m) and a PCV function of (zenith, azimuth) in degrees (m)."""

    @property
    def pco_neu_m(self) -> Array: ...

    def pcv_at_m(self, zenith_deg: ArrayLike, azimuth_deg: ArrayLike) -> Array: ...


def range_error_m(pattern: PhaseCentreModel, los_body: ArrayLike, boresight_body: ArrayLike) -> Array:
    """``-PCO . e + PCV``: what the phase centre adds to the measured range along the unit line of
    sight ``e`` (antenna -> satellite, body frame, (..., 3)), m (module docstring)."""
    e = np.asarray(los_body, dtype=float)
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    n_ax, e_ax, u_ax = antenna_axes(boresight_body)
    en, ee, eu = e @ n_ax, e @ e_ax, e @ u_ax
    zen = np.degrees(np.arccos(np.clip(eu, -1.0, 1.0)))
    az = np.degrees(np.arctan2(ee, en))
    return -(pattern.pco_neu_m[0] * en + pattern.pco_neu_m[1] * ee + pattern.pco_neu_m[2] * eu) + pattern.pcv_at_m(zen, az)


@dataclass(frozen=True)
class SingleDiffPhaseCentre:
    """The phase-centre term of the single difference ``lambda (phi_A - phi_B)`` of two calibrated
    antennas on one boresight, as a function of the body-frame line of sight (the correction of
    ``diff_phase`` that only the attitude batch can apply: it alone knows ``e`` in body).

    Each antenna measures ``rho_ARP + dr(e)`` with ``dr = -PCO . e + PCV`` (:func:`range_error_m`),
    and the phase is ``phi = -rho / lambda``, so the single difference of the ARPs' ranges gains
    ``-(dr_A(e) - dr_B(e))``: the differential PCO acts like a baseline change, the differential
    PCV does not cancel (two units of one type differ by a few mm near the horizon).
    """

    a: PhaseCentreModel
    b: PhaseCentreModel
    boresight_body: Array
    """Boresight (antenna U axis) of both antennas, body."""

    STEP_RAD = 1e-4
    """Rotation of the central differences in :meth:`gradient_m` (the ANTEX grids are 5 deg)."""

    def single_diff_m(self, los_body: ArrayLike) -> Array:
        """``-(dr_A(e) - dr_B(e))`` along unit lines of sight ``e`` (..., 3), body, m."""
        return range_error_m(self.b, los_body, self.boresight_body) - range_error_m(self.a, los_body, self.boresight_body)

    def gradient_m(self, los_body: ArrayLike) -> Array:
        """(..., 3) derivative of :meth:`single_diff_m` with respect to a body-frame rotation error
        ``dtheta``, which turns ``e`` into ``e + e x dtheta`` (central differences), m/rad."""
        e = np.asarray(los_body, dtype=float)
        out = np.empty(e.shape)
        for k in range(3):
            de = self.STEP_RAD * np.cross(e, np.eye(3)[k])
            out[..., k] = (self.single_diff_m(e + de) - self.single_diff_m(e - de)) / (2.0 * self.STEP_RAD)
        return out


def antenna_axes(boresight_body: ArrayLike) -> tuple[Array, Array, Array]:
    """(N, E, U) unit vectors of the antenna frame in body (module docstring)."""
    u = np.asarray(boresight_body, dtype=float)
    u = u / np.linalg.norm(u)
    ref = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    n = ref - (ref @ u) * u
    n /= np.linalg.norm(n)
    return n, np.cross(n, u), u


def _label(line: str) -> str:
    return line[60:80].strip()


def read_antex(path: str | Path) -> dict[str, AntennaPattern]:
    """Every receiver-antenna entry of an ANTEX 1.4 file with an L1 (G01) block, by antenna type
    (the 20-character ``TYPE / SERIAL NO`` field, stripped: type and radome).

    Raises:
        AntexError: unreadable file, or a malformed entry (the message names the line).
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise AntexError(f"{path}: cannot read ANTEX file: {exc.strerror}") from None
    out: dict[str, AntennaPattern] = {}
    i = 0
    while i < len(lines):
        if _label(lines[i]) != "START OF ANTENNA":
            i += 1
            continue
        head = _EntryHead()
        i += 1
        while i < len(lines) and _label(lines[i]) != "END OF ANTENNA":
            line, label = lines[i], _label(lines[i])
            try:
                if label == "TYPE / SERIAL NO":
                    head.antenna_type = line[0:20].strip()
                elif label == "DAZI":
                    head.dazi_deg = float(line[2:8])
                elif label == "ZEN1 / ZEN2 / DZEN":
                    head.zen_deg = (float(line[2:8]), float(line[8:14]), float(line[14:20]))
                elif label == "START OF FREQUENCY" and line[3:6].strip() == FREQUENCY_L1:
                    i, freq = _read_frequency(lines, i + 1, head, path)
                    out[freq.antenna_type] = freq
            except AntexError:
                raise
            except ValueError:
                raise AntexError(f"{path}:{i + 1}: malformed '{label}' line: {line.rstrip()!r}") from None
            i += 1
        i += 1
    return out


@dataclass
class _EntryHead:
    """The lines of an entry before its frequency blocks."""

    antenna_type: str | None = None
    dazi_deg: float | None = None
    zen_deg: tuple[float, float, float] | None = None


def _read_frequency(lines: list[str], i: int, head: _EntryHead, path: Path) -> tuple[int, AntennaPattern]:
    if head.antenna_type is None or head.dazi_deg is None or head.zen_deg is None:
        raise AntexError(f"{path}:{i}: frequency block before TYPE / SERIAL NO, DAZI and ZEN1 / ZEN2 / DZEN")
    z1, z2, dz = head.zen_deg
    zen = np.arange(z1, z2 + 0.5 * dz, dz, dtype=float)
    dazi, name = head.dazi_deg, head.antenna_type
    pco = np.zeros(3)
    noazi: Array | None = None
    rows: list[Array] = []
    while i < len(lines) and _label(lines[i]) != "END OF FREQUENCY":
        line = lines[i]
        if _label(line) == "NORTH / EAST / UP":
            pco = np.array([float(line[0:10]), float(line[10:20]), float(line[20:30])]) * 1e-3
        elif line[3:8] == "NOAZI":
            noazi = _values(line[8:], len(zen), path, i)
        elif noazi is not None and dazi > 0.0 and line.strip():
            rows.append(_values(line[8:], len(zen), path, i))
        i += 1
    if noazi is None:
        raise AntexError(f"{path}:{i}: L1 block of {name} has no NOAZI row")
    if dazi > 0.0:
        az = np.arange(0.0, 360.0 + 0.5 * dazi, dazi, dtype=float)
        if len(rows) != len(az):
            raise AntexError(f"{path}:{i}: {name}: {len(rows)} azimuth rows, expected {len(az)} (DAZI {dazi:g})")
        return i, AntennaPattern(name, pco, zen, az, np.array(rows))
    return i, AntennaPattern(name, pco, zen, None, noazi)


def _values(text: str, n: int, path: Path, i: int) -> Array:
    if len(text.rstrip()) < 8 * n:
        raise AntexError(f"{path}:{i + 1}: expected {n} PCV values, got {text.strip()!r}")
    return np.array([float(text[8 * k : 8 * k + 8]) for k in range(n)]) * 1e-3


def read_entry(path: str | Path, antenna_type: str = "") -> AntennaPattern:
    """One antenna's L1 calibration from an ANTEX 1.4 file: the entry ``antenna_type`` (the
    ``TYPE / SERIAL NO`` field, stripped), or the file's only entry when it is empty.

    Raises:
        AntexError: unreadable file, malformed entry, or no such (or no unique) entry.
    """
    entries = read_antex(path)
    if antenna_type:
        if antenna_type not in entries:
            raise AntexError(f"{path}: no L1 entry {antenna_type!r} (entries: {', '.join(map(repr, entries)) or 'none'})")
        return entries[antenna_type]
    if len(entries) != 1:
        raise AntexError(f"{path}: {len(entries)} L1 entries, name one ({', '.join(map(repr, entries)) or 'none'})")
    return next(iter(entries.values()))


def write_antex(path: str | Path, patterns: list[AntennaPattern], agency: str = "spin_att") -> None:
    """Write patterns as an ANTEX 1.4 file (L1 = G01; values in mm with 2 decimals)."""
    def rec(body: str, label: str) -> str:
        return f"{body:<60}{label:<20}"

    out = [rec("     1.4            M", "ANTEX VERSION / SYST"), rec("A", "PCV TYPE / REFANT"), rec("", "END OF HEADER")]
    for p in patterns:
        dazi = 0.0 if p.azimuth_deg is None else float(p.azimuth_deg[1] - p.azimuth_deg[0])
        dz = float(p.zenith_deg[1] - p.zenith_deg[0])
        noazi = p.pcv_m if p.azimuth_deg is None else np.mean(p.pcv_m[:-1], axis=0)
        out += [
            rec("", "START OF ANTENNA"),
            rec(f"{p.antenna_type:<20}", "TYPE / SERIAL NO"),
            rec(f"{'FIELD':<20}{agency:<20}{1:>6}{'':4}", "METH / BY / # / DATE"),
            rec(f"  {dazi:6.1f}", "DAZI"),
            rec(f"  {p.zenith_deg[0]:6.1f}{p.zenith_deg[-1]:6.1f}{dz:6.1f}", "ZEN1 / ZEN2 / DZEN"),
            rec(f"{1:6d}", "# OF FREQUENCIES"),
            rec(f"   {FREQUENCY_L1}", "START OF FREQUENCY"),
            rec("".join(f"{1e3 * v:10.2f}" for v in p.pco_neu_m), "NORTH / EAST / UP"),
            "   NOAZI" + "".join(f"{1e3 * v:8.2f}" for v in noazi),
        ]
        if p.azimuth_deg is not None:
            out += [f"{a:8.1f}" + "".join(f"{1e3 * v:8.2f}" for v in row) for a, row in zip(p.azimuth_deg, p.pcv_m, strict=True)]
        out += [rec(f"   {FREQUENCY_L1}", "END OF FREQUENCY"), rec("", "END OF ANTENNA")]
    Path(path).write_text("\n".join(out) + "\n")
