"""Per-burst tracking of many (antenna, PRN) signals at once: bank -> LMA -> SRIF with bit test -> RTS.

Section II of the paper, steps 2-5, for one burst. Every track gets a correlator bank centred on
its aided/acquired trajectory (one carrier wipe-off per PRN per burst, :mod:`correlators`),
the LMA discriminator (:mod:`discriminator`) turns each accumulation interval into
``y = (df, dtau, dphi, A)`` with covariance, and a square-root information filter over the state
``x = (phi, omega_D, alpha, dt_s, A)`` (cycles, Hz, Hz/s, chips, normalised amplitude; as
deviations from the bank centre) processes the intervals in order, testing the data-bit
hypotheses of Eqs. (4)-(5) with the residual test of the paper, then the square-root RTS
smoother gives the histories and covariances. All tracks of the burst advance in lockstep so
each filter step is one batched QR.

Dynamics, Eq. (1), continuous time: ``phi' = omega_D + w_phi`` (receiver clock phase noise),
``omega_D' = alpha + w_f`` (clock frequency random walk), ``alpha' = w_alpha`` (line-of-sight
jerk), ``dt_s' = kappa omega_D + kappa w_phi + w_tau`` (code follows the carrier, kappa = 1/1540),
``A' = w_A``; F and Q are its exact discretisation (Van Loan). Measurements, Eqs. (2)-(3), with
``dt`` the interval length: ``omega_avg = omega_D + alpha dt/2``,
``dt_s,mid = dt_s + kappa (omega_D dt/2 + alpha dt^2/8)``,
``phi_avg = phi + omega_D dt/2 + alpha dt^2/6``, ``A_IQ = A``.

Feedback (the paper centres each bank on the a-posteriori state): the bank is computed once per
burst at the prior trajectory, and the discriminator of every interval is one Gauss-Newton step
of the LMA started at the filter's state there: in pass 1 the prior, in later passes
(``TrackingParams.passes``) the smoothed states of the previous pass. A fully iterated LMA per
interval converges onto noise peaks below ~40 dB-Hz (its scatter is then 1.5-4x its Jacobian
sigma); one step from a point that does not depend on the interval's own noise is a linear,
unbiased measurement with exactly that sigma. The code taps sit half a tap spacing either side
of the prediction (even count), so that the step is not linearised across the autocorrelation's
peak kink.

Accumulation intervals start on C/A code epochs, so a data-bit edge falls on an interval start;
with a predicted SV time only the predicted edges are tested, otherwise every epoch is until a
flip is found, after which the edges follow every 20 ms.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple, cast

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes import aot
from spin_att_nodes.constants import CA_CODE_LENGTH, CODE_CARRIER_RATIO, NAV_BIT_PERIOD_S
from spin_att_nodes.gnss.codes import ca_code_table
from spin_att_nodes.gnss.correlators import (
    BankGeometry,
    bank_geometry,
    code_autocorrelation,
    code_rate_chips_s,
    correlator_banks,
    first_code_epoch_sample,
)
from spin_att_nodes.gnss.discriminator import LmaResult, lma_fit
from spin_att_nodes.gnss.smoother import Smoothed, rts_smooth
from spin_att_nodes.gnss.srif import process_noise_information
from spin_att_nodes.gnss.workers import thread_map

kernels = aot.kernels("spin_att_nodes.gnss.kernels")
"""The compiled loops of :mod:`.gnss.kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

FloatArray = NDArray[np.float64]
N_STATE = 5
PHI, FREQ, ALPHA, CODE, AMP = range(N_STATE)


@dataclass(frozen=True)
class TrackingParams:
    """Numerical settings of the per-burst tracker (the tracker node's parameters feed these)."""

    accumulation_s: float = 1e-3
    subblocks: int = 4
    code_offsets: int = 4
    code_spacing_chips: float = 0.36
    lma_iterations: int = 1
    passes: int = 2
    clock_phase_psd_cycles2_s: float = 2.5e-4
    clock_freq_psd_hz2_s: float = 1.0e-3
    jerk_psd_hz2_s3: float = 30.0
    code_psd_chips2_s: float = 1e-6
    amplitude_psd_1_s: float = 10.0
    bit_residual_threshold: float = 1.0
    amplitude_prior_sigma: float = 20.0


class TrackRequest(NamedTuple):
    """What is known about one signal before its burst is tracked (the bank centre and priors)."""

    antenna: int
    prn: int
    doppler_hz: float
    code_phase_chips: float
    """Received code phase at the burst's first sample."""
    doppler_sigma_hz: float
    code_sigma_chips: float
    doppler_rate_hz_s: float
    doppler_rate_sigma_hz_s: float
    sv_time_s: float
    """Predicted SV transmit time (mod 20 ms suffices) of the signal at the burst start; NaN = unknown."""


class TrackResult(NamedTuple):
    """Smoothed histories of one signal at the interval starts (plus the end of the last)."""

    request: TrackRequest
    t_rel_s: FloatArray
    """(K+1,) s from the burst start."""
    state: FloatArray
    """(K+1, 5) absolute (phi cycles, Doppler Hz, Doppler rate Hz/s, code phase chips, amplitude)."""
    sigma: FloatArray
    """(K+1, 5) smoothed 1-sigma."""
    data_bits: NDArray[np.int8]
    """(K+1,) data bit in force after each time, relative to +1 at the first interval."""
    cn0_dbhz: float
    valid_fraction: float
    """Fraction of intervals whose discriminator converged inside the bank."""


@lru_cache(maxsize=16)
def dynamics(dt_s: float, params: TrackingParams) -> tuple[FloatArray, FloatArray]:
    """F and Q of Eq. (1) over ``dt_s`` (exact discretisation by Van Loan's method)."""
    k = CODE_CARRIER_RATIO
    a = np.zeros((N_STATE, N_STATE))
    a[PHI, FREQ] = 1.0
    a[FREQ, ALPHA] = 1.0
    a[CODE, FREQ] = k
    g = np.eye(N_STATE)
    g[CODE, PHI] = k  # the clock's phase noise moves code and carrier together
    qc = np.diag(
        [
            params.clock_phase_psd_cycles2_s,
            params.clock_freq_psd_hz2_s,
            params.jerk_psd_hz2_s3,
            params.code_psd_chips2_s,
            params.amplitude_psd_1_s,
        ]
    )
    m = np.zeros((2 * N_STATE, 2 * N_STATE))
    m[:N_STATE, :N_STATE] = -a
    m[:N_STATE, N_STATE:] = g @ qc @ g.T
    m[N_STATE:, N_STATE:] = a.T
    import scipy.linalg  # on first use: start-up does not pay for it

    e = scipy.linalg.expm(m * dt_s)
    f = e[N_STATE:, N_STATE:].T
    q = f @ e[:N_STATE, N_STATE:]
    return f, 0.5 * (q + q.T)


def measurement_matrix(dt_s: float) -> FloatArray:
    """H of Eq. (3) for ``y = (omega_avg, dt_s,mid, phi_avg, A)``, Eq. (2) for the phase row."""
    k = CODE_CARRIER_RATIO
    h = np.zeros((4, N_STATE))
    h[0, [FREQ, ALPHA]] = [1.0, dt_s / 2]
    h[1, [FREQ, ALPHA, CODE]] = [k * dt_s / 2, k * dt_s**2 / 8, 1.0]
    h[2, [PHI, FREQ, ALPHA]] = [1.0, dt_s / 2, dt_s**2 / 6]
    h[3, AMP] = 1.0
    return h


def bit_edge_mask(
    sv_time_s: FloatArray | float, t_start_s: FloatArray, doppler_hz: FloatArray | float, f_carrier_hz: float
) -> NDArray[np.bool_]:
    """Intervals whose start is a navigation-bit edge (SV time a multiple of 20 ms).

    Intervals start on code epochs, so the SV time there is a whole millisecond; the predicted
    SV time picks which one (needs < 0.5 ms error). NaN ``sv_time_s``: every interval but the
    first is a candidate. Tracks broadcast: ``sv_time_s``, ``doppler_hz`` (...), ``t_start_s`` (..., K).
    """
    sv_time = np.asarray(sv_time_s, dtype=np.float64)[..., None]
    known = np.isfinite(sv_time)
    sv = np.where(known, sv_time, 0.0) + t_start_s * (1.0 + np.asarray(doppler_hz, dtype=np.float64)[..., None] / f_carrier_hz)
    ms = np.round(sv / 1e-3).astype(np.int64)
    mask = (ms % round(NAV_BIT_PERIOD_S / 1e-3) == 0) | ~known
    mask[..., 0] = False
    return mask


def coherent_cn0_dbhz(
    amplitude: NDArray[np.complex128], phase_avg_cycles: FloatArray, bits: NDArray[np.int8], noise_var: FloatArray,
    dt_s: float,
) -> float:
    """C/N0 from the interval amplitudes projected on the smoothed carrier phase and data bits.

    ``c_k = Re(a_k exp(-j 2 pi (phi_k + b_k)))`` (``b_k`` = 0.5 for a -1 bit) averages to the
    amplitude for a signal and to ~0 for noise, which the smoothed phase (a few degrees of
    freedom, the bits constrained to 20 ms edges) cannot follow; unlike ``mean |a|^2`` this stays
    unbiased when the acquisition picked the code and Doppler from the same noise.
    ``C/N0 = (mean(c)^2 - Var(c) / K) / (2 T)`` with ``Var(c)`` half the noise variance of ``a``.
    Returns dB-Hz (-inf when not positive).
    """
    if amplitude.size == 0:
        return -np.inf
    c = np.real(amplitude * np.exp(-2j * np.pi * (phase_avg_cycles + 0.5 * (bits < 0))))
    # means as np.mean forms them (the same pairwise sum, then one division), without its wrapper
    mean_c = float(np.add.reduce(c)) / c.size
    power = mean_c**2 - 0.5 * (float(np.add.reduce(noise_var)) / noise_var.size) / c.size
    return float(10.0 * np.log10(power / (2.0 * dt_s))) if power > 0 else -np.inf


class _Model(NamedTuple):
    dt_s: float
    f: FloatArray
    f_inv: FloatArray
    r_vv: FloatArray
    h: FloatArray
    params: TrackingParams


def _filter_smooth(
    lma: LmaResult,
    valid: NDArray[np.bool_],
    edges: NDArray[np.bool_],
    x0: FloatArray,
    sig0: FloatArray,
    model: _Model,
    covariance: bool,
) -> tuple[Smoothed, NDArray[np.int8]]:
    """Forward SRIF with the data-bit test (Eqs. 4-7), then RTS.

    Per interval the phase innovation is formed under both data-bit hypotheses (the bit stays,
    or it flips: half a cycle), each wrapped to half a cycle (Eq. 5); where the interval starts
    at a candidate bit edge both SRIF steps are taken and the flip is accepted when its
    innovation is the smaller and its residual norm ``||zeta_r||^2`` (Eq. 7) is lower by more
    than ``bit_residual_threshold``; after a flip the bit edges are known (every 20 ms from it:
    bit synchronisation). Compiled, track by track (:func:`kernels.srif_bit_filter`).
    """
    n_tr, k_max = valid.shape
    y = np.stack([lma.doppler_offset_hz, lma.code_offset_chips, lma.phase_cycles, lma.amplitude], axis=-1)
    cov = np.where(valid[..., None, None], lma.covariance, np.eye(4))
    w = np.linalg.inv(np.linalg.cholesky(cov)) * valid[..., None, None]  # zero rows: no measurement
    r0 = np.zeros((n_tr, N_STATE, N_STATE))
    r0[:, np.arange(N_STATE), np.arange(N_STATE)] = 1.0 / sig0
    bits = np.ones((n_tr, k_max), dtype=np.int8)
    keep_vv = np.zeros((n_tr, k_max, N_STATE, N_STATE))
    keep_vx = np.zeros((n_tr, k_max, N_STATE, N_STATE))
    keep_zv = np.zeros((n_tr, k_max, N_STATE))
    r_k, z_k = np.empty((n_tr, N_STATE, N_STATE)), np.empty((n_tr, N_STATE))
    period = max(1, round(NAV_BIT_PERIOD_S / model.dt_s))
    kernels.srif_bit_filter(np.ascontiguousarray(y), np.ascontiguousarray(w), np.ascontiguousarray(valid),
                            edges.copy(), r0, np.ascontiguousarray(x0 / sig0), np.ascontiguousarray(model.f_inv),
                            np.ascontiguousarray(model.r_vv), np.ascontiguousarray(model.h), period,
                            float(model.params.bit_residual_threshold), keep_vv, keep_vx, keep_zv, r_k, z_k, bits)
    return rts_smooth(model.f, keep_vv, keep_vx, keep_zv, r_k, z_k, covariance), bits


class _BurstSetup(NamedTuple):
    """What every track of one burst shares: the bank layout and the lockstep filter's grid."""

    offsets_samples: FloatArray
    samples_per_interval: int
    k_max: int
    """Intervals of the longest track: every part of the burst's tracks is filtered over as many."""
    geometry0: BankGeometry
    """The first request's bank geometry, whose sub-block times and replica offsets every track uses."""


def track_burst(
    basebands: list[NDArray[np.complex64]],
    noise_vars: list[float],
    sample_rate_hz: float,
    f_carrier_hz: float,
    requests: list[TrackRequest],
    params: TrackingParams,
    threads: int = 1,
) -> list[TrackResult]:
    """Track every request over one burst (Section II, steps 2-5). ``basebands[a]`` is antenna a's.

    The requests are independent signals: on ``threads`` threads they are tracked in as many
    contiguous parts (:func:`workers.thread_map`), each part's filters in lockstep over the
    burst's longest track (``k_max`` intervals, as when all are filtered together) with the first
    request's bank geometry, so every result is the one-thread one, bit for bit.

    Raises:
        ValueError: the burst is shorter than two accumulation intervals.
    """
    if not requests:
        return []
    n_samp = min(z.shape[-1] for z in basebands)
    spi = round(params.accumulation_s * sample_rate_hz)
    spacing = max(1, round(params.code_spacing_chips * sample_rate_hz / code_rate_chips_s(0.0)))
    # taps symmetric about the prediction; an even count keeps the prediction off the kinks of
    # the autocorrelation peak (a one-step discriminator linearised across a kink is biased)
    offs = spacing * (np.arange(params.code_offsets, dtype=np.float64) - 0.5 * (params.code_offsets - 1))
    margin = int(np.ceil(offs.max()))
    starts = []
    for rq in requests:
        n0 = first_code_epoch_sample(rq.code_phase_chips, rq.doppler_hz, sample_rate_hz)
        if n0 < -offs.min():
            n0 += round(sample_rate_hz * params.accumulation_s)
        k_n = (n_samp - margin - n0) // spi
        if k_n < 2:
            raise ValueError(f"samples: burst of {n_samp} samples is shorter than two accumulation intervals")
        starts.append((n0, k_n))
    rq0, (n0_0, k_0) = requests[0], starts[0]
    setup = _BurstSetup(offs, spi, max(k for _, k in starts), bank_geometry(
        n0_0, k_0, spi, params.subblocks, offs, sample_rate_hz, rq0.doppler_hz))
    n_parts = max(1, min(int(threads), len(requests)))
    bounds = [len(requests) * j // n_parts for j in range(n_parts + 1)]
    parts = [(requests[a:b], starts[a:b]) for a, b in itertools.pairwise(bounds)]

    def track_part(part: tuple[list[TrackRequest], list[tuple[int, int]]]) -> list[TrackResult]:
        return _track_lockstep(basebands, noise_vars, sample_rate_hz, f_carrier_hz, part[0], part[1], params, setup)

    return [r for results in thread_map(track_part, parts, n_parts) for r in results]


def _track_lockstep(
    basebands: list[NDArray[np.complex64]],
    noise_vars: list[float],
    sample_rate_hz: float,
    f_carrier_hz: float,
    requests: list[TrackRequest],
    starts: list[tuple[int, int]],
    params: TrackingParams,
    setup: _BurstSetup,
) -> list[TrackResult]:
    """Banks, then discriminator, filter and smoother of ``requests`` in lockstep (:func:`track_burst`);
    ``starts`` holds each request's first bank sample and interval count."""
    spi, k_max, g0 = setup.samples_per_interval, setup.k_max, setup.geometry0
    first = np.array([n0 for n0, _ in starts], dtype=np.int64)
    n_ivs = [k_n for _, k_n in starts]
    ends = np.array(n_ivs, dtype=np.int64)  # each track's interval count
    banks = correlator_banks(
        basebands, noise_vars, np.array([r.antenna for r in requests], dtype=np.int64),
        ca_code_table()[[r.prn for r in requests]], sample_rate_hz, np.array([r.doppler_hz for r in requests]),
        np.array([r.code_phase_chips for r in requests]), first, ends, spi, params.subblocks, setup.offsets_samples,
    )
    n_tr = len(requests)
    s_all = np.zeros((n_tr, k_max, *banks.shape[2:]), dtype=np.complex128)
    s_all[:, : banks.shape[1]] = banks
    present = np.arange(k_max) < ends[:, None]
    # each track's interval start times relative to the burst start (its bank geometry's), s, and
    # one more (past a track's own intervals: finite, never returned)
    t_start_s = (first[:, None] + spi * np.arange(k_max + 1)) / sample_rate_hz
    dt = spi / sample_rate_hz
    f, q = dynamics(dt, params)
    model = _Model(dt, f, cast(FloatArray, np.linalg.inv(f)), process_noise_information(q), measurement_matrix(g0.duration_s), params)
    rq_arr = np.array(
        [[r.doppler_sigma_hz, r.code_sigma_chips, r.doppler_rate_hz_s, r.doppler_rate_sigma_hz_s] for r in requests]
    )
    sig0 = np.stack(
        [np.full(n_tr, 0.5), rq_arr[:, 0], rq_arr[:, 3], rq_arr[:, 1], np.full(n_tr, params.amplitude_prior_sigma)],
        axis=-1,
    )
    t0_s = t_start_s[:, 0]
    rq_doppler_hz = np.array([r.doppler_hz for r in requests])
    edges = bit_edge_mask(np.array([r.sv_time_s for r in requests]), t0_s[:, None] + np.arange(k_max) * dt,
                          rq_doppler_hz, f_carrier_hz)
    rho = np.stack([code_autocorrelation(r.prn) for r in requests])
    # pass 1 linearises the discriminator at the bank centre, later passes at the smoothed states
    lin = np.zeros((n_tr, k_max, N_STATE))
    lin[:, :, ALPHA] = rq_arr[:, 2:3]
    for i_pass in range(params.passes):
        lin_y = lin @ model.h.T
        # replica offsets in chips differ between tracks by the code Doppler only (< 1e-5): use one set
        lma = lma_fit(s_all, g0.sub_mid_rel_s, g0.sub_duration_s, g0.offsets_chips, rho, lin_y[..., 0],
                      lin_y[..., 1], iterations=params.lma_iterations)
        valid = lma.valid & present
        x0 = lin[:, 0].copy()
        first = np.argmax(valid, axis=1)
        x0[:, PHI] = lma.phase_cycles[np.arange(n_tr), first]
        x0[:, AMP] = lma.amplitude[np.arange(n_tr), first]
        x0[:, FREQ] = 0.0
        x0[:, CODE] = 0.0
        x0[:, ALPHA] = rq_arr[:, 2]
        sm, bits = _filter_smooth(lma, valid, edges, x0, sig0, model, covariance=i_pass == params.passes - 1)
        lin = sm.x[:, :k_max]
    sig = np.sqrt(np.maximum(np.diagonal(sm.covariance, axis1=-2, axis2=-1), 0.0))
    phase_avg = (sm.x[:, :k_max] @ model.h.T)[..., 2]
    # every track's times (its interval starts, then the end of its last one) and absolute states
    rows = np.arange(n_tr)
    t = t_start_s.copy()
    t[rows, ends] = t[rows, ends - 1] + dt
    xs = sm.x[:, : k_max + 1].copy()
    xs[..., PHI] += rq_doppler_hz[:, None] * t
    xs[..., FREQ] += rq_doppler_hz[:, None]
    rq_code = np.array([[r.code_phase_chips, code_rate_chips_s(r.doppler_hz)] for r in requests])
    xs[..., CODE] = np.mod(xs[..., CODE] + rq_code[:, :1] + rq_code[:, 1:] * t, CA_CODE_LENGTH)
    data_bits = np.append(bits, bits[:, -1:], axis=1)
    data_bits[rows, ends] = bits[rows, ends - 1]
    n_valid = np.cumsum(valid, axis=1)[rows, ends - 1]
    return [
        TrackResult(
            request=rq,
            t_rel_s=t[i, : k + 1],
            state=xs[i, : k + 1],
            sigma=sig[i, : k + 1],
            data_bits=data_bits[i, : k + 1],
            cn0_dbhz=coherent_cn0_dbhz(lma.start_amplitude[i, :k], phase_avg[i, :k], bits[i, :k],
                                       lma.start_noise_var[i, :k], dt),
            valid_fraction=int(n_valid[i]) / k,
        )
        for i, (rq, k) in enumerate(zip(requests, n_ivs, strict=True))
    ]
