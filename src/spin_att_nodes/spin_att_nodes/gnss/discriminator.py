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
a fixed iteration budget. Its outputs are the measurements ``y = (df, dtau, dphi, A)`` of Eq. (3)
with their covariance from the whitened Jacobian, ``(J^T J)^-1``, mapped to ``y`` (unit noise
variance: the normalisation of the bank has already used the measured noise).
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


def _with_jacobian(
    a_: ComplexArray, g: ComplexArray, ramp: ComplexArray, s: FloatArray, ds: FloatArray, r: FloatArray, dr: FloatArray,
    sub_mid_rel_s: FloatArray, sub_duration_s: float,
) -> tuple[ComplexArray, ComplexArray]:
    """The model ``a g`` and its Jacobian from :func:`_model_terms`' factors (``a_`` in place of theirs)."""
    dg_df = (ramp * (2j * np.pi * sub_mid_rel_s * s[..., None] + sub_duration_s * ds[..., None]))[..., :, None] * r[
        ..., None, :
    ]
    dg_dtau = (ramp * s[..., None])[..., :, None] * dr[..., None, :]
    jac = np.stack([g, 1j * g, a_ * dg_df, a_ * dg_dtau], axis=-1)
    return a_ * g, jac


def model(
    theta: FloatArray, sub_mid_rel_s: FloatArray, sub_duration_s: float, offsets_chips: FloatArray, rho: FloatArray
) -> tuple[ComplexArray, ComplexArray]:
    """Model ``S`` (..., P, M) and its Jacobian (..., P, M, 4) w.r.t. (Re a, Im a, df, dtau)."""
    a_, g, ramp, s, ds, r, dr = _model_terms(theta, sub_mid_rel_s, sub_duration_s, offsets_chips, rho)
    return _with_jacobian(a_, g, ramp, s, ds, r, dr, sub_mid_rel_s, sub_duration_s)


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
    bank = np.asarray(bank, dtype=np.complex128)
    lead = bank.shape[:-2]
    n_sub, n_off = bank.shape[-2:]
    offs = np.asarray(offsets_chips, dtype=float)
    rho = np.asarray(autocorrelation, dtype=float)[..., None, :]  # broadcast over the interval axis
    wm = _whitener(offs, rho[..., None, :], n_sub)  # (..., 1, 1, M, M)
    wm_t = np.swapaxes(wm, -1, -2)[..., 0, :, :].astype(np.complex128)  # (..., 1, M, M)
    wm_c = wm.astype(np.complex128)

    def whiten_data(c: ComplexArray) -> FloatArray:
        w = c @ wm_t
        return np.concatenate([w.real.reshape(*lead, -1), w.imag.reshape(*lead, -1)], axis=-1)

    def whiten_jac(c: ComplexArray) -> FloatArray:
        w = wm_c @ c
        return np.concatenate([w.real.reshape(*lead, -1, 4), w.imag.reshape(*lead, -1, 4)], axis=-2)

    y = whiten_data(bank)
    theta = np.zeros((*lead, 4))
    theta[..., 2] = doppler0_hz
    theta[..., 3] = code0_chips
    unit = theta.copy()
    unit[..., 0] = 1.0
    # the model's factors at the start (df, dtau), for the amplitude's least squares and the first step
    a_unit, g, ramp, s, ds, r, dr = _model_terms(unit, sub_mid_rel_s, sub_duration_s, offs, rho)
    gw = whiten_data(a_unit * g)
    half = n_sub * n_off
    gw_c = gw[..., :half] + 1j * gw[..., half:]
    yc = y[..., :half] + 1j * y[..., half:]
    g_norm = np.maximum(np.sum(np.abs(gw_c) ** 2, -1), 1e-300)
    a0 = np.sum(np.conj(gw_c) * yc, -1) / g_norm
    theta[..., 0], theta[..., 1] = a0.real, a0.imag

    def residual_of(th: FloatArray) -> tuple[FloatArray, FloatArray]:
        m, jac = model(th, sub_mid_rel_s, sub_duration_s, offs, rho)
        return y - whiten_data(m), whiten_jac(jac)

    a_start = (theta[..., 0] + 1j * theta[..., 1])[..., None, None]
    m, jac = _with_jacobian(a_start, g, ramp, s, ds, r, dr, sub_mid_rel_s, sub_duration_s)
    res, jw = y - whiten_data(m), whiten_jac(jac)  # residual_of(theta), its factors computed once
    eye = np.eye(4)
    cost = np.zeros(lead)  # not compared: the first step is always taken
    mu = np.zeros(lead)
    for it in range(iterations):
        jwt = np.swapaxes(jw, -1, -2)
        jtj = jwt @ jw
        jtr = (jwt @ res[..., None])[..., 0]
        damp = jtj + mu[..., None, None] * (np.diagonal(jtj, axis1=-2, axis2=-1)[..., None] * eye) + 1e-9 * eye
        step = np.linalg.solve(damp, jtr[..., None])[..., 0]
        trial = theta + step
        if iterations == 1:  # the Gauss-Newton step is taken, and nothing uses its cost or Jacobian
            theta = trial
            break
        r_new, j_new = residual_of(trial)
        c_new = np.sum(r_new * r_new, -1)
        good = np.ones(lead, dtype=bool) if it == 0 else c_new < cost
        theta = np.where(good[..., None], trial, theta)
        cost = np.where(good, c_new, cost)
        res = np.where(good[..., None], r_new, res)
        jw = np.where(good[..., None, None], j_new, jw)
        mu = np.where(good, np.maximum(mu * 0.1, 1e-4), np.maximum(mu * 10.0, 1e-3))
    # covariance from the Jacobian at the start point for the single-step estimator (its J^T J
    # is the step's), else at the end
    if iterations != 1:
        jtj = np.swapaxes(jw, -1, -2) @ jw
    cov_theta = np.linalg.inv(jtj + 1e-9 * eye)
    a = theta[..., 0] + 1j * theta[..., 1]
    amp = np.abs(a)
    amp2 = np.maximum(amp**2, 1e-300)
    # y = (df, dtau, phase, |a|) as functions of theta = (Re a, Im a, df, dtau)
    jy = np.zeros((*lead, 4, 4))
    jy[..., 0, 2] = 1.0
    jy[..., 1, 3] = 1.0
    jy[..., 2, 0] = -theta[..., 1] / (2.0 * np.pi * amp2)
    jy[..., 2, 1] = theta[..., 0] / (2.0 * np.pi * amp2)
    jy[..., 3, 0] = theta[..., 0] / np.sqrt(amp2)
    jy[..., 3, 1] = theta[..., 1] / np.sqrt(amp2)
    cov_y = jy @ cov_theta @ np.swapaxes(jy, -1, -2)
    valid = (np.abs(theta[..., 3]) <= np.max(np.abs(offs))) & (np.abs(theta[..., 2]) < 0.5 / sub_duration_s)
    valid &= np.all(np.isfinite(cov_y), axis=(-1, -2))
    return LmaResult(
        doppler_offset_hz=theta[..., 2],
        code_offset_chips=theta[..., 3],
        phase_cycles=np.angle(a) / (2.0 * np.pi),
        amplitude=amp,
        amplitude_complex=a,
        start_amplitude=a0,
        start_noise_var=2.0 / g_norm,
        covariance=cov_y,
        valid=valid,
    )
