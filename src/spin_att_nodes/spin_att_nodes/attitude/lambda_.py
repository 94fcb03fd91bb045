"""LAMBDA: integer least squares for carrier-phase ambiguities (Teunissen 1995).

Given float ambiguities ``a_hat`` (cycles) with covariance ``Q``, find the integer vectors ``z``
minimising ``(a_hat - z)^T Q^-1 (a_hat - z)``: the best and the runner-up. Written after
de Jonge & Tiberius (1996), "The LAMBDA method for integer ambiguity estimation:
implementation aspects", and RTKLIB's ``lambda.c`` (same algorithm, same test vectors):

1. ``Q = L^T diag(d) L`` with L unit lower triangular (:func:`ltdl`).
2. Decorrelation ``Z`` (unimodular) by integer Gauss transformations and symmetric
   permutations (:func:`reduce`), giving ``z_hat = Z^T a_hat`` with ``Q_z = Z^T Q Z``.
3. Schnorr-Euchner depth-first search with a shrinking ellipsoid for the two best
   integer vectors of the decorrelated problem (:func:`search`); back-transform ``a = Z^-T z``.
4. Quality: the ratio test ``s_2 / s_1`` and the bootstrapped success rate
   ``P = prod_i (2 Phi(1 / (2 sqrt(d_i))) - 1)`` (Teunissen 1998) from the decorrelated
   conditional variances ``d_i`` (``sigma_{i|I}^2``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes import aot

kernels = aot.kernels("spin_att_nodes.attitude.kernels")
"""The compiled loops of :mod:`.attitude.kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

Array = NDArray[np.float64]

SEARCH_LOOP_MAX = 100_000
"""Safety bound on search steps (RTKLIB uses 10000 for n <= 100; the decorrelated search is short)."""


class LambdaError(ValueError):
    """The ambiguity covariance is not positive definite, or the search did not finish."""


@dataclass(frozen=True)
class LambdaResult:
    """The two best integer vectors and their quality figures."""

    best: NDArray[np.int64]
    """Optimal integer vector (ILS solution), cycles."""
    second: NDArray[np.int64]
    """Runner-up integer vector, cycles."""
    squared_norm_best: float
    """``(a_hat - best)^T Q^-1 (a_hat - best)``."""
    squared_norm_second: float
    """The same for ``second``."""
    ratio: float
    """Ratio test statistic ``squared_norm_second / squared_norm_best`` (inf when best is exact)."""
    success_rate: float
    """Bootstrapped success rate of the decorrelated problem, a lower bound of the ILS one."""


def ltdl(q: ArrayLike) -> tuple[Array, Array]:
    """Factor ``Q = L^T diag(d) L`` (L unit lower triangular), processing rows from the last:
    ``d_i = a_ii``, row ``i`` of ``L`` is ``a_i,:i+1 / a_ii`` and ``a_:i,:i -= a_:i,i a_i,:i / a_ii``
    (compiled, :func:`.kernels.lambda_ltdl`).

    Raises:
        LambdaError: ``Q`` is not positive definite.
    """
    a = np.array(q, dtype=float)
    n = a.shape[0]
    low = np.zeros((n, n))
    d = np.zeros(n)
    if not kernels.lambda_ltdl(a, low, d):
        raise LambdaError("lambda: ambiguity covariance is not positive definite")
    return low, d


def reduce(low: Array, d: Array) -> Array:
    """Decorrelate in place (integer Gauss transformations + permutations); return ``Z``.

    After the call ``Z^T Q Z = L^T diag(d) L`` with the reduced ``L``, ``d``; ``Z`` is unimodular.
    From the last pair of ambiguities to the first: make ``|L_ij| <= 1/2`` below the diagonal of
    column j by integer Gauss transformations, and swap j and j + 1 (de Jonge & Tiberius 1996,
    Sect. 3.4) when that lowers ``d_(j+1)``, then start again from the last pair
    (compiled, :func:`.kernels.lambda_reduce`).
    """
    z = np.eye(d.size)
    kernels.lambda_reduce(low, d, z)
    return z


def search(low: Array, d: Array, z_hat: Array, m: int = 2) -> tuple[Array, Array]:
    """Schnorr-Euchner search for the ``m`` best integer vectors of ``L^T diag(d) L``:
    depth-first from the last level, each level's integers in zig-zag order around its
    conditional estimate, the ellipsoid shrinking to the m-th best squared norm found
    (compiled, :func:`.kernels.lambda_search`).

    Returns:
        (candidates (n, m), squared norms (m,)), ascending.

    Raises:
        LambdaError: the search did not finish within :data:`SEARCH_LOOP_MAX` steps.
    """
    cand = np.zeros((d.size, m))
    sq = np.zeros(m)
    if not kernels.lambda_search(np.ascontiguousarray(low, dtype=float), np.ascontiguousarray(d, dtype=float),
                                 np.ascontiguousarray(z_hat, dtype=float), cand, sq, SEARCH_LOOP_MAX):
        raise LambdaError("lambda: integer search did not finish")
    order = np.argsort(sq, kind="stable")
    return cand[:, order], sq[order]


def bootstrap_success_rate(d: ArrayLike) -> float:
    """``P = prod_i (2 Phi(1 / (2 sigma_{i|I})) - 1) = prod_i erf(1 / (2 sqrt(2 d_i)))``."""
    dd = np.asarray(d, dtype=float)
    return float(np.prod([math.erf(1.0 / (2.0 * math.sqrt(2.0 * x))) for x in dd]))


def solve(a_hat: ArrayLike, q: ArrayLike) -> LambdaResult:
    """LAMBDA: the two best integer vectors for float ambiguities ``a_hat`` with covariance ``Q``.

    Raises:
        LambdaError: ``Q`` not positive definite, or fewer than two candidates (n = 0).
    """
    a = np.asarray(a_hat, dtype=float)
    qm = np.asarray(q, dtype=float)
    if a.ndim != 1 or a.size == 0 or qm.shape != (a.size, a.size):
        raise LambdaError(f"lambda: need a_hat (n,) and Q (n, n), got {a.shape} and {qm.shape}")
    # Largest variance first: the LtDL then starts near the decorrelated order, so the
    # reduction needs few permutations (the optimum does not depend on the order).
    order = np.argsort(-np.diag(qm), kind="stable")
    low, d = ltdl(qm[np.ix_(order, order)])
    z = reduce(low, d)
    # Shift by the rounded float vector so the search runs near zero (exact: Z is integer).
    shift = np.floor(a[order] + 0.5)
    z_hat = z.T @ (a[order] - shift)
    cand, sq = search(low, d, z_hat, m=2)
    fixed = np.linalg.solve(z.T, cand)
    ints = np.empty((a.size, 2), dtype=np.int64)
    ints[order] = np.rint(fixed).astype(np.int64) + shift.astype(np.int64)[:, None]
    ratio = math.inf if sq[0] <= 0.0 else float(sq[1] / sq[0])
    return LambdaResult(
        best=ints[:, 0],
        second=ints[:, 1],
        squared_norm_best=float(sq[0]),
        squared_norm_second=float(sq[1]),
        ratio=ratio,
        success_rate=bootstrap_success_rate(d),
    )
