"""The simulator's IF synthesis and RF-chain filter as they were before the speed work of issue
14, kept as the reference that :mod:`test_sim_fast_path` compares the fast path against (same
samples, same bag bytes).

* :func:`reflection_gain`: a piece's reflected rays as a complex gain, from 65 grid points
  interpolated to every sample, then split again into magnitude and angle;
* :func:`synthesize`: one satellite-antenna piece at a time, numpy temporaries over the samples;
* :func:`band_limit`: the Butterworth band-pass by a length-n FFT (n = 130279 is prime: Bluestein);
* :func:`rigid_body_derivative`: the truth dynamics' derivative with ``numpy.cross`` (and
  ``numpy.polyfit`` itself for the pieces' polynomials).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.constants import CA_CODE_LENGTH
from spin_att_nodes.gnss.codes import ca_code_table
from spin_att_nodes.sim.ifgen import MS_PER_BIT, REFLECTION_GRID, NavBits, SignalPiece

Array = NDArray[np.float64]


def reflection_gain(p: SignalPiece, x: Array) -> Array:
    """``1 + sum_k a_k exp(j 2 pi c_k(x))`` on 65 points, interpolated linearly to ``x``."""
    x_c = np.linspace(-1.0, 1.0, REFLECTION_GRID)
    g_c = 1.0 + sum(a * np.exp(2j * np.pi * np.polyval(c, x_c)) for a, c in p.reflections)
    return np.interp(x, x_c, np.abs(g_c)) * np.exp(1j * np.interp(x, x_c, np.unwrap(np.angle(g_c))))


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
