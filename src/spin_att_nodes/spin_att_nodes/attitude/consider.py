"""Consider covariance: what the pre-flight knowledge that an estimator does not estimate adds to
its covariance (Bierman 1977, Ch. VII; Tapley, Schutz & Born 2004, Sec. 6.3).

A Gauss-Newton estimate ``x = N^-1 J^T W r`` (information ``N``) moves by
``dx_p = N^-1 J^T W dr_p`` when an unestimated parameter ``p``, known to 1-sigma ``s_p``, is off
by ``s_p`` and so changes the residual by ``dr_p``. For independent parameters the covariance
that covers them is ``P_c = P + sum_p dx_p dx_p^T``. The sigmas ``s_p`` are the flight team's
knowledge (the scenario's ``knowledge`` section, copied into the parameter file), never values
tuned against truth.

Inertia: the estimators assume the nominal tensor. Each principal moment is known to a fraction
``f`` of its value; the principal axes to ``a`` rad per axis, and a rotation ``a`` about axis
``k`` changes the product of inertia ``J_ij`` (``i, j != k``) by ``a (J_ii - J_jj)``
(``R J R^T ~ J + [a x] J - J [a x]``). :func:`inertia_perturbations` gives the six tensors.
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def inertia_perturbations(inertia_kg_m2: Array, sigma_fraction: float, axis_sigma_rad: float) -> list[Array]:
    """The nominal tensor with each of its six independent elements off by its 1-sigma (module
    docstring); empty when both sigmas are 0."""
    j = np.asarray(inertia_kg_m2, dtype=float)
    out = []
    for i in range(3):
        if sigma_fraction > 0.0:
            d = np.zeros((3, 3))
            d[i, i] = sigma_fraction * j[i, i]
            out.append(j + d)
    for i, k in ((0, 1), (0, 2), (1, 2)):
        s = axis_sigma_rad * abs(j[i, i] - j[k, k])
        if s > 0.0:
            d = np.zeros((3, 3))
            d[i, k] = d[k, i] = s
            out.append(j + d)
    return out


def consider_covariance(covariance: Array, shifts: Iterable[Array]) -> Array:
    """``P + sum_p dx_p dx_p^T`` for the estimate shifts ``dx_p`` (module docstring)."""
    p = np.array(covariance, dtype=float)
    for dx in shifts:
        p += np.outer(dx, dx)
    return 0.5 * (p + p.T)
