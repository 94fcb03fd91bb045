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
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.constants import CA_CHIP_RATE_HZ, CA_CODE_LENGTH, NAV_BIT_PERIOD_S
from spin_att_nodes.gnss.codes import ca_code_table

Array = NDArray[np.float64]
Samples = NDArray[np.float64 | np.complex128]
"""Real (float64) or complex (complex128) IF samples."""
POLY_DEGREE = 4
NODES_PER_PIECE = POLY_DEGREE + 1
MAX_PIECE_S = 0.025
MS_PER_BIT = round(NAV_BIT_PERIOD_S * 1000)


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
) -> SignalPiece:
    """The polynomials of one piece through ``tau`` and ``phi`` at the nodes ``node_x``."""
    t_first, t_last = n0 / sample_rate_hz, (n1 - 1) / sample_rate_hz
    t_mid, half = 0.5 * (t_first + t_last), max(0.5 * (t_last - t_first), 0.5 / sample_rate_hz)
    t_nodes = t_mid + half * node_x
    phase_int = float(np.round(phi_cycles[len(phi_cycles) // 2]))
    phase_coef = np.polyfit(node_x, phi_cycles - phase_int, POLY_DEGREE)
    chip_coef = np.polyfit(node_x, CA_CHIP_RATE_HZ * (t_nodes - tau_s), POLY_DEGREE)
    return SignalPiece(prn, antenna, n0, n1, t_mid, half, phase_int, phase_coef, chip_coef, float(amplitude))


class NavBits:
    """Random 50 bit/s navigation data (+1/-1) per PRN, deterministic in the seed.

    Bit ``k`` of a PRN covers GPS (satellite) time ``[20 k, 20 k + 20)`` ms.
    """

    def __init__(self, seed: int, first_gps_s: float, last_gps_s: float, prns: list[int]) -> None:
        self.first_bit = int(np.floor(first_gps_s / NAV_BIT_PERIOD_S)) - 2
        n = int(np.ceil(last_gps_s / NAV_BIT_PERIOD_S)) + 2 - self.first_bit
        self._bits: dict[int, NDArray[np.int8]] = {}
        for prn in prns:
            rng = np.random.default_rng([seed, 0x4E415642, prn])  # "NAVB"
            self._bits[prn] = (1 - 2 * rng.integers(0, 2, n)).astype(np.int8)

    def bits_of(self, prn: int) -> NDArray[np.int8]:
        """All bits of ``prn``; element ``i`` is bit number ``first_bit + i``."""
        return self._bits[prn]

    def bits(self, prn: int, bit_index: NDArray[np.int64]) -> NDArray[np.int8]:
        """Data bits of ``prn`` for absolute bit numbers ``bit_index``."""
        return self._bits[prn][np.asarray(bit_index) - self.first_bit]


def bit_index(stamp_ms: int, chips: Array) -> NDArray[np.int64]:
    """Absolute data-bit numbers for unwrapped chips ``f_chip (t_rel - tau)`` after a ms stamp."""
    ms = np.floor_divide(np.floor(chips).astype(np.int64), CA_CODE_LENGTH)
    return np.floor_divide(stamp_ms + ms, MS_PER_BIT)


def _horner(coef: Array, x: Array) -> Array:
    """``numpy.polyval(coef, x)`` (same operations, same result) without temporaries."""
    y = np.full(x.shape, coef[0])
    for c in coef[1:]:
        y *= x
        y += c
    return y


def _code_times_bits(
    code: NDArray[np.int8], bits: NDArray[np.int8], first_bit: int, chips: Array, stamp_ms: int
) -> NDArray[np.int8]:
    """``c(t) d(t)`` for unwrapped chips (increasing in time); same result as indexing the code
    with ``floor(chips) mod 1023`` and the bits with :func:`bit_index`, in float arithmetic
    (exact for integer-valued floats below 2^53) and with the few bit edges found by search."""
    k = np.floor(chips)
    ms = np.floor(k / CA_CODE_LENGTH)
    out = code[(k - CA_CODE_LENGTH * ms).astype(np.intp)]
    # data bit number changes where stamp_ms + ms crosses a multiple of 20 ms
    bit_lo = (stamp_ms + int(ms[0])) // MS_PER_BIT
    bit_hi = (stamp_ms + int(ms[-1])) // MS_PER_BIT
    edges_ms = np.arange(bit_lo + 1, bit_hi + 1) * MS_PER_BIT - stamp_ms
    starts = np.concatenate([[0], np.searchsorted(ms, edges_ms, side="left"), [len(ms)]])
    for j, bit in enumerate(range(bit_lo, bit_hi + 1)):
        if bits[bit - first_bit] < 0:
            out[starts[j] : starts[j + 1]] *= -1
    return out


def quantize(x: Array, bits_per_sample: int, threshold_sigma: float) -> NDArray[np.int8]:
    """AGC + quantiser: 2-bit sign/magnitude {-3,-1,1,3} at ``threshold_sigma * std(x)``, or sign."""
    sign = np.where(x < 0.0, np.int8(-1), np.int8(1)).astype(np.int8)
    if bits_per_sample == 1:
        return sign
    threshold = threshold_sigma * float(np.std(x))
    return (sign * np.where(np.abs(x) > threshold, np.int8(3), np.int8(1))).astype(np.int8)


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
    satellite with a random carrier phase (not part of the truth).
    """
    code_table = ca_code_table()
    dtype = np.complex128 if complex_samples else np.float64
    out: Samples = np.zeros((n_antennas, n_samples), dtype=dtype)
    x_cache: dict[tuple[int, int], Array] = {}
    mp_phase = rng.uniform(0.0, 1.0, size=(n_antennas, 33))
    for p in pieces:
        if p.amplitude <= 0.0:
            continue
        key = (p.n0, p.n1)
        if key not in x_cache:
            x_cache[key] = p.x(np.arange(p.n0, p.n1) / sample_rate_hz)
        x = x_cache[key]
        # fold the IF term f_IF (t_mid + half x) into the phase polynomial
        coef = p.phase_coef.copy()
        coef[-1] += if_frequency_hz * p.t_mid_s + p.phase_int_cycles
        coef[-2] += if_frequency_hz * p.half_s
        coef[-1] -= np.floor(coef[-1])
        rays = [(p.amplitude, 0.0, 0.0)]
        if multipath is not None and multipath[0] > 0.0:
            rays.append((p.amplitude * multipath[0], multipath[1], mp_phase[p.antenna, p.prn]))
        chips0 = _horner(p.chip_coef, x)
        total = _horner(coef, x)
        for amp, delay_chips, phase0 in rays:
            sign = _code_times_bits(code_table[p.prn], nav_bits.bits_of(p.prn), nav_bits.first_bit,
                                    chips0 - delay_chips, stamp_ms)
            frac = total + phase0
            frac -= np.floor(frac)
            arg = (2.0 * np.pi * frac).astype(np.float32)
            if complex_samples:
                out[p.antenna, p.n0 : p.n1] += amp * sign * np.exp(1j * arg)
            else:
                out[p.antenna, p.n0 : p.n1] += (amp * sign) * np.cos(arg)
    noise = rng.standard_normal((n_antennas, n_samples))
    if complex_samples:
        out += noise + 1j * rng.standard_normal((n_antennas, n_samples))
    else:
        out += noise
    return out


def quantize_burst(samples: Samples, bits_per_sample: int, threshold_sigma: float) -> NDArray[np.int8]:
    """Quantise per antenna (and per I/Q rail): (n_antennas, n) real -> int8, complex -> (.., n, 2)."""
    if np.iscomplexobj(samples):
        rails = [samples.real, samples.imag]
        q = np.stack([np.stack([quantize(r[a], bits_per_sample, threshold_sigma) for a in range(len(r))]) for r in rails], -1)
        return np.ascontiguousarray(q)
    return np.stack([quantize(samples[a], bits_per_sample, threshold_sigma) for a in range(len(samples))])
