"""The simulator's IF synthesis and RF-chain filter as they were before the speed work of issue
14, kept as the reference that :mod:`test_sim_fast_path` compares the fast path against (same
samples, same bag bytes).

* :func:`reflection_gain`: a piece's reflected rays as a complex gain, from 65 grid points
  interpolated to every sample, then split again into magnitude and angle;
* :func:`reflection_grid`: one piece's gain grid ``(|g|, unwrapped arg g)`` (the fast path makes
  every piece's at once);
* :func:`quantize`: the AGC and quantiser in numpy (``where`` on the signs and magnitudes);
* :func:`synthesize`: one satellite-antenna piece at a time, numpy temporaries over the samples;
* :func:`band_limit`: the Butterworth band-pass by a length-n FFT (n = 130279 is prime: Bluestein);
* :func:`rigid_body_derivative`: the truth dynamics' derivative with ``numpy.cross`` (and
  ``numpy.polyfit`` itself for the pieces' polynomials);
* :func:`geometry_burst`: ``SignalGeometry.burst`` fitting one piece at a time with ``numpy.polyfit``;
* :func:`piece_values`: the truth pieces evaluated one (antenna, PRN) and one piece at a time
  with :class:`SignalPiece`'s own methods.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.constants import C_M_S, CA_CHIP_RATE_HZ, CA_CODE_LENGTH, F_L1_HZ
from spin_att_nodes.gnss.codes import ca_code_table
from spin_att_nodes.sim import antennas as ant
from spin_att_nodes.sim.geometry import BurstSignals, SignalGeometry, TrackInfo
from spin_att_nodes.sim.ifgen import MS_PER_BIT, POLY_DEGREE, REFLECTION_GRID, NavBits, SignalPiece, amplitude_for_cn0

Array = NDArray[np.float64]


def reflection_gain(p: SignalPiece, x: Array) -> Array:
    """``1 + sum_k a_k exp(j 2 pi c_k(x))`` on 65 points, interpolated linearly to ``x``."""
    x_c = np.linspace(-1.0, 1.0, REFLECTION_GRID)
    g_c = 1.0 + sum(a * np.exp(2j * np.pi * np.polyval(c, x_c)) for a, c in p.reflections)
    return np.interp(x, x_c, np.abs(g_c)) * np.exp(1j * np.interp(x, x_c, np.unwrap(np.angle(g_c))))


def reflection_grid(p: SignalPiece) -> tuple[Array, Array]:
    """``g = 1 + sum_k a_k exp(j 2 pi c_k(x))`` on the 65 grid points as ``(|g|, unwrapped arg g)``."""
    g_c = 1.0 + sum(a * np.exp(2j * np.pi * np.polyval(c, np.linspace(-1.0, 1.0, REFLECTION_GRID)))
                    for a, c in p.reflections)
    return np.abs(g_c), np.unwrap(np.angle(g_c))


def quantize(x: Array, bits_per_sample: int, threshold_sigma: float) -> NDArray[np.int8]:
    """2-bit sign/magnitude {-3,-1,1,3} at ``threshold_sigma * std(x)``, or the sign."""
    sign = np.where(x < 0.0, np.int8(-1), np.int8(1)).astype(np.int8)
    if bits_per_sample == 1:
        return sign
    threshold = threshold_sigma * float(np.std(x))
    return (sign * np.where(np.abs(x) > threshold, np.int8(3), np.int8(1))).astype(np.int8)


def _horner(coef: Array, x: Array) -> Array:
    y = np.full(x.shape, coef[0])
    for c in coef[1:]:
        y *= x
        y += c
    return y


def _code_times_bits(code: NDArray[np.int8], bits: NDArray[np.int8], first_bit: int, chips: Array,
                     stamp_ms: int) -> NDArray[np.int8]:
    k = np.floor(chips)
    ms = np.floor(k / CA_CODE_LENGTH)
    out = code[(k - CA_CODE_LENGTH * ms).astype(np.intp)]
    bit_lo = (stamp_ms + int(ms[0])) // MS_PER_BIT
    bit_hi = (stamp_ms + int(ms[-1])) // MS_PER_BIT
    edges_ms = np.arange(bit_lo + 1, bit_hi + 1) * MS_PER_BIT - stamp_ms
    starts = np.concatenate([[0], np.searchsorted(ms, edges_ms, side="left"), [len(ms)]])
    for j, bit in enumerate(range(bit_lo, bit_hi + 1)):
        if bits[bit - first_bit] < 0:
            out[starts[j] : starts[j + 1]] *= -1
    return out


def synthesize(pieces: list[SignalPiece], n_antennas: int, n_samples: int, sample_rate_hz: float,
               if_frequency_hz: float, stamp_ms: int, nav_bits: NavBits, complex_samples: bool,
               rng: np.random.Generator, multipath: tuple[float, float] | None = None) -> NDArray[np.generic]:
    code_table = ca_code_table()
    dtype = np.complex128 if complex_samples else np.float64
    out: NDArray[np.generic] = np.zeros((n_antennas, n_samples), dtype=dtype)
    x_cache: dict[tuple[int, int], Array] = {}
    mp_phase = rng.uniform(0.0, 1.0, size=(n_antennas, 33))
    for p in pieces:
        if p.amplitude <= 0.0:
            continue
        key = (p.n0, p.n1)
        if key not in x_cache:
            x_cache[key] = p.x(np.arange(p.n0, p.n1) / sample_rate_hz)
        x = x_cache[key]
        coef = p.phase_coef.copy()
        coef[-1] += if_frequency_hz * p.t_mid_s + p.phase_int_cycles
        coef[-2] += if_frequency_hz * p.half_s
        coef[-1] -= np.floor(coef[-1])
        rays = [(p.amplitude, 0.0, 0.0)]
        if multipath is not None and multipath[0] > 0.0:
            rays.append((p.amplitude * multipath[0], multipath[1], mp_phase[p.antenna, p.prn]))
        chips0 = _horner(p.chip_coef, x)
        total = _horner(coef, x)
        gain: Array | float = 1.0
        if p.reflections:
            g = reflection_gain(p, x)
            gain, total = np.abs(g), total + np.angle(g) / (2.0 * np.pi)
        for amp, delay_chips, phase0 in rays:
            sign = _code_times_bits(code_table[p.prn], nav_bits.bits_of(p.prn), nav_bits.first_bit,
                                    chips0 - delay_chips, stamp_ms)
            frac = total + phase0
            frac -= np.floor(frac)
            arg = (2.0 * np.pi * frac).astype(np.float32)
            if complex_samples:
                out[p.antenna, p.n0 : p.n1] += amp * gain * sign * np.exp(1j * arg)
            else:
                out[p.antenna, p.n0 : p.n1] += (amp * gain * sign) * np.cos(arg)
    noise = rng.standard_normal((n_antennas, n_samples))
    if complex_samples:
        out += noise + 1j * rng.standard_normal((n_antennas, n_samples))
    else:
        out += noise
    return out


def band_limit(samples: NDArray[np.generic], sample_rate_hz: float, if_frequency_hz: float, bandwidth_hz: float,
               order: int, delays_s: Array) -> NDArray[np.generic]:
    n = samples.shape[-1]
    if np.iscomplexobj(samples):
        f = np.fft.fftfreq(n, 1.0 / sample_rate_hz)
        offset = f - if_frequency_hz
        spectrum = np.fft.fft(samples, axis=-1)
    else:
        f = np.fft.rfftfreq(n, 1.0 / sample_rate_hz)
        offset = np.abs(f) - if_frequency_hz
        spectrum = np.fft.rfft(samples, axis=-1)
    gain = 1.0 / np.sqrt(1.0 + (offset / (0.5 * bandwidth_hz)) ** (2 * order))
    shaped = spectrum * gain * np.exp(-2j * np.pi * f * np.asarray(delays_s, dtype=float)[:, None])
    return np.fft.ifft(shaped, axis=-1) if np.iscomplexobj(samples) else np.fft.irfft(shaped, n, axis=-1)


def rigid_body_derivative(y: Array, inertia_kg_m2: Array, dissipation_kg_m2_s: float) -> Array:
    """``sim/rigid_body.derivative`` with ``numpy.cross``."""
    from spin_att_nodes.attitude import quaternion as quat

    q, omega = y[:4], y[4:]
    h = inertia_kg_m2 * omega
    tau = -dissipation_kg_m2_s * (omega - (omega @ h) / (h @ h) * h)
    omega_dot = (-np.cross(omega, h) + tau) / inertia_kg_m2
    q_dot = 0.5 * quat.multiply(q, np.concatenate([omega, [0.0]]))
    return np.concatenate([q_dot, omega_dot])


def fit_piece(prn: int, antenna: int, n0: int, n1: int, fs: float, node_x: Array, tau_s: Array, phi_cycles: Array,
              amplitude: float, rays: list[tuple[float, Array]]) -> SignalPiece:
    """One piece's polynomials by ``numpy.polyfit``; ``rays`` as (relative amplitude, excess delay s)."""
    t_first, t_last = n0 / fs, (n1 - 1) / fs
    t_mid, half = 0.5 * (t_first + t_last), max(0.5 * (t_last - t_first), 0.5 / fs)
    t_nodes = t_mid + half * node_x
    phase_int = float(np.round(phi_cycles[len(phi_cycles) // 2]))
    phase_coef = np.polyfit(node_x, phi_cycles - phase_int, POLY_DEGREE)
    chip_coef = np.polyfit(node_x, CA_CHIP_RATE_HZ * (t_nodes - tau_s), POLY_DEGREE)
    reflections = tuple((a, np.polyfit(node_x, 0.5 - F_L1_HZ * np.asarray(d), POLY_DEGREE)) for a, d in rays)
    return SignalPiece(prn, antenna, n0, n1, t_mid, half, phase_int, phase_coef, chip_coef, float(amplitude), reflections)


def geometry_burst(self: SignalGeometry, burst_index: int) -> BurstSignals:
    """``SignalGeometry.burst`` as it was: one :func:`fit_piece` per piece."""
    sc = self.scenario
    fs = sc.front_end.sample_rate_hz
    mid_node, mid_piece = len(self.node_x) // 2, len(self.bounds) // 2
    cutoff_deg = sc.antennas.blockage_cutoff_deg
    complex_samples = sc.front_end.encoding == "complex"
    pieces: list[SignalPiece] = []
    info: dict[tuple[int, int], TrackInfo] = {}
    los: dict[int, Array] = {}
    for (a, prn), tau in self.tau_s.items():
        if not self.above_limb[prn][burst_index]:
            continue
        los[prn] = self.los_eci[prn][burst_index]
        off_deg = np.degrees(self.off_rad[(a, prn)][burst_index, :, mid_node])
        cn0 = sc.front_end.cn0_boresight_dbhz + ant.gain_db(np.radians(off_deg), sc.antennas.gain_rolloff_db_at_90_deg)
        amp = np.where(off_deg > cutoff_deg, 0.0, amplitude_for_cn0(cn0, fs, complex_samples))
        phi = self.phi_cycles[(a, prn)][burst_index]
        for i, (n0, n1) in enumerate(self.bounds):
            rays = [(float(rel[burst_index, i, mid_node]), path[burst_index, i] / C_M_S)
                    for rel, path in self.rays[(a, prn)] if rel[burst_index, i, mid_node] > 0.0]
            pieces.append(fit_piece(prn, a, n0, n1, fs, self.node_x, tau[burst_index, i], phi[i], float(amp[i]), rays))
        blocked = bool(off_deg[mid_piece] > cutoff_deg)
        reason = (f"blocked by the body: {off_deg[mid_piece]:.1f} deg off boresight > cutoff "
                  f"{cutoff_deg:g} deg") if blocked else ""
        info[(a, prn)] = TrackInfo(not blocked, reason, float(off_deg[mid_piece]), float(cn0[mid_piece]))
    stamp_ns = self.start_ns + round(self.offsets_s[burst_index] * 1000.0) * 1_000_000
    return BurstSignals(burst_index, stamp_ns, self.offsets_s[burst_index], self.n_samples, pieces, info, los)


def _one_key_values(pieces: list[SignalPiece], t_rel: Array, sample_rate_hz: float) -> dict[str, Array]:
    starts = np.array([p.n0 for p in pieces]) / sample_rate_hz
    which = np.clip(np.searchsorted(starts, t_rel, side="right") - 1, 0, len(pieces) - 1)
    out = {k: np.empty(len(t_rel)) for k in ("phase_int", "phase_frac", "doppler", "rate", "chips", "amp")}
    for i, p in enumerate(pieces):
        m = which == i
        t = t_rel[m]
        out["phase_int"][m] = p.phase_int_cycles
        out["phase_frac"][m] = p.carrier_phase_cycles(t) - p.phase_int_cycles
        out["doppler"][m] = p.doppler_hz(t)
        out["rate"][m] = p.doppler_rate_hz_s(t)
        out["chips"][m] = p.chips(t)
        out["amp"][m] = p.amplitude
    return out


def piece_values(pieces: list[list[SignalPiece]], t_rel: Array, sample_rate_hz: float) -> dict[str, Array]:
    """The truth's piece values one (antenna, PRN) and one piece at a time, stacked."""
    each = [_one_key_values(pcs, t_rel, sample_rate_hz) for pcs in pieces]
    return {k: np.stack([v[k] for v in each]) for k in each[0]}
