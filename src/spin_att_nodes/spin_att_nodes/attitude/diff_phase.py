"""Single-differenced carrier phase between antennas A and B, the observable of Eq. (9).

* :func:`single_difference`: ``lambda (phi_A - phi_B)`` sample by sample at A's sample times,
  with ``sigma = lambda sqrt(sigma_A^2 + sigma_B^2)`` (the antennas' thermal noise is
  independent; the shared clock cancels). Each tracker times its samples on its own code
  epochs, so B's nearest sample (within :data:`TIME_MATCH_S`) is moved to A's time with B's
  Doppler, ``phi_B(t_A) = phi_B(t_B) + f_B (t_A - t_B)``.
* Half cycles: each tracker fixes the phase only up to the sign of its data-bit decision, so
  where A's and B's decisions differ the difference is off by half a cycle (A was right and B
  wrong or vice versa: only a disagreement matters, a common error cancels). Those samples are
  moved by +-1/2 cycle onto the continuation of the agreeing samples (a line through them),
  i.e. onto the reference antenna A's bit convention; when no sample agrees, the whole arc is
  moved by 1/2 cycle (its integer absorbs the sign). The result is flagged, never silent.
* :func:`line_of_sight_eci`: unit vector rocket -> satellite in ``eci``, from the satellite's
  position at transmit time (light-time and Sagnac solved in ECEF of the receive instant) and
  the secondary receiver's position.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.gnss.ephemeris import Ephemeris, light_time_solution
from spin_att_nodes.gnss.frames import ecef_to_eci

Array = NDArray[np.float64]

TIME_MATCH_S = 1e-4
"""A's and B's samples closer than this (a tenth of the 1 ms spacing) are the same sample."""


@dataclass(frozen=True)
class SingleDifference:
    """The differenced arc of one burst and PRN."""

    t_rel_s: Array
    single_diff_range_m: Array
    sigma_m: Array
    half_cycle_corrected: bool


def repair_half_cycles(t_rel_s: Array, dphi_cycles: Array, bits_a: ArrayLike, bits_b: ArrayLike) -> tuple[Array, bool]:
    """Move samples whose A/B data-bit decisions differ by +-1/2 cycle (see the module docstring).

    Returns:
        (repaired phase difference in cycles, whether anything was moved).
    """
    a = np.asarray(bits_a)
    b = np.asarray(bits_b)
    if a.size == 0 or b.size == 0:
        return dphi_cycles, False
    mismatch = a != b
    if not np.any(mismatch):
        return dphi_cycles, False
    out = dphi_cycles.copy()
    agree = ~mismatch
    if not np.any(agree):
        return out + 0.5, True
    if np.count_nonzero(agree) >= 2:
        slope, icpt = np.polyfit(t_rel_s[agree], dphi_cycles[agree], 1)
        pred = slope * t_rel_s[mismatch] + icpt
    else:
        pred = np.full(np.count_nonzero(mismatch), dphi_cycles[agree][0])
    shifted = dphi_cycles[mismatch] + 0.5
    out[mismatch] = shifted - np.rint(shifted - pred)
    return out, True


def single_difference(
    t_rel_a_s: ArrayLike,
    phase_a_cycles: ArrayLike,
    sigma_a_cycles: ArrayLike,
    bits_a: ArrayLike,
    t_rel_b_s: ArrayLike,
    phase_b_cycles: ArrayLike,
    sigma_b_cycles: ArrayLike,
    bits_b: ArrayLike,
    wavelength_m: float,
    doppler_b_hz: ArrayLike = (),
) -> SingleDifference:
    """``lambda (phi_A - phi_B)`` at A's sample times that B also has (same header stamp).

    Data-bit arrays may be empty (no decisions: no half-cycle check); without B's Doppler
    (empty), B's phase is used at its own time.
    """
    ta = np.asarray(t_rel_a_s, dtype=float)
    tb = np.asarray(t_rel_b_s, dtype=float)
    ia = np.arange(ta.size)
    ib = np.clip(np.searchsorted(tb, ta), 1, max(tb.size - 1, 1)) - 1 if tb.size else np.zeros(0, dtype=np.int64)
    if tb.size > 1:
        ib = np.where(np.abs(tb[np.minimum(ib + 1, tb.size - 1)] - ta) < np.abs(tb[ib] - ta), ib + 1, ib)
    keep = np.abs(tb[ib] - ta) < TIME_MATCH_S if tb.size else np.zeros(ta.size, dtype=bool)
    ia, ib = ia[keep], ib[keep]
    pa = np.asarray(phase_a_cycles, dtype=float)[ia]
    pb = np.asarray(phase_b_cycles, dtype=float)[ib]
    fb = np.asarray(doppler_b_hz, dtype=float)
    if fb.size == tb.size and tb.size:
        pb = pb + fb[ib] * (ta[ia] - tb[ib])
    bits_a_arr = np.asarray(bits_a)
    bits_b_arr = np.asarray(bits_b)
    ba = bits_a_arr[ia] if bits_a_arr.size == ta.size else np.zeros(0)
    bb = bits_b_arr[ib] if bits_b_arr.size == tb.size else np.zeros(0)
    t = ta[ia]
    dphi, corrected = repair_half_cycles(t, pa - pb, ba, bb)
    sig = np.hypot(np.asarray(sigma_a_cycles, dtype=float)[ia], np.asarray(sigma_b_cycles, dtype=float)[ib])
    return SingleDifference(t, wavelength_m * dphi, wavelength_m * sig, corrected)


def line_of_sight_eci(
    eph: Ephemeris | Sequence[Ephemeris], rx_ecef_m: ArrayLike, t_rx_gps_s: ArrayLike, eci_epoch_gps_s: float
) -> Array:
    """Unit line of sight rocket -> satellite in ``eci`` at receive time ``t_rx_gps_s``.

    The satellite is taken at its transmit time, rotated into the ECEF frame of ``t_rx``
    (:func:`light_time_solution`); both ends are then in one frame, and the difference is
    rotated into ``eci`` (``r_eci = Rz(OMEGA_E (t - epoch)) r_ecef``). One record gives (3,);
    S records (with S positions (S, 3) and times (S,)) give (S, 3), solved in one call.
    """
    ephs = (eph,) if isinstance(eph, Ephemeris) else tuple(eph)
    rx = np.asarray(rx_ecef_m, dtype=float).reshape(len(ephs), 1, 3)
    t = np.asarray(t_rx_gps_s, dtype=float).reshape(len(ephs), 1)
    sol = light_time_solution(ephs, rx, t)
    d = sol.sat_ecef_m[:, 0] - rx[:, 0]
    los = ecef_to_eci(d / np.linalg.norm(d, axis=-1, keepdims=True), t[:, 0], eci_epoch_gps_s)
    return los[0] if isinstance(eph, Ephemeris) else los
