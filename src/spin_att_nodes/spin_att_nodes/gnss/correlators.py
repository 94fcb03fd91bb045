"""Carrier wipe-off and the correlator bank of Section II, step 2 (Chiang & Psiaki 2010, Ref. [2]).

Signal model (docs/architecture.md): real IF samples ``s(t) = a d c(tau(t)) cos(2 pi f_IF t +
2 pi phi(t)) + n`` (complex zero-IF: ``a d c exp(j (2 pi f_IF t + 2 pi phi))``), ``t`` the sample
time relative to the burst start. :func:`baseband` removes the nominal IF once per antenna; the
bank then wipes the carrier of one PRN at its bank centre ``phi_c(t) = f_c t`` and correlates
against code replicas shifted by a few whole samples around the centre code phase
``tau_c(t) = tau_0 + (R_C + kappa f_c) t`` (``R_C`` chip rate, ``kappa`` = 1/1540).

Each accumulation interval is split into ``P`` equal sub-blocks. The sub-block sums
``S[k, p, m]`` are the bank: combined with phase ramps they give the accumulations at any
Doppler offset, so Doppler offsets cost nothing extra. Everything is normalised so that the
noise of one whole-interval accumulation has unit variance per real component; the amplitude of
an interval accumulation is then ``sqrt(2 C/N0 T)``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache, lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes import aot
from spin_att_nodes.constants import CA_CHIP_RATE_HZ, CA_CODE_LENGTH, CODE_CARRIER_RATIO
from spin_att_nodes.gnss.bank_taps import vector_taps

kernels = aot.kernels("spin_att_nodes.gnss.kernels")
"""The compiled loops of :mod:`.gnss.kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


@cache
def numpy_multiplies_like_kernels() -> bool:
    """Whether numpy's complex64 multiply gives :func:`.kernels._cmul32`'s bits here (it does where
    numpy's SIMD loop uses fused multiply-adds: x86-64 with AVX2/FMA); checked once per process on
    64 random products. Where it does not, the bank multiplies with numpy (the same bits as before)."""
    rng = np.random.default_rng(20121)
    a, b = ((rng.normal(size=64) + 1j * rng.normal(size=64)).astype(np.complex64) for _ in range(2))
    out = np.empty(128, dtype=np.float32)
    kernels.cmul32_pairs(a.view(np.float32), b.view(np.float32), out)
    return bool(np.array_equal((a * b).view(np.float32), out))


@lru_cache(maxsize=8)
def _if_rotor(n: int, sample_rate_hz: float, if_frequency_hz: float) -> NDArray[np.complex64]:
    cycles = np.mod(np.arange(n, dtype=np.float64) * (if_frequency_hz / sample_rate_hz), 1.0)
    rotor = np.exp(-2j * np.pi * cycles).astype(np.complex64)
    rotor.setflags(write=False)
    return rotor


def baseband(samples: NDArray[np.generic], sample_rate_hz: float, if_frequency_hz: float) -> NDArray[np.complex64]:
    """Remove the nominal IF: ``z[n] = s[n] exp(-j 2 pi f_IF n / fs)`` (real or complex ``s``).

    For real input the image at ``-2 f_IF`` remains; it averages out in every accumulation.
    """
    s = np.asarray(samples)
    return (s.astype(np.complex64, copy=False) if np.iscomplexobj(s) else s.astype(np.float32, copy=False)) * _if_rotor(
        s.shape[-1], float(sample_rate_hz), float(if_frequency_hz)
    )


NOISE_CODES = 16
"""Random chip sequences correlated by :func:`code_noise_variance`."""
NOISE_BLOCK_S = 1e-4
"""Length of the accumulations whose scatter gives the noise variance, s."""


@lru_cache(maxsize=4)
def _noise_replicas(n: int, sample_rate_hz: float) -> NDArray[np.float32]:
    rng = np.random.default_rng(20120219)  # fixed: the estimate is a deterministic function of z
    n_chips = int(np.ceil(n / sample_rate_hz * CA_CHIP_RATE_HZ)) + 1
    chips = rng.choice(np.array([-1.0, 1.0], dtype=np.float32), size=(NOISE_CODES, n_chips))
    reps = chips[:, np.floor(np.arange(n) * (CA_CHIP_RATE_HZ / sample_rate_hz)).astype(np.int64)]
    reps.setflags(write=False)
    return reps


@lru_cache(maxsize=2)
def _noise_replicas_by_sample(n: int, sample_rate_hz: float) -> NDArray[np.float32]:
    """:func:`_noise_replicas` transposed, (n, codes) C-contiguous: what :func:`kernels.noise_code_sums` reads."""
    reps = np.ascontiguousarray(_noise_replicas(n, sample_rate_hz).T)
    reps.setflags(write=False)
    return reps


def _noise_sums_matmul(z: NDArray[np.complex64], sample_rate_hz: float, block: int) -> NDArray[np.float32]:
    n = z.shape[-1]
    n_blk = n // block
    reps = _noise_replicas(n, float(sample_rate_hz))[:, : n_blk * block].reshape(NOISE_CODES, n_blk, block)
    zr = np.ascontiguousarray(z[: n_blk * block]).astype(np.complex64, copy=False).view(np.float32).reshape(n_blk, block, 2)
    return np.matmul(np.swapaxes(reps, 0, 1), zr)


def _noise_sums_compiled(z: NDArray[np.complex64], sample_rate_hz: float, block: int) -> NDArray[np.float32]:
    n = z.shape[-1]
    n_blk = n // block
    zr = np.ascontiguousarray(z[: n_blk * block]).astype(np.complex64, copy=False).view(np.float32)
    out = np.empty((n_blk, NOISE_CODES, 2), dtype=np.float32)
    kernels.noise_code_sums(_noise_replicas_by_sample(n, float(sample_rate_hz)), zr, n_blk, block, out)
    return out


@lru_cache(maxsize=8)
def _compiled_noise_sums_are_matmuls(n: int, sample_rate_hz: float) -> bool:
    """Whether :func:`kernels.noise_code_sums` gives np.matmul's bits for bursts of ``n`` samples
    here (it does where OpenBLAS's sgemm splits and adds as that kernel assumes: x86-64 Haswell/Zen
    kernels), checked once per burst length on random samples: the sum order depends on the
    dimensions only, never on the values."""
    block = max(1, round(NOISE_BLOCK_S * sample_rate_hz))
    if NOISE_CODES != 16 or n < block:
        return False
    rng = np.random.default_rng(20121)
    z = (rng.normal(size=n) + 1j * rng.normal(size=n)).astype(np.complex64)
    a, b = _noise_sums_matmul(z, sample_rate_hz, block), _noise_sums_compiled(z, sample_rate_hz, block)
    return bool(np.array_equal(a.view(np.uint32), b.view(np.uint32)))


def code_noise_variance(z: NDArray[np.complex64], sample_rate_hz: float) -> float:
    """Per-component noise variance per sample as a C/A correlator sees it (for the normalisation).

    ``z`` is correlated with random +-1 sequences at the chip rate over 0.1 ms blocks:
    ``Var = mean |sum z c|^2 / (2 L)``. Unlike ``mean |z|^2 / 2`` this is right for coloured noise
    (a front-end filter narrower than the sample rate: the PocketSDR 4 MHz capture reads 1.5x
    higher) and leaves out the GPS signals' own power, which a correlator of another code does
    not see. 16 codes of a 22.8 ms burst give it to about 2 %. The block sums are np.matmul's,
    computed by :func:`kernels.noise_code_sums` (4-5x faster) where that gives the same bits.
    """
    n = z.shape[-1]
    lp = max(1, round(NOISE_BLOCK_S * sample_rate_hz))
    if _compiled_noise_sums_are_matmuls(n, float(sample_rate_hz)):
        acc = _noise_sums_compiled(z, sample_rate_hz, lp)
    else:
        acc = _noise_sums_matmul(z, sample_rate_hz, lp)
    return float(np.mean(acc.astype(np.float64) ** 2) / lp)


def code_rate_chips_s(doppler_hz: float) -> float:
    """Received code rate at carrier Doppler ``doppler_hz`` (code Doppler = carrier / 1540), chips/s."""
    return CA_CHIP_RATE_HZ + CODE_CARRIER_RATIO * float(doppler_hz)


def first_code_epoch_sample(code_phase0_chips: float, doppler_hz: float, sample_rate_hz: float) -> int:
    """Index of the first sample at or after the first C/A epoch (code phase 0 mod 1023)."""
    chips_to_epoch = (-code_phase0_chips) % CA_CODE_LENGTH
    return int(np.ceil(chips_to_epoch / code_rate_chips_s(doppler_hz) * sample_rate_hz - 1e-9))


def _ramps(cycles_per_sample: FloatArray, n: int) -> NDArray[np.complex64]:
    """``exp(-j 2 pi c_r l)`` for l = 0..n-1 and each rate ``c_r``: (R, n), each row an outer
    product of two short ramps (l = 64 i + j), so no per-sample transcendental."""
    n_hi = -(-n // 64)
    c = np.asarray(cycles_per_sample, dtype=np.float64)[:, None]
    hi = np.exp(-2j * np.pi * c * 64 * np.arange(n_hi))
    lo = np.exp(-2j * np.pi * c * np.arange(64))
    return (hi[:, :, None] * lo[:, None, :]).astype(np.complex64).reshape(c.shape[0], -1)[:, :n]


def _strided_view(a: NDArray[Any], start: int, shape: tuple[int, ...], strides_items: tuple[int, ...]) -> NDArray[Any]:
    """Read-only view of contiguous ``a`` from item ``start`` (``as_strided`` without its
    per-call cost; strides in items, every index stays inside ``a``)."""
    itemsize = a.itemsize
    last = start + sum((n - 1) * st for n, st in zip(shape, strides_items, strict=True))
    if start < 0 or last >= a.size or not a.flags.c_contiguous:
        raise ValueError(f"strided view: items [{start}, {last}] outside an array of {a.size}")
    view: NDArray[Any] = np.ndarray(shape, a.dtype, buffer=a, offset=start * itemsize,
                                    strides=tuple(st * itemsize for st in strides_items))
    view.flags.writeable = False
    return view


def code_replica(
    code: NDArray[np.int8], code_phase0_chips: float, rate_chips_s: float, sample_rate_hz: float, n_lo: int, n_hi: int
) -> NDArray[np.float32]:
    """Samples ``n_lo..n_hi-1`` of ``c(floor(tau_0 + rate n / fs) mod 1023)`` as float32 +-1.

    Built chip by chip from the chip boundaries (compiled, :func:`kernels.code_replica`), ~5x
    faster than per-sample floors. The boundary of chip ``j`` is ``ceil((j - tau_0) fs / rate)``:
    a sample within rounding of it belongs to one chip or the other depending on the last bit of
    ``tau_0``, so the replica (and the bank, by up to 2 samples' worth) is not a continuous
    function of the code phase.
    """
    out = np.empty(max(int(n_hi) - int(n_lo), 0), dtype=np.float32)
    kernels.code_replica(np.ascontiguousarray(code), float(code_phase0_chips), rate_chips_s / sample_rate_hz, int(n_lo),
                         int(n_hi), out)
    return out


AUTOCORR_LAGS = 3
"""Integer lags kept on each side by :func:`code_autocorrelation`."""


@lru_cache(maxsize=64)
def _autocorr(prn: int) -> FloatArray:
    from spin_att_nodes.gnss.codes import ca_code

    c = ca_code(prn).astype(np.float64)
    lags = np.arange(-AUTOCORR_LAGS, AUTOCORR_LAGS + 1)
    rho = np.array([np.mean(c * np.roll(c, -int(j))) for j in lags])
    rho.setflags(write=False)
    return rho


def code_autocorrelation(prn: int) -> FloatArray:
    """Periodic autocorrelation of PRN's C/A code at integer lags -3..3 (1 at lag 0).

    The code autocorrelation at a fractional offset is the linear interpolation of these
    (a +-1 chip waveform); at lag +-1 C/A codes have -1/1023, -65/1023 or +63/1023, so the
    peak is not the ideal triangle ``1 - |x|`` (its slopes differ by up to 6%).
    """
    return _autocorr(int(prn))


def interp_autocorrelation(rho: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``R(x)`` and ``dR/dx`` (..., M) from integer-lag values ``rho`` (..., 2L+1).

    The leading axes of ``rho`` and ``x`` broadcast; the last axis of ``rho`` is the lag.
    Outside +-L the values at +-L are held (they are ~1/1023 anyway) with zero slope.
    """
    n_lag = (rho.shape[-1] - 1) // 2
    lead = np.broadcast_shapes(rho.shape[:-1], x.shape[:-1])
    rho_b = np.broadcast_to(rho, lead + rho.shape[-1:])
    x_b = np.broadcast_to(x, lead + x.shape[-1:])
    xc = np.clip(x_b, -n_lag, n_lag - 1e-12)
    lo = np.floor(xc)
    idx = (lo + n_lag).astype(np.int64)
    r0 = np.take_along_axis(rho_b, idx, axis=-1)
    r1 = np.take_along_axis(rho_b, idx + 1, axis=-1)
    return r0 + (xc - lo) * (r1 - r0), np.where(np.abs(x_b) < n_lag, r1 - r0, 0.0)


def replica_gram(offsets_chips: FloatArray, rho: FloatArray) -> FloatArray:
    """Noise correlation of replicas at ``offsets_chips``: ``R(d_m - d_m')`` (..., M, M), Ref. [2]."""
    d = np.asarray(offsets_chips, dtype=float)
    diff = d[:, None] - d[None, :]
    rho = np.asarray(rho, dtype=float)
    lead = rho.shape[:-1]
    x = np.broadcast_to(diff, lead + diff.shape).reshape((*lead, -1))
    return interp_autocorrelation(rho, x)[0].reshape(lead + diff.shape)


class BankGeometry(NamedTuple):
    """Where the bank's sums live: every array is per interval ``k`` / sub-block ``p``."""

    t_start_s: FloatArray
    """(K,) interval start times relative to the burst start, s."""
    duration_s: float
    """Interval length actually accumulated, s (P sub-blocks of equal length)."""
    sub_mid_rel_s: FloatArray
    """(P,) sub-block mid times minus the interval mid time, s."""
    sub_duration_s: float
    """Sub-block length, s."""
    offsets_chips: FloatArray
    """(M,) code offsets of the replicas from the bank centre, chips."""


def bank_geometry(
    first_sample: int,
    n_intervals: int,
    samples_per_interval: int,
    subblocks: int,
    offset_samples: FloatArray,
    sample_rate_hz: float,
    doppler_hz: float,
) -> BankGeometry:
    """The times and code offsets of :func:`correlator_bank` (no samples needed)."""
    lp = samples_per_interval // subblocks
    used = lp * subblocks
    t0 = (first_sample + samples_per_interval * np.arange(n_intervals)) / sample_rate_hz
    sub_mid = ((np.arange(subblocks, dtype=np.float64) + 0.5) * lp - 0.5 * used) / sample_rate_hz
    offsets = np.asarray(offset_samples, dtype=float) * code_rate_chips_s(doppler_hz) / sample_rate_hz
    return BankGeometry(t0, used / sample_rate_hz, sub_mid, lp / sample_rate_hz, offsets)


def correlator_bank(
    z: NDArray[np.complex64],
    noise_var: float,
    code: NDArray[np.int8],
    sample_rate_hz: float,
    doppler_hz: float,
    code_phase0_chips: float,
    first_sample: int,
    n_intervals: int,
    samples_per_interval: int,
    subblocks: int,
    offset_samples: FloatArray,
) -> tuple[ComplexArray, BankGeometry]:
    """Normalised sub-block accumulations ``S[k, p, m]`` of one PRN (Section II, step 2): the
    bank of :func:`correlator_banks` for one signal, ``S`` (K, P, M) and its geometry.

    Raises:
        ValueError: the intervals run past the samples.
    """
    banks = correlator_banks(
        [z], [noise_var], np.zeros(1, dtype=np.int64), np.asarray(code, dtype=np.int8)[None], sample_rate_hz,
        np.array([doppler_hz], dtype=np.float64), np.array([code_phase0_chips], dtype=np.float64),
        np.array([first_sample], dtype=np.int64), np.array([n_intervals], dtype=np.int64), samples_per_interval,
        subblocks, offset_samples,
    )
    geom = bank_geometry(first_sample, int(n_intervals), samples_per_interval, subblocks,
                         np.asarray(offset_samples, dtype=float), sample_rate_hz, doppler_hz)
    return banks[0], geom


def correlator_banks(
    basebands: Sequence[NDArray[np.complex64]],
    noise_vars: Sequence[float],
    antennas: NDArray[np.int64],
    codes: NDArray[np.int8],
    sample_rate_hz: float,
    doppler_hz: FloatArray,
    code_phase0_chips: FloatArray,
    first_samples: NDArray[np.int64],
    n_intervals: NDArray[np.int64],
    samples_per_interval: int,
    subblocks: int,
    offset_samples: FloatArray,
) -> ComplexArray:
    """The banks of R signals: signal ``r`` on antenna ``antennas[r]`` (its baseband and noise
    variance), code ``codes[r]`` (1023,), bank centre ``doppler_hz[r]`` and ``code_phase0_chips[r]``,
    ``n_intervals[r]`` intervals from ``first_samples[r]``. Returns ``S`` (R, K, P, M) with K the
    most intervals; a signal's intervals past its own count are zero.

    ``S[r, k, p, m] = sum_{n in (k, p)} z[n] exp(-j 2 pi f_c t_n) c(tau_c(t_n + o_m / fs)) / sqrt(var L)``
    with ``L`` the accumulated samples per interval and ``o_m = offset_samples[m]``: replica ``m``
    is the centre replica advanced by ``o_m`` samples, i.e. a code offset of ``+o_m`` samples
    (positive = replica ahead of the centre). The offsets may share a fractional part (e.g.
    half a sample for an even number of taps); their differences must be whole samples, so one
    replica serves every tap.

    The float32 sums are in the order of the ``np.matmul`` they replaced, i.e. OpenBLAS ``sgemv``
    per sub-block and tap (four samples per step, two pair sums added to the running sum), now
    compiled four taps at a time (:func:`kernels.tap_sums`, bit for bit). For the default bank (four
    taps two samples apart) the wipe-off and the sums are one compiled pass with numpy's complex64
    products (:func:`kernels.bank_sums`, where :func:`numpy_multiplies_like_kernels`), so
    the wiped baseband is never written out and read back, and one compiled call per antenna
    does every signal's replica and sums (:func:`kernels.banks_sums`). Any other order moves the
    tracks (a chip boundary is sample-quantised, so rounding-level changes reach the next burst's
    bank centre): float64 sums of the same products moved ``score-tracks``' NEES means by 1e-4 to
    2e-4 and the carrier phases by up to 7.5e-4 cycles on the 60 s flight.

    Raises:
        ValueError: the intervals of a signal run past its antenna's samples.
    """
    lp = samples_per_interval // subblocks
    used = lp * subblocks
    offs_list = np.asarray(offset_samples, dtype=float).tolist()  # a few taps: Python floats, numpy's roundings
    frac = min(offs_list) - math.floor(min(offs_list))
    offs = [round(o - frac) for o in offs_list]
    if max(abs(o + frac - o_f) for o, o_f in zip(offs, offs_list, strict=True)) > 1e-9:
        raise ValueError("offset_samples: the offsets must differ by whole samples")
    o_lo, o_hi = min(offs), max(offs)
    ant = np.asarray(antennas, dtype=np.int64)
    first = np.asarray(first_samples, dtype=np.int64)
    k_ns = np.asarray(n_intervals, dtype=np.int64)
    last = first + samples_per_interval * (k_ns - 1) + used
    zs = [np.ascontiguousarray(z, dtype=np.complex64) for z in basebands]
    for a, f0, f1 in zip(ant.tolist(), first.tolist(), last.tolist(), strict=True):
        if f0 < 0 or f1 > zs[a].shape[-1]:
            raise ValueError(f"intervals: bank needs samples [{f0}, {f1}), burst has {zs[a].shape[-1]}")
    k_max = int(k_ns.max())
    dop = np.asarray(doppler_hz, dtype=np.float64)
    # carrier wipe-off at each bank centre, as outer products (no per-sample transcendental)
    starts = first[:, None] + samples_per_interval * np.arange(k_max)
    block_rot = np.exp(-2j * np.pi * np.mod(dop[:, None] * starts / sample_rate_hz, 1.0)).astype(np.complex64)
    in_rot = _ramps(dop / sample_rate_hz, used)
    # one code replica per signal over its extended span; each offset is a shifted view of it
    rate = np.array([code_rate_chips_s(d) for d in dop.tolist()])
    phase = np.asarray(code_phase0_chips, dtype=np.float64) + frac * rate / sample_rate_hz
    rep_lo, rep_hi = first + o_lo, last + o_hi

    acc = np.zeros((len(first), k_max, subblocks, len(offs), 2), dtype=np.float32)
    starts_list = [o - o_lo for o in offs]
    tap_starts = np.array(starts_list, dtype=np.int64)
    if vector_taps(starts_list) and numpy_multiplies_like_kernels():
        # wipe-off and vector sums in one pass, with numpy's products: the wiped baseband is never stored
        codes_c = np.ascontiguousarray(codes, dtype=np.int8)
        for a in np.unique(ant).tolist():
            rows = np.flatnonzero(ant == a)
            part = np.zeros((len(rows), *acc.shape[1:]), dtype=np.float32)
            kernels.banks_sums(zs[a].view(np.float32), first[rows], k_ns[rows], samples_per_interval,
                               in_rot[rows].view(np.float32), block_rot[rows].view(np.float32).reshape(len(rows), k_max, 2),
                               codes_c[rows], phase[rows], rate[rows] / sample_rate_hz, rep_lo[rows], rep_hi[rows],
                               tap_starts, part)
            acc[rows] = part
    else:
        for r in range(len(first)):
            k_n, f0 = int(k_ns[r]), int(first[r])
            x = _strided_view(zs[ant[r]], f0, (k_n, used), (samples_per_interval, 1)) * in_rot[r][None, :]
            x *= block_rot[r, :k_n, None]
            rep = code_replica(codes[r], float(phase[r]), float(rate[r]), sample_rate_hz, int(rep_lo[r]), int(rep_hi[r]))
            kernels.tap_sums(x.view(np.float32).reshape(k_n, subblocks, lp, 2), rep, tap_starts, samples_per_interval,
                             acc[r, :k_n])
    out = (acc[..., 0] + 1j * acc[..., 1]).astype(np.complex128)
    out /= np.sqrt(np.asarray(noise_vars, dtype=np.float64)[ant] * used)[:, None, None, None]
    return out
