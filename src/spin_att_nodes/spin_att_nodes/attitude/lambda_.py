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
    """Factor ``Q = L^T diag(d) L`` (L unit lower triangular), processing rows from the last.

    Raises:
        LambdaError: ``Q`` is not positive definite.
    """
    a = np.array(q, dtype=float)
    n = a.shape[0]
    low = np.zeros((n, n))
    d = np.zeros(n)
    for i in range(n - 1, -1, -1):
        d[i] = a[i, i]
        if not d[i] > 0.0:
            raise LambdaError("lambda: ambiguity covariance is not positive definite")
        row = a[i, : i + 1] / math.sqrt(d[i])
        a[:i, :i] -= np.outer(row[:i], row[:i])
        low[i, : i + 1] = row / row[i]
    return low, d


def _gauss(low: Array, z: Array, i: int, j: int) -> None:
    """Integer Gauss transformation: make ``|L[i, j]| <= 1/2`` (column j minus mu times column i)."""
    mu = math.floor(low[i, j] + 0.5)
    if mu != 0:
        low[i:, j] -= mu * low[i:, i]
        z[:, j] -= mu * z[:, i]


def _permute(low: Array, d: Array, j: int, delta: float, z: Array) -> None:
    """Swap ambiguities j and j+1, updating L and d (de Jonge & Tiberius 1996, Sect. 3.4)."""
    eta = d[j] / delta
    lam = d[j + 1] * low[j + 1, j] / delta
    d[j] = eta * d[j + 1]
    d[j + 1] = delta
    a0 = low[j, :j].copy()
    a1 = low[j + 1, :j].copy()
    low[j, :j] = -low[j + 1, j] * a0 + a1
    low[j + 1, :j] = eta * a0 + lam * a1
    low[j + 1, j] = lam
    low[j + 2 :, [j, j + 1]] = low[j + 2 :, [j + 1, j]]
    z[:, [j, j + 1]] = z[:, [j + 1, j]]


def reduce(low: Array, d: Array) -> Array:
    """Decorrelate in place (integer Gauss transformations + permutations); return ``Z``.

    After the call ``Z^T Q Z = L^T diag(d) L`` with the reduced ``L``, ``d``; ``Z`` is unimodular.
    """
    n = d.size
    z = np.eye(n)
    j = n - 2
    k = n - 2
    while j >= 0:
        if j <= k:
            for i in range(j + 1, n):
                _gauss(low, z, i, j)
        delta = d[j] + low[j + 1, j] ** 2 * d[j + 1]
        if delta + 1e-6 < d[j + 1]:
            _permute(low, d, j, delta, z)
            k = j
            j = n - 2
        else:
            j -= 1
    return z


def _sgn(x: float) -> float:
    return -1.0 if x <= 0.0 else 1.0


def search(low: Array, d: Array, z_hat: Array, m: int = 2) -> tuple[Array, Array]:
    """Schnorr-Euchner search for the ``m`` best integer vectors of ``L^T diag(d) L``.

    Returns:
        (candidates (n, m), squared norms (m,)), ascending.

    Raises:
        LambdaError: the search did not finish within :data:`SEARCH_LOOP_MAX` steps.
    """
    n = d.size
    s_mat = np.zeros((n, n))
    dist = np.zeros(n)
    zb = np.zeros(n)
    zc = np.zeros(n)
    step = np.zeros(n)
    cand = np.zeros((n, m))
    sq = np.zeros(m)
    found = 0
    imax = 0
    maxdist = math.inf
    k = n - 1
    zb[k] = z_hat[k]
    zc[k] = math.floor(zb[k] + 0.5)
    y = zb[k] - zc[k]
    step[k] = _sgn(y)
    for _ in range(SEARCH_LOOP_MAX):
        newdist = dist[k] + y * y / d[k]
        if newdist < maxdist:
            if k != 0:  # go down a level
                k -= 1
                dist[k] = newdist
                s_mat[k, : k + 1] = s_mat[k + 1, : k + 1] + (zc[k + 1] - zb[k + 1]) * low[k + 1, : k + 1]
                zb[k] = z_hat[k] + s_mat[k, k]
                zc[k] = math.floor(zb[k] + 0.5)
                y = zb[k] - zc[k]
                step[k] = _sgn(y)
            else:  # a full candidate
                if found < m:
                    if found == 0 or newdist > sq[imax]:
                        imax = found
                    cand[:, found] = zc
                    sq[found] = newdist
                    found += 1
                else:
                    if newdist < sq[imax]:
                        cand[:, imax] = zc
                        sq[imax] = newdist
                        imax = int(np.argmax(sq))
                    maxdist = sq[imax]
                zc[0] += step[0]  # next valid integer at level 0 (zig-zag)
                y = zb[0] - zc[0]
                step[0] = -step[0] - _sgn(step[0])
        else:  # exit this level, move up
            if k == n - 1:
                break
            k += 1
            zc[k] += step[k]
            y = zb[k] - zc[k]
            step[k] = -step[k] - _sgn(step[k])
    else:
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
