"""Compiled rows of the magnetometer and HCI models (:mod:`.mag_hci`; numba, scalar loops, cached).

* :func:`mag_rows`: :class:`.mag_hci.MagModel`'s prediction ``b = A(q(t)) B_eci``, the eliminated
  bias and the whitened rows with their Jacobian.
* :func:`hci_rows`: :class:`.mag_hci.HciModel`'s limb function, its rate and the whitened time rows
  with their Jacobian.

Both rotate by ``A(q(t)) = A(p(t)) A(q0)`` (``q = q0 (x) p``, Eq. 12; ``Phi_tt = A(p)`` from the
propagation) and take the propagation's arrays whole with the model's ``time_index`` into them,
with one leading candidate row (shared by all candidates) or K. numpy did the same in ~100 small
array operations per call, whose overhead was the whole cost of the models in the batch's LM.

This module imports numba; :mod:`.mag_hci` reaches it through :func:`spin_att_nodes.aot.kernels`
(built ahead of time where ``make setup`` built them, else this module on first use), so start-up
does not pay for it.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.attitude.kernels import dcm_body_eci_into

Array = NDArray[np.float64]
jit = numba.njit(cache=True, nogil=True)


@jit
def _body(a: Array, t: Array, v: Array) -> tuple[float, float, float]:
    """``t a v`` for 3x3 ``t``, ``a`` and a 3-vector ``v``: ``A(p) A(q0) v_eci``."""
    v0 = a[0, 0] * v[0] + a[0, 1] * v[1] + a[0, 2] * v[2]
    v1 = a[1, 0] * v[0] + a[1, 1] * v[1] + a[1, 2] * v[2]
    v2 = a[2, 0] * v[0] + a[2, 1] * v[1] + a[2, 2] * v[2]
    return (t[0, 0] * v0 + t[0, 1] * v1 + t[0, 2] * v2, t[1, 0] * v0 + t[1, 1] * v1 + t[1, 2] * v2,
            t[2, 0] * v0 + t[2, 1] * v1 + t[2, 2] * v2)


@jit
def mag_rows(q0: Array, phi_tt: Array, phi_tw: Array, index: NDArray[np.int64], field_body: Array, field_eci: Array,
             sigma: Array, gain: Array, bias_sigma: float, r_out: Array, j_out: Array, b_out: Array, bias_out: Array) -> None:
    """The magnetometer rows of K candidates ``q0`` (K, 4) (:class:`.mag_hci.MagModel`).

    ``b = A(q(t)) B_eci`` into ``b_out`` (K, M, 3); the bias estimate ``sum_i c_i (z_i - b_i)``
    (``gain`` c, zeros without a bias) into ``bias_out`` (K, 3); the whitened rows ``(z - b -
    bias) / sigma`` (and ``-bias / bias_sigma`` where ``bias_sigma > 0``) into ``r_out`` (K, R);
    with ``j_out`` (K, R, 6) (not (0, R, 6)) their Jacobian: ``[b x] [Phi_tt | Phi_tw]`` less its
    gain-weighted sum, over the same sigmas. ``phi_tt``, ``phi_tw``: (K or 1, N, 3, 3) of the
    propagation, the model's samples at ``index`` (M,).
    """
    m_n = index.size
    want_jac = j_out.shape[0] > 0
    a = np.empty((3, 3))
    jac_bias = np.zeros((3, 6))
    for k in range(q0.shape[0]):
        kp = 0 if phi_tt.shape[0] == 1 else k
        dcm_body_eci_into(q0[k], a)
        bias = np.zeros(3)
        jac_bias[:] = 0.0
        for i in range(m_n):
            n = index[i]
            b = _body(a, phi_tt[kp, n], field_eci[i])
            c = gain[i]
            for ax in range(3):
                b_out[k, i, ax] = b[ax]
                r_out[k, 3 * i + ax] = field_body[i, ax] - b[ax]
                bias[ax] += c * r_out[k, 3 * i + ax]
            if want_jac:
                for col in range(6):
                    f = phi_tt[kp, n] if col < 3 else phi_tw[kp, n]
                    c0, c1, c2 = f[0, col % 3], f[1, col % 3], f[2, col % 3]
                    j_out[k, 3 * i, col] = b[1] * c2 - b[2] * c1
                    j_out[k, 3 * i + 1, col] = b[2] * c0 - b[0] * c2
                    j_out[k, 3 * i + 2, col] = b[0] * c1 - b[1] * c0
                    for ax in range(3):
                        jac_bias[ax, col] += c * j_out[k, 3 * i + ax, col]
        for ax in range(3):
            bias_out[k, ax] = bias[ax]
            for i in range(m_n):
                row = 3 * i + ax
                r_out[k, row] = (r_out[k, row] - bias[ax]) / sigma[i]
                if want_jac:
                    for col in range(6):
                        j_out[k, row, col] = (j_out[k, row, col] - jac_bias[ax, col]) / sigma[i]
            if bias_sigma > 0.0:
                r_out[k, 3 * m_n + ax] = -bias[ax] / bias_sigma
                if want_jac:
                    for col in range(6):
                        j_out[k, 3 * m_n + ax, col] = -jac_bias[ax, col] / bias_sigma


@jit
def hci_rows(q0: Array, phi_tt: Array, phi_tw: Array, omega: Array, index: NDArray[np.int64], nadir_eci: Array,
             boresight: Array, rho: Array, sigma: Array, min_rate: float, g_out: Array, dg_out: Array, g_dot_out: Array,
             r_out: Array, j_out: Array) -> None:
    """The HCI rows of K candidates ``q0`` (K, 4) (:class:`.mag_hci.HciModel`).

    With the nadir in body ``n = A(q(t)) nadir_eci`` and ``cos alpha = n . u`` (boresight ``u``):
    ``g = alpha - rho`` into ``g_out`` (K, H), ``dg/ddtheta(t) = (n x u) / sin(alpha)`` into
    ``dg_out`` (K, H, 3), ``g_dot = dg . omega`` into ``g_dot_out``, the time rows ``-g / (sigma
    max(|g_dot|, min_rate))`` into ``r_out`` (K, H) and, with ``j_out`` (K, H, 6) (not (0, H, 6)),
    ``dg [Phi_tt | Phi_tw]`` over the same scale. ``phi_tt``, ``phi_tw`` (K or 1, N, 3, 3) and
    ``omega`` (K or 1, N, 3): the propagation, the crossings at ``index`` (H,).
    """
    want_jac = j_out.shape[0] > 0
    a = np.empty((3, 3))
    for k in range(q0.shape[0]):
        kp = 0 if phi_tt.shape[0] == 1 else k
        dcm_body_eci_into(q0[k], a)
        for i in range(index.size):
            n_i = index[i]
            n = _body(a, phi_tt[kp, n_i], nadir_eci[i])
            u0, u1, u2 = boresight[i, 0], boresight[i, 1], boresight[i, 2]
            cos_a = min(max(n[0] * u0 + n[1] * u1 + n[2] * u2, -1.0), 1.0)
            sin_a = max(math.sqrt(1.0 - cos_a * cos_a), 1e-9)
            g = math.acos(cos_a) - rho[i]
            d0, d1, d2 = (n[1] * u2 - n[2] * u1) / sin_a, (n[2] * u0 - n[0] * u2) / sin_a, (n[0] * u1 - n[1] * u0) / sin_a
            g_dot = d0 * omega[kp, n_i, 0] + d1 * omega[kp, n_i, 1] + d2 * omega[kp, n_i, 2]
            scale = 1.0 / (sigma[i] * max(abs(g_dot), min_rate))
            g_out[k, i], g_dot_out[k, i] = g, g_dot
            dg_out[k, i, 0], dg_out[k, i, 1], dg_out[k, i, 2] = d0, d1, d2
            r_out[k, i] = -g * scale
            if want_jac:
                for col in range(6):
                    f = phi_tt[kp, n_i] if col < 3 else phi_tw[kp, n_i]
                    j_out[k, i, col] = (d0 * f[0, col % 3] + d1 * f[1, col % 3] + d2 * f[2, col % 3]) * scale
