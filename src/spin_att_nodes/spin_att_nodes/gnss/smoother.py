"""Square-root information RTS smoother (Bierman 1977, pp. 214-217; Section II, step 5), batched.

The forward pass (:func:`srif.srif_step`) keeps, for every interval k, the first block row of
Eq. (7): ``Rt_vv v_k + Rt_vx x_{k+1} = zeta_v``. With ``x_{k+1} = F x_k + v_k``, substituting
into the smoothed information of ``x_{k+1}`` gives, in the unknowns ``(v_k, x_k)``::

    [ Rt_vv + Rt_vx     Rt_vx F  | zeta_v    ]
    [ R*_{k+1}          R*_{k+1} F | z*_{k+1} ]

whose QR factorisation yields ``(R*_k, z*_k)`` in its lower-right block (Dyer-McReynolds). The
smoothed means are obtained directly: ``v*_k = Rt_vv^-1 (zeta_v - Rt_vx x*_{k+1})``,
``x*_k = F^-1 (x*_{k+1} - v*_k)``.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes import aot
from spin_att_nodes.gnss.srif import flat_batch

kernels = aot.kernels("spin_att_nodes.gnss.kernels")
"""The compiled loops of :mod:`.gnss.kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

FloatArray = NDArray[np.float64]


class Smoothed(NamedTuple):
    """Smoothed states and covariances at x_0 .. x_K (axis -2 / -3 is the interval index)."""

    x: FloatArray
    """(..., K+1, n)."""
    covariance: FloatArray
    """(..., K+1, n, n)."""


def rts_smooth(
    f: FloatArray,
    rt_vv: FloatArray,
    rt_vx: FloatArray,
    zeta_v: FloatArray,
    r_last: FloatArray,
    z_last: FloatArray,
    covariance: bool = True,
) -> Smoothed:
    """Backward pass over K kept rows. ``rt_vv``, ``rt_vx`` (..., K, n, n), ``zeta_v`` (..., K, n).

    ``r_last``, ``z_last`` are the filter's information of ``x_K`` (after the last step).
    ``f`` (n, n) is the transition matrix, the same for every interval. With ``covariance``
    False only the means are computed (no QR) and the covariances are NaN. The pass runs
    compiled (:func:`kernels.rts_backward`).
    """
    n_k = rt_vv.shape[-3]
    n = f.shape[-1]
    lead = rt_vv.shape[:-3]
    f = np.ascontiguousarray(f, dtype=float)
    xs = np.empty((*lead, n_k + 1, n))
    covs = np.empty((*lead, n_k + 1, n, n))
    flat = flat_batch
    f_inv = np.ascontiguousarray(np.linalg.inv(f), dtype=np.float64)
    kernels.rts_backward(f, f_inv, flat(rt_vv, lead, (n_k, n, n)), flat(rt_vx, lead, (n_k, n, n)),
                         flat(zeta_v, lead, (n_k, n)), flat(r_last, lead, (n, n)), flat(z_last, lead, (n,)), covariance,
                         xs.reshape(-1, n_k + 1, n), covs.reshape(-1, n_k + 1, n, n))
    return Smoothed(xs, covs)
