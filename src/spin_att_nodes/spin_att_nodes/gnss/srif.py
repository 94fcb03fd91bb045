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

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes import aot

kernels = aot.kernels("spin_att_nodes.gnss.kernels")
"""The compiled loops of :mod:`.gnss.kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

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


def flat_batch(x: FloatArray, lead: tuple[int, ...], tail: tuple[int, ...]) -> FloatArray:
    """``x`` broadcast to ``lead + tail`` as a contiguous float64 (prod(lead), *tail) array (what
    the compiled filter and smoother steps take)."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (*lead, *tail))).reshape(-1, *tail)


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
    The stacking and the Householder QR run compiled (:func:`kernels.srif_steps`).
    """
    r_k = np.asarray(r_k, dtype=float)
    lead = np.broadcast_shapes(r_k.shape[:-2], np.shape(z_k)[:-1], wh.shape[:-2], np.shape(wy)[:-1])
    n = r_k.shape[-1]
    m = wh.shape[-2]

    b = int(np.prod(lead, dtype=np.int64))
    out = SrifStep(np.empty((b, n, n)), np.empty((b, n)), np.empty((b, n, n)), np.empty((b, n, n)), np.empty((b, n)),
                   np.empty(b))
    flat = flat_batch
    kernels.srif_steps(flat(r_k, lead, (n, n)), flat(z_k, lead, (n,)), flat(f_inv, (), (n, n))[0],
                       flat(r_vv, (), (n, n))[0], flat(wh, lead, (m, n)), flat(wy, lead, (m,)), *out)
    return SrifStep(*(x.reshape((*lead, *x.shape[1:])) for x in out))


def srif_estimate(r: FloatArray, z: FloatArray) -> FloatArray:
    """``x = R^-1 z`` (batched; ``R`` upper triangular, as every R of the filter and smoother)."""
    r = np.asarray(r, dtype=float)
    out = np.empty(np.broadcast_shapes(r.shape[:-1], np.shape(z)))
    n = r.shape[-1]
    lead = out.shape[:-1]
    kernels.estimates(flat_batch(r, lead, (n, n)), flat_batch(z, lead, (n,)), out.reshape(-1, n))
    return out


def srif_covariance(r: FloatArray) -> FloatArray:
    """``P = R^-1 R^-T`` (batched; ``R`` upper triangular)."""
    r = np.ascontiguousarray(r, dtype=float)
    out = np.empty(r.shape)
    kernels.covariances(r.reshape(-1, *r.shape[-2:]), out.reshape(-1, *r.shape[-2:]))
    return out
