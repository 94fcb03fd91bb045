"""Square-root information filter step, Eqs. (6)-(7) (Bierman 1977, pp. 69-76, 115-122), batched.

Model: ``x_{k+1} = F x_k + v_k``, ``v_k ~ N(0, Q)`` (the paper's Gamma is the identity here) and
measurement ``W y_k = W H x_k + w`` with ``W`` a whitening matrix (``W Cov(y) W^T = I``).
The a-priori information of ``x_k`` is the pair ``(R_k, z_k)``: ``R_k x_k = z_k + noise(I)``.

One step stacks, in the unknowns ``(v_k, x_{k+1})`` (with ``x_k = F^-1 (x_{k+1} - v_k)``)::

    [ R_vv          0        | 0   ]      process noise, R_vv = chol(Q)^-1
    [ -R_k F^-1     R_k F^-1 | z_k ]      propagated prior
    [ -W H F^-1     W H F^-1 | W y ]      measurement of interval k

and QR-factorises it (Eq. 7) into ``[Rt_vv Rt_vx | zeta_v]``, ``[0 R_{k+1} | z_{k+1}]`` and the
residual ``zeta_r``; ``||zeta_r||^2`` is the measurement's contribution to the cost, which the
data-bit test of Eqs. (4)-(5) compares between hypotheses. The first block row is kept for the
smoother (:mod:`smoother`). Every array may carry leading batch axes.
"""
from __future__ import annotations

from typing import NamedTuple, cast

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class SrifStep(NamedTuple):
    """Output of :func:`srif_step` (leading batch axes as the inputs')."""

    r_next: FloatArray
    """(..., n, n) a-posteriori-propagated information matrix of x_{k+1}."""
    z_next: FloatArray
    """(..., n)."""
    rt_vv: FloatArray
    """(..., n, n) smoother row block, process-noise part."""
    rt_vx: FloatArray
    """(..., n, n) smoother row block, coupling to x_{k+1}."""
    zeta_v: FloatArray
    """(..., n)."""
    residual_sq: FloatArray
    """(...,) ||zeta_r||^2."""


def process_noise_information(q: FloatArray) -> FloatArray:
    """``R_vv`` with ``R_vv^T R_vv = Q^-1`` (inverse of the lower Cholesky factor of Q)."""
    return np.linalg.inv(np.linalg.cholesky(q))


def srif_step(
    r_k: FloatArray,
    z_k: FloatArray,
    f_inv: FloatArray,
    r_vv: FloatArray,
    wh: FloatArray,
    wy: FloatArray,
) -> SrifStep:
    """Measurement update of x_k with ``(W H, W y)`` and propagation to x_{k+1}, Eqs. (6)-(7).

    ``wh`` (..., m, n) and ``wy`` (..., m) are the whitened measurement rows (zero rows = no
    measurement). Returns the new information pair, the smoother rows and ``||zeta_r||^2``.
    """
    r_k = np.asarray(r_k, dtype=float)
    lead = np.broadcast_shapes(r_k.shape[:-2], np.shape(z_k)[:-1], wh.shape[:-2], np.shape(wy)[:-1])
    n = r_k.shape[-1]
    m = wh.shape[-2]
    a = np.zeros((*lead, 2 * n + m, 2 * n + 1))
    a[..., :n, :n] = r_vv
    rf = r_k @ f_inv
    a[..., n : 2 * n, :n] = -rf
    a[..., n : 2 * n, n : 2 * n] = rf
    a[..., n : 2 * n, 2 * n] = z_k
    hf = wh @ f_inv
    a[..., 2 * n :, :n] = -hf
    a[..., 2 * n :, n : 2 * n] = hf
    a[..., 2 * n :, 2 * n] = wy
    # LAPACK's raw output holds R in its upper triangle (transposed); only the two diagonal
    # blocks need their Householder vectors masked off
    r = np.swapaxes(np.linalg.qr(a, mode="raw")[0], -1, -2)
    return SrifStep(
        r_next=np.triu(r[..., n : 2 * n, n : 2 * n]),
        z_next=r[..., n : 2 * n, 2 * n],
        rt_vv=np.triu(r[..., :n, :n]),
        rt_vx=r[..., :n, n : 2 * n],
        zeta_v=r[..., :n, 2 * n],
        residual_sq=r[..., 2 * n, 2 * n] ** 2,
    )


def srif_estimate(r: FloatArray, z: FloatArray) -> FloatArray:
    """``x = R^-1 z`` (batched)."""
    return cast(FloatArray, np.linalg.solve(r, z[..., None])[..., 0])


def srif_covariance(r: FloatArray) -> FloatArray:
    """``P = R^-1 R^-T`` (batched)."""
    r_inv = np.linalg.inv(r)
    return cast(FloatArray, r_inv @ np.swapaxes(r_inv, -1, -2))
