"""IF sample synthesis: GPS L1 C/A signals from per-piece polynomials, thermal noise, quantisation.

Signal model (docs/architecture.md), per antenna and satellite, at receiver sample time ``t``
(``t_rel`` from the burst stamp, which is a whole millisecond of receiver time):

    s(t) = a d(t) c(t) cos(2 pi f_IF t_rel + 2 pi phi(t))            (real)
    s(t) = a d(t) c(t) exp(j (2 pi f_IF t_rel + 2 pi phi(t)))        (complex)

* ``phi(t) = -f_L1 tau(t) - windup(t) / 2 pi + line_bias`` cycles, with the apparent delay
  ``tau = t_rx,receiver - t_tx,satellite = range / c + dt_rx - dt_sv`` (pseudorange / c);
* code phase ``chips(t) = f_chip (t_rel - tau(t)) mod 1023``, data bit ``d`` = bit number
  ``floor((t_stamp + t_rel - tau) / 20 ms)``: code, data and carrier all follow the same
  ``tau``, so code Doppler is exactly ``f_chip / f_L1`` times the carrier Doppler;
* the IF term uses ``t_rel``. Stamps are whole milliseconds, so for an IF that is a whole
  number of kHz (the default 1.405 MHz) ``f_IF t_rel`` and ``f_IF t_abs`` differ by an integer
  number of cycles and both readings of "receiver sample time" give the same samples.

``tau`` and ``phi`` are computed from the physics at the 5 Chebyshev-Lobatto nodes of each piece
of at most 25 ms (its first and last samples among them) and interpolated by a degree-4
polynomial in the normalised time ``x`` of the piece, so consecutive pieces (and, in
continuous mode, consecutive bursts) join without a jump (interpolation error
below 1e-6 m for the rocket's dynamics). The samples and the truth (:mod:`.truth`) evaluate the
same polynomials, so the truth is exactly what the samples contain.
Noise: white Gaussian, standard deviation 1 per real component, so the amplitude for a given
C/N0 is ``a = sqrt(4 C/N0 / f_s)`` (real) or ``sqrt(2 C/N0 / f_s)`` (complex).
Quantisation: ideal AGC (threshold ``T = k sigma_total`` from the burst's own sample standard
deviation), 2-bit sign-magnitude ``{-3, -1, 1, 3}`` or 1-bit ``{-1, 1}``.
"""
from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from typing import cast

import numpy as np
import scipy.fft as sp_fft
from numpy.typing import NDArray

from spin_att_nodes.constants import CA_CHIP_RATE_HZ, CA_CODE_LENGTH, F_L1_HZ, NAV_BIT_PERIOD_S
from spin_att_nodes.gnss.codes import ca_code_table

Array = NDArray[np.float64]
Samples = NDArray[np.float64 | np.complex128]
"""Real (float64) or complex (complex128) IF samples."""
POLY_DEGREE = 4
NODES_PER_PIECE = POLY_DEGREE + 1
MAX_PIECE_S = 0.025
MS_PER_BIT = round(NAV_BIT_PERIOD_S * 1000)
REFLECTION_GRID = 65
BLOCK_SAMPLES = 4096
"""Samples per block of :func:`synthesize`: a block's carrier arguments and weights (about 1 MB for
the default flight's 22 rays) stay in a core's cache between the kernels (measured: 4096 ~10 %
faster than 16384 and than 2048; the samples do not depend on it)."""


def lobatto_nodes(n: int = NODES_PER_PIECE) -> Array:
    """Chebyshev-Lobatto points ``cos(pi k / (n - 1))`` on [-1, 1], ascending (both ends included;
    for odd ``n`` the middle one is 0)."""
    return np.cos(np.pi * np.arange(n - 1, -1, -1) / (n - 1))


def piece_bounds(n_samples: int, sample_rate_hz: float) -> list[tuple[int, int]]:
    """Split a burst of ``n_samples`` into equal pieces of at most :data:`MAX_PIECE_S`."""
    n_pieces = int(np.ceil(n_samples / (MAX_PIECE_S * sample_rate_hz)))
    edges = np.linspace(0, n_samples, n_pieces + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]


def amplitude_for_cn0(cn0_dbhz: Array | float, sample_rate_hz: float, complex_samples: bool) -> Array:
    """Signal amplitude for unit-variance noise per real component that gives ``cn0_dbhz``."""
    factor = 2.0 if complex_samples else 4.0
    return np.sqrt(factor * 10.0 ** (np.asarray(cn0_dbhz, dtype=float) / 10.0) / sample_rate_hz)


def cn0_for_amplitude(amplitude: Array | float, sample_rate_hz: float, complex_samples: bool) -> Array:
    """Inverse of :func:`amplitude_for_cn0`, dB-Hz (-inf for zero amplitude)."""
    factor = 2.0 if complex_samples else 4.0
    a = np.asarray(amplitude, dtype=float)
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(a**2 * sample_rate_hz / factor)


@dataclass(frozen=True)
class Ray:
    """A reflected copy of a piece's signal (:mod:`.reflections`): its amplitude relative to the
    direct one (at mid piece) and its excess delay at the piece's nodes, s."""

    relative_amplitude: float
    excess_delay_s: Array


@dataclass(frozen=True)
class SignalPiece:
    """One satellite at one antenna over samples ``[n0, n1)`` of a burst.

    Polynomials (``numpy.polyval`` order, highest power first) in ``x = (t_rel - t_mid_s) / half_s``:
    ``phase_coef`` gives ``phi(t) - phase_int_cycles`` and ``chip_coef`` gives
    ``f_chip (t_rel - tau(t))`` (chips, unwrapped).
    """

    prn: int
    antenna: int
    n0: int
    n1: int
    t_mid_s: float
    half_s: float
    phase_int_cycles: float
    phase_coef: Array
    chip_coef: Array
    amplitude: float
    """Signal amplitude in units of the thermal-noise sigma (0 when blocked)."""
    reflections: tuple[tuple[float, Array], ...] = ()
    """Reflected rays: (relative amplitude, carrier offset polynomial in x, cycles)."""

    def x(self, t_rel_s: Array) -> Array:
        return (np.asarray(t_rel_s, dtype=float) - self.t_mid_s) / self.half_s

    def carrier_phase_cycles(self, t_rel_s: Array) -> Array:
        """``phi(t)``, cycles (excluding the IF term)."""
        return cast(Array, self.phase_int_cycles + np.polyval(self.phase_coef, self.x(t_rel_s)))

    def doppler_hz(self, t_rel_s: Array) -> Array:
        """``d phi / dt``, Hz."""
        return np.polyval(np.polyder(self.phase_coef), self.x(t_rel_s)) / self.half_s

    def doppler_rate_hz_s(self, t_rel_s: Array) -> Array:
        """``d^2 phi / dt^2``, Hz/s."""
        return np.polyval(np.polyder(self.phase_coef, 2), self.x(t_rel_s)) / self.half_s**2

    def chips(self, t_rel_s: Array) -> Array:
        """Unwrapped code chips ``f_chip (t_rel - tau)`` (negative: about -7e4 at a 20000 km range)."""
        return cast(Array, np.polyval(self.chip_coef, self.x(t_rel_s)))


@lru_cache(maxsize=4)
def _fit_matrix(node_x: tuple[float, ...]) -> tuple[Array, Array, float]:
    """``numpy.polyfit``'s scaled Vandermonde matrix, its column scales and ``rcond`` for the nodes."""
    x = np.asarray(node_x) + 0.0
    lhs = np.vander(x, POLY_DEGREE + 1)
    scale = np.sqrt((lhs * lhs).sum(axis=0))
    lhs /= scale
    return lhs, scale, len(x) * float(np.finfo(x.dtype).eps)


def _polyfit(node_x: Array, y: Array) -> Array:
    """``numpy.polyfit(node_x, y, POLY_DEGREE)`` for each row of ``y`` (shape ``(..., len(node_x))``,
    coefficients ``(..., POLY_DEGREE + 1)``): the same least-squares solve on the same matrix, every
    row a column of one right-hand side (so the same coefficients, bit for bit), the matrix made
    once per node set."""
    lhs, scale, rcond = _fit_matrix(tuple(float(v) for v in node_x))
    y = np.asarray(y) + 0.0
    c = np.linalg.lstsq(lhs, y.reshape(-1, y.shape[-1]).T, rcond)[0] / scale[:, None]
    return c.T.reshape(*y.shape[:-1], POLY_DEGREE + 1)


def piece_span(n0: NDArray[np.int64] | int, n1: NDArray[np.int64] | int, sample_rate_hz: float) -> tuple[Array, Array]:
    """``(t_mid_s, half_s)`` of pieces over samples ``[n0, n1)``: the middle and half length of
    their first-to-last sample span (at least half a sample)."""
    t_first, t_last = np.asarray(n0) / sample_rate_hz, (np.asarray(n1) - 1) / sample_rate_hz
    return 0.5 * (t_first + t_last), np.maximum(0.5 * (t_last - t_first), 0.5 / sample_rate_hz)


def fit_pieces(node_x: Array, t_nodes_s: Array, tau_s: Array, phi_cycles: Array) -> tuple[Array, Array, Array]:
    """``(phase_int_cycles, phase_coef, chip_coef)`` of :class:`SignalPiece` for pieces along the
    leading axes of ``tau_s`` and ``phi_cycles`` (``(..., len(node_x))``, at the receiver times
    ``t_nodes_s`` of the nodes ``node_x``): ``phase_int`` is ``phi`` at the middle node, rounded."""
    phase_int = np.round(phi_cycles[..., len(node_x) // 2])
    phase_coef = _polyfit(node_x, phi_cycles - phase_int[..., None])
    chip_coef = _polyfit(node_x, CA_CHIP_RATE_HZ * (t_nodes_s - tau_s))
    return phase_int, phase_coef, chip_coef


def ray_phase_coef(node_x: Array, excess_delay_s: Array) -> Array:
    """A reflected ray's carrier offset polynomial (cycles) through its excess delays at the nodes:
    it lags by ``f_L1 delay`` cycles plus the half cycle of the reflection (:mod:`.reflections`)."""
    return _polyfit(node_x, 0.5 - F_L1_HZ * np.asarray(excess_delay_s))


def fit_piece(
    prn: int,
    antenna: int,
    n0: int,
    n1: int,
    sample_rate_hz: float,
    node_x: Array,
    tau_s: Array,
    phi_cycles: Array,
    amplitude: float,
    rays: list[Ray] | None = None,
) -> SignalPiece:
    """The polynomials of one piece through ``tau`` and ``phi`` at the nodes ``node_x``
    (:func:`fit_pieces`), with each reflected ray's (:func:`ray_phase_coef`)."""
    t_mid, half = (float(v) for v in piece_span(n0, n1, sample_rate_hz))
    phase_int, phase_coef, chip_coef = fit_pieces(node_x, t_mid + half * node_x, tau_s, phi_cycles)
    reflections = tuple((r.relative_amplitude, ray_phase_coef(node_x, r.excess_delay_s)) for r in (rays or []))
    return SignalPiece(prn, antenna, n0, n1, t_mid, half, float(phase_int), phase_coef, chip_coef, float(amplitude),
                       reflections)


class NavBits:
    """Random 50 bit/s navigation data (+1/-1) per PRN, deterministic in the seed.

    Bit ``k`` of a PRN covers GPS (satellite) time ``[20 k, 20 k + 20)`` ms.
    """

    def __init__(self, seed: int, first_gps_s: float, last_gps_s: float, prns: list[int]) -> None:
        self.first_bit = int(np.floor(first_gps_s / NAV_BIT_PERIOD_S)) - 2
        n = int(np.ceil(last_gps_s / NAV_BIT_PERIOD_S)) + 2 - self.first_bit
        self._table = np.zeros((33, n), dtype=np.int8)  # row p: PRN p (rows of absent PRNs zero)
        self._bits: dict[int, NDArray[np.int8]] = {}
        for prn in prns:
            rng = np.random.default_rng([seed, 0x4E415642, prn])  # "NAVB"
            self._table[prn] = 1 - 2 * rng.integers(0, 2, n)
            self._bits[prn] = self._table[prn]
        self._table.setflags(write=False)

    def bits_of(self, prn: int) -> NDArray[np.int8]:
        """All bits of ``prn``; element ``i`` is bit number ``first_bit + i``."""
        return self._bits[prn]

    def table(self) -> NDArray[np.int8]:
        """Every PRN's bits, shape (33, n): row p is :meth:`bits_of` ``(p)`` (zeros for PRNs
        without bits), like :func:`spin_att_nodes.gnss.codes.ca_code_table`. Read-only."""
        return self._table

    def bits(self, prn: int, bit_index: NDArray[np.int64]) -> NDArray[np.int8]:
        """Data bits of ``prn`` for absolute bit numbers ``bit_index``."""
        return self._bits[prn][np.asarray(bit_index) - self.first_bit]


def bit_index(stamp_ms: int, chips: Array) -> NDArray[np.int64]:
    """Absolute data-bit numbers for unwrapped chips ``f_chip (t_rel - tau)`` after a ms stamp."""
    ms = np.floor_divide(np.floor(chips).astype(np.int64), CA_CODE_LENGTH)
    return np.floor_divide(stamp_ms + ms, MS_PER_BIT)


def reflection_grid_x() -> Array:
    """The normalised piece times of :func:`reflection_grids`: ``REFLECTION_GRID``
    points evenly over [-1, 1]."""
    return np.linspace(-1.0, 1.0, REFLECTION_GRID)


def reflection_grids(pieces: list[SignalPiece]) -> tuple[Array, Array]:
    """Each piece's rays' complex gain on the direct signal, ``g = 1 + sum_k a_k exp(j 2 pi c_k(x))``,
    as ``(|g|, unwrapped arg g in rad)``, shape ``(len(pieces), REFLECTION_GRID)``, on the points
    ``x`` = :func:`reflection_grid_x` of the piece: their excess paths (< 1 m, under 0.004 chip)
    leave the code as it is, so the reflections are a slowly varying amplitude and carrier-phase
    modulation, interpolated linearly between these points (the offsets change by hundredths of
    a cycle per piece).

    All pieces at once, ray ``k`` of every piece in step ``k`` of the sum (a piece with fewer rays
    adds zeros): the same operations, in the same order, as summing one piece's rays after the
    other (``numpy.polyval``'s Horner steps), so the same gains bit for bit.
    """
    x = reflection_grid_x()
    g_c = np.zeros((len(pieces), REFLECTION_GRID), dtype=np.complex128)
    for k in range(max((len(p.reflections) for p in pieces), default=0)):
        rays = [p.reflections[k] if k < len(p.reflections) else (0.0, np.zeros(POLY_DEGREE + 1)) for p in pieces]
        coef = np.array([c for _, c in rays])
        cycles = np.zeros_like(g_c, dtype=np.float64)
        for j in range(coef.shape[1]):
            cycles = cycles * x + coef[:, j, None]
        g_c = g_c + np.array([a for a, _ in rays])[:, None] * np.exp(2j * np.pi * cycles)
    g_c = 1.0 + g_c
    return np.abs(g_c), np.unwrap(np.angle(g_c), axis=-1)


def quantize(x: Array, bits_per_sample: int, threshold_sigma: float) -> NDArray[np.int8]:
    """AGC + quantiser: 2-bit sign/magnitude {-3,-1,1,3} at ``threshold_sigma * std(x)``, or sign
    (-1 where ``x < 0``, else 1; magnitude 3 where ``|x|`` exceeds the threshold)."""
    threshold = threshold_sigma * float(np.std(x)) if bits_per_sample != 1 else np.inf
    out = np.empty(np.shape(x), dtype=np.int8)
    _kernels()[2](np.asarray(x, dtype=np.float64).reshape(-1), threshold, out.reshape(-1))
    return out


def _quantize(x: Array, threshold: float, out: NDArray[np.int8]) -> None:
    """``out = sign(x) (3 if |x| > threshold else 1)``, ``sign(x) = -1 if x < 0 else 1`` (compiled
    by numba, :func:`_kernels`)."""
    for i in range(x.size):
        sign = np.int8(-1) if x[i] < 0.0 else np.int8(1)
        out[i] = sign * np.int8(3) if abs(x[i]) > threshold else sign


@dataclass(frozen=True)
class RayTable:
    """Every ray of a burst that carries signal (each piece's direct ray, then its random-phase
    multipath ray), in the order they add into the samples, as the arrays the kernels read.

    Per ray: ``antenna``, samples ``[n0, n1)``, the piece's ``t_mid_s``/``half_s``, its chip
    polynomial and its carrier polynomial with the IF folded in (:class:`SignalPiece`),
    ``amplitude``, ``delay_chips`` (code) and ``phase0_cycles`` (carrier) of the ray, the
    ``prn`` (row of the C/A and bit tables), and the piece's reflection grid (``gain_row``,
    -1 for none) into ``grid_abs``/``grid_cycles`` (``|g|`` and ``arg g / 2 pi``, and their
    interpolation slopes).
    """

    antenna: NDArray[np.int64]
    n0: NDArray[np.int64]
    n1: NDArray[np.int64]
    t_mid_s: Array
    half_s: Array
    chip_coef: Array
    phase_coef: Array
    amplitude: Array
    delay_chips: Array
    phase0_cycles: Array
    prn: NDArray[np.int64]
    gain_row: NDArray[np.int64]
    grid_abs: Array
    grid_cycles: Array
    slope_abs: Array
    slope_cycles: Array


def ray_table(pieces: list[SignalPiece], if_frequency_hz: float, multipath: tuple[float, float] | None,
              mp_phase: Array) -> RayTable:
    """The :class:`RayTable` of ``pieces`` (those with zero amplitude carry no signal: left out)."""
    rows: list[tuple[int, int, int, float, float, Array, Array, float, float, float, int, int]] = []
    reflecting: list[SignalPiece] = []
    for p in pieces:
        if p.amplitude <= 0.0:
            continue
        # fold the IF term f_IF (t_mid + half x) into the phase polynomial
        coef = p.phase_coef.copy()
        coef[-1] += if_frequency_hz * p.t_mid_s + p.phase_int_cycles
        coef[-2] += if_frequency_hz * p.half_s
        coef[-1] -= np.floor(coef[-1])
        gain_row = -1
        if p.reflections:
            gain_row = len(reflecting)
            reflecting.append(p)
        rays = [(p.amplitude, 0.0, 0.0)]
        if multipath is not None and multipath[0] > 0.0:
            rays.append((p.amplitude * multipath[0], multipath[1], float(mp_phase[p.antenna, p.prn])))
        rows += [(p.antenna, p.n0, p.n1, p.t_mid_s, p.half_s, p.chip_coef, coef, amp, delay, phase0, p.prn, gain_row)
                 for amp, delay, phase0 in rays]
    x_c = reflection_grid_x()
    g_abs, g_rad = reflection_grids(reflecting)
    g_cyc = g_rad / (2.0 * np.pi)
    col = list(zip(*rows, strict=True)) if rows else [()] * 12

    def ints(i: int) -> NDArray[np.int64]:
        return np.array(col[i], dtype=np.int64)

    def floats(i: int) -> Array:
        return np.array(col[i], dtype=np.float64)

    def poly(i: int) -> Array:
        return np.array(col[i], dtype=np.float64).reshape(-1, POLY_DEGREE + 1)

    return RayTable(ints(0), ints(1), ints(2), floats(3), floats(4), poly(5), poly(6), floats(7), floats(8),
                    floats(9), ints(10), ints(11), g_abs, g_cyc,
                    _slopes(x_c, g_abs), _slopes(x_c, g_cyc))


def _slopes(x: Array, f: Array) -> Array:
    """numpy.interp's slopes between the grid points (the same expression; it precomputes them
    for long inputs), with a zero one appended at the last point."""
    return np.concatenate([(f[:, 1:] - f[:, :-1]) / (x[1:] - x[:-1]), np.zeros((len(f), 1))], axis=1)


def _ray_terms(active: NDArray[np.int64], lo: int, hi: int, fs: float, n0: NDArray[np.int64],
               n1: NDArray[np.int64], t_mid: Array, half: Array, chip_coef: Array, phase_coef: Array,
               amplitude: Array, delay_chips: Array, phase0: Array, prn: NDArray[np.int64],
               gain_row: NDArray[np.int64], grid_x: Array, grid_abs: Array, grid_cycles: Array, slope_abs: Array,
               slope_cycles: Array, code: NDArray[np.int8], bits: NDArray[np.int8], first_bit: int, stamp_ms: int,
               arg: NDArray[np.float32], weight: Array) -> None:
    """For the rays ``active`` over samples ``[lo, hi)``: the carrier argument
    ``2 pi frac(phi_IF(x) + arg g / 2 pi + phase0)`` as float32 into ``arg`` and the weight
    ``a |g| c d`` into ``weight`` (row j: ray ``active[j]``; zero outside the ray's samples).

    The operations of the numpy formulation, sample by sample (module docstring): Horner
    polynomials in ``x``; the chip ``floor(chips) mod 1023`` and the bit ``floor((stamp + ms) /
    20 ms)`` (``ms`` = whole code periods), followed from sample to sample by integer steps;
    the reflection gain ``|g|`` and phase interpolated from the piece's grid as ``numpy.interp``
    does. Scalar loops, compiled by numba (:func:`_kernels`)."""
    two_pi = 2.0 * np.pi
    xs = np.empty(hi - lo)
    dx = np.empty(hi - lo)
    run_q = np.empty(grid_x.size + 1, dtype=np.int64)
    run_start = np.empty(grid_x.size + 2, dtype=np.int64)
    n_runs = 0
    chips = np.empty(hi - lo)
    total = np.empty(hi - lo)
    sign_of_chip = np.empty(hi - lo + 2, dtype=np.int8)  # a block's chips span fewer than its samples
    last = grid_x.size - 1
    x_of = -1  # the ray whose piece times xs (and jg, dx) hold
    for j in range(active.size):
        r = active[j]
        a0, a1 = max(lo, n0[r]), min(hi, n1[r])
        for i in range(lo, a0):
            arg[j, i - lo] = 0.0
            weight[j, i - lo] = 0.0
        for i in range(a1, hi):
            arg[j, i - lo] = 0.0
            weight[j, i - lo] = 0.0
        if x_of < 0 or n0[x_of] != n0[r] or n1[x_of] != n1[r] or t_mid[x_of] != t_mid[r] or half[x_of] != half[r]:
            # x, and numpy.interp's interval q and offset x - x_q (0 at and beyond the ends), as
            # runs of samples in one interval: run u holds samples [run_start[u], run_start[u + 1])
            x_of, q, n_runs = r, 0, 0
            for i in range(a0, a1):
                x = (i / fs - t_mid[r]) / half[r]
                xs[i - lo] = x
                if x < grid_x[0]:
                    q_i, dx[i - lo] = 0, 0.0
                elif x >= grid_x[last]:
                    q_i, dx[i - lo] = last, 0.0
                else:
                    while x >= grid_x[q + 1]:
                        q += 1
                    q_i, dx[i - lo] = q, x - grid_x[q]
                if n_runs == 0 or q_i != run_q[n_runs - 1]:
                    run_q[n_runs], run_start[n_runs] = q_i, i - lo
                    n_runs += 1
            run_start[n_runs] = a1 - lo
        # the polynomials (coefficients in locals, no branches: vectorised by the compiler)
        c0, c1, c2, c3, c4 = chip_coef[r, 0], chip_coef[r, 1], chip_coef[r, 2], chip_coef[r, 3], chip_coef[r, 4]
        p0, p1, p2, p3, p4 = phase_coef[r, 0], phase_coef[r, 1], phase_coef[r, 2], phase_coef[r, 3], phase_coef[r, 4]
        delay = delay_chips[r]
        for m in range(a0 - lo, a1 - lo):
            x = xs[m]
            chips[m] = (((c0 * x + c1) * x + c2) * x + c3) * x + c4 - delay
            total[m] = (((p0 * x + p1) * x + p2) * x + p3) * x + p4
        if a1 <= a0:
            continue
        lowest, highest = chips[a0 - lo], chips[a0 - lo]  # (a loop of its own: the one above vectorises)
        for m in range(a0 - lo + 1, a1 - lo):
            lowest, highest = min(lowest, chips[m]), max(highest, chips[m])
        # c d for every whole chip k the block reaches: code[k mod 1023] bit[floor((stamp + k // 1023) / 20 ms)]
        k_min = int(np.floor(lowest))
        k_span = int(np.floor(highest)) - k_min + 1
        if k_span > sign_of_chip.size:
            sign_of_chip = np.empty(k_span, dtype=np.int8)
        code_r, bits_r = code[prn[r]], bits[prn[r]]
        ms = k_min // CA_CODE_LENGTH
        index = k_min - CA_CODE_LENGTH * ms
        for n in range(k_span):
            if index == CA_CODE_LENGTH:
                index, ms = 0, ms + 1
            sign_of_chip[n] = code_r[index] * bits_r[(stamp_ms + ms) // MS_PER_BIT - first_bit]
            index += 1
        g = gain_row[r]
        arg_j, weight_j = arg[j], weight[j]
        amp, phase = amplitude[r], phase0[r]
        if g >= 0:  # the reflection gain: |g| into the weight, arg g / 2 pi onto the carrier
            for u in range(n_runs):
                q = run_q[u]
                s_abs, f_abs, s_cyc, f_cyc = slope_abs[g, q], grid_abs[g, q], slope_cycles[g, q], grid_cycles[g, q]
                for m in range(run_start[u], run_start[u + 1]):
                    frac = total[m] + (s_cyc * dx[m] + f_cyc) + phase
                    frac -= np.floor(frac)
                    arg_j[m] = np.float32(two_pi * frac)
                    weight_j[m] = amp * (s_abs * dx[m] + f_abs) * sign_of_chip[int(np.floor(chips[m])) - k_min]
        else:
            for m in range(a0 - lo, a1 - lo):
                frac = total[m] + phase
                frac -= np.floor(frac)
                arg_j[m] = np.float32(two_pi * frac)
                weight_j[m] = amp * 1.0 * sign_of_chip[int(np.floor(chips[m])) - k_min]


def _accumulate(active: NDArray[np.int64], lo: int, hi: int, antenna: NDArray[np.int64], n0: NDArray[np.int64],
                n1: NDArray[np.int64], weight: Array, carrier: NDArray[np.float32], out: Array) -> None:
    """``out[antenna, i] += weight * carrier`` for the rays ``active`` (in their order, each over
    its own samples) and the samples ``i`` in ``[lo, hi)``."""
    for j in range(active.size):
        r = active[j]
        out_a, weight_j, carrier_j = out[antenna[r]], weight[j], carrier[j]
        for i in range(max(lo, n0[r]), min(hi, n1[r])):
            out_a[i] += weight_j[i - lo] * carrier_j[i - lo]


@lru_cache(maxsize=1)
def _kernels() -> tuple[Callable[..., None], Callable[..., None], Callable[..., None]]:
    """:func:`_ray_terms`, :func:`_accumulate` and :func:`_quantize` compiled by numba on first use
    (without the GIL, so that blocks run on every core; cached on disk: later processes load them)."""
    import numba  # here: only a process that synthesises samples pays for the import

    def jit(f: Callable[..., None]) -> Callable[..., None]:
        return cast(Callable[..., None], numba.njit(cache=True, nogil=True)(f))

    return jit(_ray_terms), jit(_accumulate), jit(_quantize)


def threads() -> int:
    """Threads for the samples: one per usable core, or ``OMP_NUM_THREADS`` when set (a campaign
    worker, one per core, has 1)."""
    return int(os.environ.get("OMP_NUM_THREADS") or len(os.sched_getaffinity(0)))


@lru_cache(maxsize=1)
def _block_pool() -> ThreadPoolExecutor:
    """The threads of :func:`synthesize`'s blocks (:func:`threads`); a forked child makes its own
    (the parent's threads do not exist there)."""
    return ThreadPoolExecutor(max_workers=threads())


os.register_at_fork(after_in_child=_block_pool.cache_clear)


def synthesize(
    pieces: list[SignalPiece],
    n_antennas: int,
    n_samples: int,
    sample_rate_hz: float,
    if_frequency_hz: float,
    stamp_ms: int,
    nav_bits: NavBits,
    complex_samples: bool,
    rng: np.random.Generator,
    multipath: tuple[float, float] | None = None,
) -> Samples:
    """Noisy (unquantised) samples, shape (n_antennas, n_samples) real or complex.

    ``multipath`` = (relative amplitude, excess delay in chips) adds one delayed ray per
    satellite with a random carrier phase (not part of the truth); the pieces' own reflected
    rays (vehicle multipath, :func:`reflection_grids`) are added too.

    Blocks of :data:`BLOCK_SAMPLES` samples are computed in parallel (one thread per core): per
    block, the compiled :func:`_ray_terms` gives every ray's float32 carrier argument and weight,
    numpy's float32 ``cos`` (or ``exp(j arg)``) the carrier, and :func:`_accumulate` adds the
    rays in order, so the result does not depend on the number of threads.
    """
    dtype = np.complex128 if complex_samples else np.float64
    out: Samples = np.zeros((n_antennas, n_samples), dtype=dtype)
    mp_phase = rng.uniform(0.0, 1.0, size=(n_antennas, 33))
    rays = ray_table(pieces, if_frequency_hz, multipath, mp_phase)
    if rays.n0.size:
        terms, accumulate, _ = _kernels()
        code, bits = ca_code_table(), nav_bits.table()
        grid_x = reflection_grid_x()
        rails = (out.real, out.imag) if complex_samples else (out,)

        def block(lo: int) -> None:
            hi = min(lo + BLOCK_SAMPLES, n_samples)
            active = np.flatnonzero((rays.n0 < hi) & (rays.n1 > lo))
            arg = np.empty((active.size, hi - lo), dtype=np.float32)
            weight = np.empty((active.size, hi - lo))
            terms(active, lo, hi, sample_rate_hz, rays.n0, rays.n1, rays.t_mid_s, rays.half_s, rays.chip_coef,
                  rays.phase_coef, rays.amplitude, rays.delay_chips, rays.phase0_cycles, rays.prn, rays.gain_row,
                  grid_x, rays.grid_abs, rays.grid_cycles, rays.slope_abs, rays.slope_cycles, code, bits,
                  nav_bits.first_bit, stamp_ms, arg, weight)
            if complex_samples:
                phasor = np.exp(1j * arg)  # complex64, as the old path's exp(1j * float32)
                carriers: tuple[NDArray[np.float32], ...] = (phasor.real, phasor.imag)
            else:
                carriers = (np.cos(arg, out=arg),)
            for rail, carrier in zip(rails, carriers, strict=True):
                accumulate(active, lo, hi, rays.antenna, rays.n0, rays.n1, weight, carrier, rail)

        list(_block_pool().map(block, range(0, n_samples, BLOCK_SAMPLES)))
    noise = rng.standard_normal((n_antennas, n_samples))
    if complex_samples:
        out += noise + 1j * rng.standard_normal((n_antennas, n_samples))
    else:
        out += noise
    return out


@lru_cache(maxsize=4)
def _chain_responses(n: int, complex_samples: bool, sample_rate_hz: float, if_frequency_hz: float,
                     bandwidth_hz: float, order: int, delays_s: tuple[float, ...]) -> tuple[int, NDArray[np.complex128]]:
    """Each chain's circular impulse response (length ``n``) as the spectrum of a linear
    convolution of length ``m >= 2 n - 1`` (a fast FFT size): ``(m, spectra (chains, m or m/2+1))``."""
    if complex_samples:
        f = np.fft.fftfreq(n, 1.0 / sample_rate_hz)
        offset = f - if_frequency_hz
    else:
        f = np.fft.rfftfreq(n, 1.0 / sample_rate_hz)
        offset = np.abs(f) - if_frequency_hz
    gain = 1.0 / np.sqrt(1.0 + (offset / (0.5 * bandwidth_hz)) ** (2 * order))
    response = gain * np.exp(-2j * np.pi * f * np.asarray(delays_s, dtype=float)[:, None])
    m = sp_fft.next_fast_len(2 * n - 1, real=not complex_samples)
    if complex_samples:
        return m, sp_fft.fft(sp_fft.ifft(response, axis=-1), m, axis=-1)
    return m, sp_fft.rfft(sp_fft.irfft(response, n, axis=-1), m, axis=-1)


def band_limit(samples: Samples, sample_rate_hz: float, if_frequency_hz: float, bandwidth_hz: float, order: int,
               delays_s: Array) -> Samples:
    """Each antenna chain's band-pass filter and group delay, applied to its (unquantised) samples.

    Zero-phase Butterworth magnitude ``|H(f)| = 1 / sqrt(1 + ((|f| - f_IF) / (B / 2))^(2 order))``
    about the IF (``f`` on the burst's FFT grid; for complex samples ``f - f_IF`` signed), times
    the chain's delay ``exp(-j 2 pi f delay)``. The filter's common group delay would act as a
    receiver clock bias on every signal alike, so only the differential delay is modelled; the
    filter is applied circularly over the burst (its impulse response, ~1 us, is far shorter).

    Computed as the circular convolution with the response's impulse response ``h``: the linear
    convolution by FFTs of a fast length ``m >= 2 n - 1`` (n itself, 130279 samples, is prime),
    folded back onto n samples (the same result as filtering on the n-point grid, to rounding).
    """
    x = np.asarray(samples)
    n = x.shape[-1]
    delays = tuple(float(d) for d in np.asarray(delays_s, dtype=float).reshape(-1))
    complex_samples = np.iscomplexobj(x)
    m, spectra = _chain_responses(n, complex_samples, float(sample_rate_hz), float(if_frequency_hz),
                                  float(bandwidth_hz), int(order), delays)
    workers = threads()
    linear: Samples
    if complex_samples:
        spectrum = sp_fft.fft(x, m, axis=-1, workers=workers)
        spectrum *= spectra
        linear = sp_fft.ifft(spectrum, axis=-1, workers=workers, overwrite_x=True)
    else:
        spectrum = sp_fft.rfft(x.real, m, axis=-1, workers=workers)
        spectrum *= spectra
        linear = sp_fft.irfft(spectrum, m, axis=-1, workers=workers, overwrite_x=True)
    out = linear[..., :n]  # (a view: the fold below adds the disjoint tail in place)
    out[..., : n - 1] += linear[..., n : 2 * n - 1]
    return out


def quantize_burst(samples: Samples, bits_per_sample: int, threshold_sigma: float) -> NDArray[np.int8]:
    """Quantise per antenna (and per I/Q rail): (n_antennas, n) real -> int8, complex -> (.., n, 2)."""
    if np.iscomplexobj(samples):
        rails = [samples.real, samples.imag]
        q = np.stack([np.stack([quantize(r[a], bits_per_sample, threshold_sigma) for a in range(len(r))]) for r in rails], -1)
        return np.ascontiguousarray(q)
    return np.stack([quantize(samples[a], bits_per_sample, threshold_sigma) for a in range(len(samples))])
