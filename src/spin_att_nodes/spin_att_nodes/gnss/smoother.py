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

from spin_att_nodes.gnss.srif import srif_covariance, srif_estimate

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
    False only the means are computed (no QR) and the covariances are NaN.
    """
    n_k = rt_vv.shape[-3]
    n = f.shape[-1]
    lead = rt_vv.shape[:-3]
    f_inv = np.linalg.inv(f)
    xs = np.empty((*lead, n_k + 1, n))
    covs = np.empty((*lead, n_k + 1, n, n))
    r_s, z_s = r_last, z_last
    x_s = srif_estimate(r_s, z_s)
    xs[..., n_k, :] = x_s
    covs[..., n_k, :, :] = srif_covariance(r_s) if covariance else np.nan
    a = np.zeros((*lead, 2 * n, 2 * n + 1))
    for k in range(n_k - 1, -1, -1):
        rvv, rvx, zv = rt_vv[..., k, :, :], rt_vx[..., k, :, :], zeta_v[..., k, :]
        v_s = srif_estimate(rvv, zv - (rvx @ x_s[..., None])[..., 0])
        x_s = (f_inv @ (x_s - v_s)[..., None])[..., 0]
        xs[..., k, :] = x_s
        if not covariance:
            covs[..., k, :, :] = np.nan
            continue
        a[..., :n, :n] = rvv + rvx
        a[..., :n, n : 2 * n] = rvx @ f
        a[..., :n, 2 * n] = zv
        a[..., n:, :n] = r_s
        a[..., n:, n : 2 * n] = r_s @ f
        a[..., n:, 2 * n] = z_s
        # numpy 2.4's stubs type every mode as QRResult; mode="r" returns R alone
        r: FloatArray = np.linalg.qr(a, mode="r")  # type: ignore[assignment]
        r_s, z_s = r[..., n : 2 * n, n : 2 * n], r[..., n : 2 * n, 2 * n]
        covs[..., k, :, :] = srif_covariance(r_s)
    return Smoothed(xs, covs)
