"""Coarse FFT acquisition (Section II, step 1): parallel code-phase search, non-coherent over 1 ms.

The baseband burst (:func:`correlators.baseband`) is integrated and dumped onto a grid of
``2048`` samples per millisecond (2 per chip), the same for every sample rate, so all FFTs are
2048 long. A Doppler bin that is a whole number of kHz away from a computed one is a circular
shift of its spectrum (1 ms blocks have 1 kHz FFT bins), so only ``1000 / step`` wipe-offs are
transformed per burst and shared by every PRN. Per PRN and Doppler bin, the spectra are
multiplied by the conjugate code spectrum and transformed back; ``|.|^2`` is summed over the
blocks. Peak code phase and Doppler are refined by parabolic interpolation; the guard bin
either side of the search, needed only for that, is evaluated at the peak's lag alone.

Detection metric: the peak divided by the mean of the search grid (noise floor); its noise-only
distribution depends only on the block count and grid size, not on the noise level, so
:func:`detection_threshold` sets it from a false-alarm probability.
"""
from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes import aot
from spin_att_nodes.constants import CA_CODE_LENGTH, CA_CODE_PERIOD_S
from spin_att_nodes.gnss.codes import ca_code
from spin_att_nodes.gnss.workers import thread_map

kernels = aot.kernels("spin_att_nodes.gnss.kernels")
"""The compiled loops of :mod:`.gnss.kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

GRID_PER_MS = 2048
"""Acquisition grid: samples per millisecond (2 per chip)."""


class AcquisitionResult(NamedTuple):
    """Best cell of one PRN's search."""

    prn: int
    doppler_hz: float
    """Carrier Doppler (positive = approaching), Hz."""
    code_phase_chips: float
    """Received code phase at the first sample of the burst, chips in [0, 1023)."""
    metric: float
    """Peak / mean over the search grid (non-coherent sum over the blocks)."""
    n_blocks: int
    n_cells: int
    """Cells searched (Doppler bins x code phases), for :func:`detection_threshold`."""


def grid_samples(z: NDArray[np.complex64], sample_rate_hz: float, n_ms: int) -> NDArray[np.complex64]:
    """Integrate-and-dump ``z`` onto 2048 samples per ms: returns (n_ms, 2048)."""
    n_grid = n_ms * GRID_PER_MS
    edges = np.ceil(np.arange(n_grid + 1) * (sample_rate_hz / (GRID_PER_MS / CA_CODE_PERIOD_S)) - 1e-9).astype(np.int64)
    if edges[-1] > z.shape[-1]:
        raise ValueError(f"samples: acquisition needs {edges[-1]} samples, burst has {z.shape[-1]}")
    sums = np.add.reduceat(z[: edges[-1]].astype(np.complex128), edges[:-1])
    return (sums / np.diff(edges)).reshape(n_ms, GRID_PER_MS)


@lru_cache(maxsize=64)
def _code_spectrum_conj(prn: int) -> NDArray[np.complex128]:
    t_chips = np.arange(GRID_PER_MS) * (CA_CODE_LENGTH / GRID_PER_MS)
    rep = ca_code(prn)[np.floor(t_chips + 0.5 * CA_CODE_LENGTH / GRID_PER_MS).astype(np.int64) % CA_CODE_LENGTH]
    spec = np.conj(np.fft.fft(rep.astype(np.float64)))
    spec.setflags(write=False)
    return spec


@lru_cache(maxsize=8)
def _sub_khz_rotors(n_ms: int, doppler_step_hz: float, n_sub: int) -> NDArray[np.complex128]:
    """``exp(-j 2 pi f t)`` on the grid for each sub-kHz offset ``f = i step``: (F, n_ms, 2048), cached."""
    t = np.arange(n_ms * GRID_PER_MS).reshape(n_ms, GRID_PER_MS) * (CA_CODE_PERIOD_S / GRID_PER_MS)
    rot = np.exp(-2j * np.pi * (np.arange(n_sub) * doppler_step_hz)[:, None, None] * t[None])
    rot.setflags(write=False)
    return rot


def _wiped_spectra(grid: NDArray[np.complex64], doppler_step_hz: float, n_sub: int) -> NDArray[np.complex128]:
    """FFT of each 1 ms block after wiping ``exp(-j 2 pi f t)`` for each sub-kHz offset f: (F, B, 2048)."""
    product = grid[None] * _sub_khz_rotors(grid.shape[0], doppler_step_hz, n_sub)
    return np.fft.fft(product, axis=-1, out=product)  # in place on the scratch product


def _shifted_products(spectra: NDArray[np.complex128], bins: NDArray[np.int64], n_sub: int,
                      code_conj: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``X_f[i] C*[i]`` (bins, B, 2048) for each Doppler bin ``f``: a Doppler of +khz kHz is a
    shift of its sub-kHz spectrum by +khz bins, ``X_f[i] = X_sub[i + khz]`` (compiled,
    :func:`kernels.shifted_products`: no gather of the whole grid, one pass)."""
    out = np.empty((bins.size, *spectra.shape[1:]), dtype=np.complex128)
    kernels.shifted_products(spectra, np.ascontiguousarray(bins, dtype=np.int64), n_sub, code_conj, out)
    return out


def _lag_power(spectra: NDArray[np.complex128], doppler_bin: int, n_sub: int, code_conj: NDArray[np.complex128],
               lag: int) -> NDArray[np.float64]:
    """One cell of the search, ``sum_blocks |ifft(X_f C*)[lag]|^2``, by a direct sum at that lag
    (what the inverse FFT of the whole bin would give there, to rounding)."""
    prod = _shifted_products(spectra, np.array([doppler_bin]), n_sub, code_conj)[0]
    twiddle = np.exp(2j * np.pi * ((np.arange(GRID_PER_MS) * lag) % GRID_PER_MS) / GRID_PER_MS)
    corr = (prod @ twiddle) / GRID_PER_MS
    return np.asarray(np.sum(corr.real**2 + corr.imag**2))


def _parabola(ym: NDArray[np.float64], y0: NDArray[np.float64], yp: NDArray[np.float64]) -> NDArray[np.float64]:
    den = ym - 2.0 * y0 + yp
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where(den < 0.0, 0.5 * (ym - yp) / den, 0.0)
    return np.clip(d, -0.5, 0.5)


def acquire(
    z: NDArray[np.complex64],
    sample_rate_hz: float,
    prns: list[int],
    doppler_center_hz: NDArray[np.float64],
    doppler_halfwidth_hz: NDArray[np.float64],
    n_ms: int,
    doppler_step_hz: float = 250.0,
    threads: int = 1,
) -> list[AcquisitionResult]:
    """FFT acquisition of each PRN over ``center +- halfwidth`` (rounded out to the bin grid).

    ``doppler_step_hz`` must divide 1000. The Doppler bins are the multiples of the step; every
    PRN shares the wiped spectra. The PRNs are searched on ``threads`` threads
    (:func:`workers.thread_map`: each search is the one-thread one, bit for bit). Returns one
    result per PRN, in order.

    Raises:
        ValueError: the step does not divide 1 kHz, or the burst is shorter than ``n_ms``.
    """
    n_sub = round(1000.0 / doppler_step_hz)
    if n_sub < 1 or abs(n_sub * doppler_step_hz - 1000.0) > 1e-6:
        raise ValueError(f"doppler_step_hz: must divide 1000 Hz, got {doppler_step_hz}")

    grid = grid_samples(z, sample_rate_hz, n_ms)
    spectra = _wiped_spectra(grid, float(doppler_step_hz), n_sub)

    def search(item: tuple[int, float, float]) -> AcquisitionResult:
        prn, fc, hw = item
        lo = int(np.floor((fc - hw) / doppler_step_hz))
        hi = int(np.ceil((fc + hw) / doppler_step_hz))
        bins = np.arange(lo - 1, hi + 2)  # one guard bin each side for the interpolation
        code_conj = _code_spectrum_conj(prn)
        products = _shifted_products(spectra, bins[1:-1], n_sub, code_conj)
        corr = np.fft.ifft(products, axis=-1, out=products)
        inner = np.empty((corr.shape[0], GRID_PER_MS))  # |corr|^2 summed over the blocks: (inner bins, 2048)
        kernels.block_power(corr, inner)
        b, c = np.unravel_index(int(np.argmax(inner)), inner.shape)
        peak = inner[b, c]
        d_c = float(_parabola(inner[b, (c - 1) % GRID_PER_MS], peak, inner[b, (c + 1) % GRID_PER_MS]))
        # the Doppler neighbours at the peak's lag: an inner bin's, or a guard bin's at that lag alone
        side = [inner[b + d, c] if 0 <= b + d < len(inner) else _lag_power(spectra, int(bins[b + 1 + d]), n_sub,
                                                                          code_conj, int(c)) for d in (-1, 1)]
        d_f = float(_parabola(side[0], peak, side[1]))
        b += 1
        lag_chips = (c + d_c) * (CA_CODE_LENGTH / GRID_PER_MS)
        # correlation peak at lag l: the received code at t = 0 is at chip -l (mod 1023)
        code_phase = float((-lag_chips) % CA_CODE_LENGTH)
        return AcquisitionResult(
            prn=int(prn),
            doppler_hz=float((bins[b] + d_f) * doppler_step_hz),
            code_phase_chips=code_phase,
            metric=float(peak / np.mean(inner)),
            n_blocks=n_ms,
            n_cells=int(inner.size),
        )

    items = list(zip(prns, np.asarray(doppler_center_hz, float).tolist(), np.asarray(doppler_halfwidth_hz, float).tolist(),
                     strict=True))
    return thread_map(search, items, threads)


def detection_threshold(false_alarm_probability: float, n_blocks: int, n_cells: int) -> float:
    """Metric threshold for a search of ``n_cells`` cells summed over ``n_blocks`` blocks.

    Noise only, each cell's normalised power is Gamma(n_blocks, 1) / n_blocks (the mean over
    the grid normalises it to 1); the threshold makes the probability that any cell exceeds it
    ``false_alarm_probability`` (union bound).
    """
    from scipy.special import gammainccinv  # on first use: start-up does not pay for it

    return float(gammainccinv(n_blocks, false_alarm_probability / n_cells) / n_blocks)  # Gamma(n_blocks, 1).isf
