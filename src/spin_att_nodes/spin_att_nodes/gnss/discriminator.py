"""Levenberg-Marquardt vector discriminator (Section II, step 3; Chiang & Psiaki 2010, Ref. [2]).

Accumulation model of one interval's bank (:mod:`correlators`), in normalised units::

    S[p, m] = a / P * exp(j 2 pi df tp_p) * sinc(df Tp) * R(dtau - d_m) + noise

with complex amplitude ``a`` (|a| = sqrt(2 C/N0 T), arg a = 2 pi x mid-interval carrier phase
offset, data bit included), Doppler offset ``df``, code offset ``dtau`` from the bank centre,
``tp_p`` the sub-block mid time minus the interval mid time, ``Tp`` the sub-block length,
``d_m`` the replica offsets and ``R`` the PRN's code autocorrelation (the triangle with the
code's own lag-1 values, :func:`correlators.code_autocorrelation`). The noise of ``S[p, :]`` has covariance
``G / P`` per real component with ``G = R(d_m - d_m')`` (:func:`correlators.replica_gram`), and
is independent between sub-blocks, so the fit is whitened by ``sqrt(P) chol(G)^-1``.

The fit is batched: any number of intervals (of any number of tracks) are solved together with
a fixed iteration budget, one interval at a time in compiled scalar loops
(``kernels.lma_fit_batch``: the batch of ~60 small numpy operations it replaced cost 2.4 ms per
burst part; its results agree with that version to rounding, ``tests/replay/test_fast_path_output.py``).
Its outputs are the measurements ``y = (df, dtau, dphi, A)`` of Eq. (3) with their covariance
from the whitened Jacobian, ``(J^T J)^-1``, mapped to ``y`` (unit noise variance: the
normalisation of the bank has already used the measured noise). :func:`model` is the model in
numpy (with its Jacobian), for synthesis and as the reference.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.gnss.correlators import interp_autocorrelation, replica_gram

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


class LmaResult(NamedTuple):
    """Per-interval discriminator outputs (leading axes as the input bank's)."""

    doppler_offset_hz: FloatArray
    code_offset_chips: FloatArray
    phase_cycles: FloatArray
    """Mid-interval carrier phase offset from the bank centre, cycles in (-0.5, 0.5]."""
    amplitude: FloatArray
    """|a|, normalised accumulation amplitude."""
    amplitude_complex: ComplexArray
    start_amplitude: ComplexArray
    """``a`` by linear least squares at the start point: for a start that does not depend on
    the interval's own data, ``E|a|^2 = |A|^2 + start_noise_var`` (an unbiased C/N0 estimate)."""
    start_noise_var: FloatArray
    """Var(Re a) + Var(Im a) of ``start_amplitude``."""
    covariance: FloatArray
    """(..., 4, 4) covariance of (doppler_offset_hz, code_offset_chips, phase_cycles, amplitude)."""
    valid: NDArray[np.bool_]
    """Converged inside the bank (|dtau| <= max offset, |df| < 1 / (2 Tp))."""


def _sinc(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """np.sinc and its derivative d/dx."""
    s = np.sinc(x)
    with np.errstate(invalid="ignore", divide="ignore"):
        ds = np.where(np.abs(x) > 1e-8, (np.cos(np.pi * x) - s) / x, 0.0)
    return s, ds


def _model_terms(
    theta: FloatArray, sub_mid_rel_s: FloatArray, sub_duration_s: float, offsets_chips: FloatArray, rho: FloatArray
) -> tuple[ComplexArray, ComplexArray, ComplexArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The factors of the model: ``a`` (..., 1, 1), ``g = S / a`` (..., P, M), the sub-block
    ramp / P (..., P), sinc and its derivative (...), R and dR/dtau (..., M)."""
    a = theta[..., 0] + 1j * theta[..., 1]
    df, dtau = theta[..., 2], theta[..., 3]
    n_sub = sub_mid_rel_s.size
    ramp = np.exp(2j * np.pi * df[..., None] * sub_mid_rel_s) / n_sub  # (..., P)
    s, ds = _sinc(df * sub_duration_s)
    r, dr = interp_autocorrelation(rho, dtau[..., None] - offsets_chips)  # (..., M)
    g = (ramp * s[..., None])[..., :, None] * r[..., None, :]  # (..., P, M)
    return a[..., None, None], g, ramp, s, ds, r, dr


def model(
    theta: FloatArray, sub_mid_rel_s: FloatArray, sub_duration_s: float, offsets_chips: FloatArray, rho: FloatArray
) -> tuple[ComplexArray, ComplexArray]:
    """Model ``S`` (..., P, M) and its Jacobian (..., P, M, 4) w.r.t. (Re a, Im a, df, dtau)."""
    a_, g, ramp, s, ds, r, dr = _model_terms(theta, sub_mid_rel_s, sub_duration_s, offsets_chips, rho)
    dg_df = (ramp * (2j * np.pi * sub_mid_rel_s * s[..., None] + sub_duration_s * ds[..., None]))[..., :, None] * r[
        ..., None, :
    ]
    dg_dtau = (ramp * s[..., None])[..., :, None] * dr[..., None, :]
    jac = np.stack([g, 1j * g, a_ * dg_df, a_ * dg_dtau], axis=-1)
    return a_ * g, jac


def _whitener(offsets_chips: FloatArray, rho: FloatArray, n_sub: int) -> FloatArray:
    """``W`` (..., M, M) with ``W (G / P) W^T = I``: whitens one sub-block's replica axis."""
    return np.sqrt(n_sub) * np.linalg.inv(np.linalg.cholesky(replica_gram(offsets_chips, rho)))


def lma_fit(
    bank: ComplexArray,
    sub_mid_rel_s: FloatArray,
    sub_duration_s: float,
    offsets_chips: FloatArray,
    autocorrelation: FloatArray,
    doppler0_hz: FloatArray,
    code0_chips: FloatArray,
    iterations: int = 1,
) -> LmaResult:
    """Fit the accumulation model to each interval's bank ``(..., P, M)``, batched.

    Start at ``(df, dtau) = (doppler0_hz, code0_chips)`` (the filter's prediction: the paper's
    feedback of the a-posteriori state into the next bank) with ``a`` by linear least squares.
    The first iteration is an undamped Gauss-Newton step, always taken: from a start that does
    not depend on the bank's noise it is a linear function of the data, so its output is
    unbiased with exactly the Jacobian covariance inside the triangle's linear region. Further
    iterations are Levenberg-Marquardt steps (accepted only if the cost drops; damping x10 on a
    failed step, /10 on a good one), which converge to the ML point but, at low C/N0, towards
    noise peaks.
    """
    from spin_att_nodes.gnss import kernels  # on first use: start-up does not import numba

    bank = np.asarray(bank, dtype=np.complex128)
    lead = bank.shape[:-2]
    n_sub, n_off = bank.shape[-2:]
    each = lead or (1,)  # one bank: a batch of one
    n = int(np.prod(each, dtype=np.int64))
    offs = np.asarray(offsets_chips, dtype=float)
    rho = np.asarray(autocorrelation, dtype=float)[..., None, :]  # broadcast over the interval axis
    wm = _whitener(offs, rho[..., None, :], n_sub)[..., 0, :, :]  # (..., 1, M, M): per track
    theta = np.empty((n, 4))
    start = np.empty(n, dtype=np.complex128)
    g_norm = np.empty(n)
    cov_y = np.empty((n, 4, 4))
    valid = np.empty(n, dtype=bool)
    kernels.lma_fit_batch(
        np.ascontiguousarray(bank.reshape(n, n_sub, n_off)), np.ascontiguousarray(sub_mid_rel_s, dtype=float),
        float(sub_duration_s), offs, np.ascontiguousarray(np.broadcast_to(rho, (*each, rho.shape[-1]))).reshape(n, -1),
        np.ascontiguousarray(np.broadcast_to(wm, (*each, n_off, n_off))).reshape(n, n_off, n_off),
        np.broadcast_to(np.asarray(doppler0_hz, dtype=float), each).reshape(n).copy(),
        np.broadcast_to(np.asarray(code0_chips, dtype=float), each).reshape(n).copy(),
        int(iterations), theta, start, g_norm, cov_y, valid,
    )
    theta = theta.reshape(*lead, 4)
    a = theta[..., 0] + 1j * theta[..., 1]
    return LmaResult(
        doppler_offset_hz=theta[..., 2],
        code_offset_chips=theta[..., 3],
        phase_cycles=np.angle(a) / (2.0 * np.pi),
        amplitude=np.abs(a),
        amplitude_complex=a,
        start_amplitude=start.reshape(lead),
        start_noise_var=2.0 / g_norm.reshape(lead),
        covariance=cov_y.reshape(*lead, 4, 4),
        valid=valid.reshape(lead),
    )
