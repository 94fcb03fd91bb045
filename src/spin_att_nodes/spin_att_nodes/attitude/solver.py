"""One Gauss-Newton / Levenberg-Marquardt core for the attitude estimators.

A problem is given by two callables over its own state type ``S``:

* ``linearize(x) -> Linearization``: the whitened residual ``r`` (R,) and Jacobian ``J``
  (R, n), dense or scipy.sparse, with the convention of the batch (Eq. 14):
  ``r(x (+) dx) ~ r - J dx``, so the Gauss-Newton step solves ``(J^T J) dx = J^T r`` and the
  cost is ``r^T r`` (chi-square units);
* ``retract(x, dx) -> S``: apply a step (e.g. the multiplicative quaternion step of Eq. 15).

:func:`levenberg_marquardt` damps the normal equations Marquardt's way,
``(N + mu diag(N)) dx = g`` (Eq. 15's soft constraints, scaled per unknown by its own
information), keeps a step when the re-linearised cost drops (then ``mu`` shrinks by
``damping_down``), else grows ``mu`` by ``damping_up`` and retries; it stops (converged) when the
Gauss-Newton decrement ``g^T N^-1 g`` (what a full step could still gain) or the achieved
decrease falls below ``cost_tolerance (1 + J)`` (the decrement also below the absolute
``decrement_tolerance``), and (not converged) when ``mu`` exceeds
``damping_max`` without a decrease or after ``max_iterations``. :func:`solve_normal` is the one linear solve: dense Cholesky-free
``numpy.linalg.solve`` or sparse LU (SuperLU with COLAMD ordering) for a sparse ``N``.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

Array = NDArray[np.float64]
S = TypeVar("S")


GN_DAMPING = 1e-12
"""Relative damping of the Gauss-Newton solve (a numerical floor on the diagonal); below it the
LM step is the Gauss-Newton step."""


@dataclass(frozen=True)
class ArrowheadMatrix:
    """A symmetric ``N = [[A, B], [B^T, C]]`` held by its structure (:class:`Arrowhead`): ``A``
    banded in LAPACK lower band storage, the border ``B`` and the corner ``C`` dense. Built by
    :meth:`Arrowhead.assemble`; the LM core damps it (:func:`_damped`) and :meth:`Arrowhead.factor`
    takes it without a sparse round trip."""

    band: Array
    """(bandwidth + 1, n_band): ``band[i - j, j] = A[i, j]`` for ``i >= j``."""
    border: Array
    """(n_band, G)."""
    corner: Array
    """(G, G)."""

    def diagonal(self) -> Array:
        return np.concatenate([self.band[0], np.diag(self.corner)])

    def plus_diagonal(self, d: Array) -> ArrowheadMatrix:
        """``N + diag(d)``."""
        n_band = self.band.shape[1]
        band = self.band.copy()
        band[0] += d[:n_band]
        return ArrowheadMatrix(band, self.border, self.corner + np.diag(d[n_band:]))

    def toarray(self) -> Array:
        """The dense ``N`` (for tests and small problems)."""
        n_band, n_g = self.border.shape
        full = np.zeros((n_band + n_g, n_band + n_g))
        for off in range(self.band.shape[0]):
            i = np.arange(off, n_band)
            full[i, i - off] = self.band[off, : n_band - off]
            full[i - off, i] = self.band[off, : n_band - off]
        full[:n_band, n_band:], full[n_band:, :n_band], full[n_band:, n_band:] = self.border, self.border.T, self.corner
        return full


NormalMatrix = Array | sp.csc_matrix | ArrowheadMatrix
"""``N = J^T J`` as the LM core takes it: dense, sparse, or by its arrowhead structure."""


@dataclass(frozen=True)
class Linearization:
    """Whitened residual and Jacobian at a point (``r(x (+) dx) ~ r - J dx``)."""

    residual: Array
    jacobian: Array | sp.csr_matrix | None
    """None only with ``normal`` given (a problem that needs no ``J`` for its steps)."""
    normal: tuple[NormalMatrix, Array] | None = None
    """``(J^T J, J^T r)`` when the problem assembles them itself from its structure (e.g.
    :meth:`Arrowhead.assemble`); None: :func:`normal_equations` forms them from ``J``."""

    @property
    def cost(self) -> float:
        return float(self.residual @ self.residual)


@dataclass(frozen=True)
class LMSettings:
    max_iterations: int = 30
    damping_initial: float = 1e-4
    damping_up: float = 10.0
    damping_down: float = 10.0
    damping_max: float = 1e10
    cost_tolerance: float = 1e-9
    """Relative: stop when a decrease (achieved, or the Gauss-Newton decrement) is below ``cost_tolerance (1 + J)``."""
    decrement_tolerance: float = 0.0
    """Absolute, chi-square units: stop when the Gauss-Newton decrement ``dx^T N dx`` is below it (the
    optimum is then within ``sqrt(decrement_tolerance)`` sigma)."""


@dataclass(frozen=True)
class LMResult(Generic[S]):
    x: S
    linearization: Linearization
    cost: float
    iterations: int
    converged: bool
    reason: str


def normal_equations(lin: Linearization) -> tuple[NormalMatrix, Array]:
    """``N = J^T J`` (sparse when J is) and ``g = J^T r`` (the linearisation's own when it has them)."""
    if lin.normal is not None:
        return lin.normal
    j = lin.jacobian
    if j is None:
        raise ValueError("normal_equations: a linearisation without a Jacobian must carry its normal equations")
    if sp.issparse(j):
        jt = j.T.tocsr()
        return (jt @ j).tocsc(), np.asarray(jt @ lin.residual, dtype=float)
    ja = np.asarray(j)
    return ja.T @ ja, ja.T @ lin.residual


def solve_normal(n_mat: NormalMatrix, rhs: Array) -> Array:
    """``N^-1 rhs`` (rhs (n,) or (n, k)); sparse LU for a sparse ``N``, dense for an arrowhead one
    (a problem with that structure passes :meth:`Arrowhead.factor` as its ``linear_solve``)."""
    if isinstance(n_mat, ArrowheadMatrix):
        n_mat = n_mat.toarray()
    if sp.issparse(n_mat):
        return np.asarray(spla.splu(sp.csc_matrix(n_mat)).solve(np.asarray(rhs, dtype=float)), dtype=float)
    return np.asarray(np.linalg.solve(n_mat, rhs), dtype=float)


def _damped(n_mat: NormalMatrix, mu: float) -> NormalMatrix:
    diag = n_mat.diagonal()
    scale = mu * np.maximum(diag, 1e-12 * max(float(diag.max()), 1e-300))
    if isinstance(n_mat, ArrowheadMatrix):
        return n_mat.plus_diagonal(scale)
    if sp.issparse(n_mat):
        return (n_mat + sp.diags(scale)).tocsc()
    return np.asarray(n_mat) + np.diag(scale)


def levenberg_marquardt(
    linearize: Callable[[S], Linearization],
    retract: Callable[[S, Array], S],
    x0: S,
    settings: LMSettings | None = None,
    linear_solve: Callable[[NormalMatrix, Array], Array] | None = None,
) -> LMResult[S]:
    """Minimise ``r(x)^T r(x)`` from ``x0`` (module docstring); ``linear_solve(N, g)`` replaces
    :func:`solve_normal` (e.g. an :class:`Arrowhead` factorisation for a smoother)."""
    st = settings or LMSettings()
    solve = linear_solve or solve_normal
    x, lin = x0, linearize(x0)
    cost = lin.cost
    mu = st.damping_initial
    n_mat, grad = normal_equations(lin)
    for it in range(1, st.max_iterations + 1):
        # Gauss-Newton step and decrement g^T N^-1 g (what a full step could still gain); the
        # step is also the damped one while mu is negligible (one factorisation per iteration).
        dx_gn = solve(_damped(n_mat, GN_DAMPING), grad)
        if float(grad @ dx_gn) <= st.cost_tolerance * (1.0 + cost) + st.decrement_tolerance:
            return LMResult(x, lin, cost, it - 1, True, "Gauss-Newton decrement below tolerance")
        while True:
            dx = dx_gn if mu <= GN_DAMPING else solve(_damped(n_mat, mu), grad)
            x_new = retract(x, dx)
            lin_new = linearize(x_new)
            if lin_new.cost < cost:
                break
            mu = max(mu, GN_DAMPING) * st.damping_up
            if mu > st.damping_max:
                return LMResult(x, lin, cost, it - 1, False, "no decrease at the largest damping")
        decrease = cost - lin_new.cost
        x, lin, cost = x_new, lin_new, lin_new.cost
        mu = mu / st.damping_down
        n_mat, grad = normal_equations(lin)
        if decrease <= st.cost_tolerance * (1.0 + cost):
            return LMResult(x, lin, cost, it, True, "cost decrease below tolerance")
    return LMResult(x, lin, cost, st.max_iterations, False, f"not converged in {st.max_iterations} iterations")


PIVOT_RATIO_MIN = 1e-14
"""Smallest pivot ``L_ii^2 / N_ii`` an :class:`Arrowhead` accepts: the share of unknown i's own
information left once the unknowns before it are known. Below it the conditional variance is
rounding noise (``eps / ratio`` > 2 %): the data do not determine that unknown (healthy smoother
runs of 60-300 s stay above 2e-11)."""


class NotPositiveDefiniteError(RuntimeError):
    """The normal equations are not (numerically) positive definite: the data do not determine
    the unknowns. ``unknown`` is the first one whose pivot failed (its index in ``N``)."""

    def __init__(self, unknown: int, what: str) -> None:
        super().__init__(f"normal equations not positive definite at unknown {unknown} ({what})")
        self.unknown = unknown




@dataclass(frozen=True)
class Arrowhead:
    """Factorisation of a symmetric positive-definite ``N = [[A, B], [B^T, C]]`` whose leading
    ``n_band`` unknowns form a band matrix ``A`` (half-bandwidth ``bandwidth``: e.g. the knots of
    a smoother, each coupled to its neighbours only) and whose last ``n - n_band`` (the global
    parameters) are dense: banded Cholesky of ``A`` (LAPACK pbtrf), ``Z = A^-1 B`` and the Schur
    complement ``S = C - B^T Z``. Never forms a dense n x n matrix."""

    a_band: Array
    """``A`` in LAPACK lower band storage, Cholesky-factored."""
    z: Array
    """``A^-1 B`` (n_band, G)."""
    b: Array
    """``B`` (n_band, G)."""
    s_chol: Array
    """Cholesky factor of the Schur complement (G, G)."""
    n_band: int

    @staticmethod
    def factor(n_mat: sp.spmatrix | Array | ArrowheadMatrix, n_band: int, bandwidth: int) -> Arrowhead:
        import scipy.linalg as sla

        if isinstance(n_mat, ArrowheadMatrix):
            if n_mat.band.shape != (bandwidth + 1, n_band):
                raise ValueError(f"arrowhead: band {n_mat.band.shape} is not ({bandwidth + 1}, {n_band})")
            ab, b, cmat = n_mat.band, n_mat.border, n_mat.corner
        else:
            ab, b, cmat = Arrowhead._blocks(n_mat, n_band, bandwidth)
        chol = Arrowhead._cholesky(lambda: sla.cholesky_banded(ab, lower=True), 0, "banded block")
        Arrowhead._check_pivots(chol[0] ** 2, ab[0], 0, "banded block")
        z = np.asarray(sla.cho_solve_banded((chol, True), b), dtype=float) if b.size else b
        s: Array = 0.5 * (cmat - b.T @ z + (cmat - b.T @ z).T)
        s_chol = s
        if s.size:
            s_chol = Arrowhead._cholesky(lambda: np.linalg.cholesky(s), n_band, "Schur complement of the border")
            Arrowhead._check_pivots(np.diag(s_chol) ** 2, np.diag(cmat), n_band, "Schur complement of the border")
        return Arrowhead(chol, z, b, s_chol, n_band)

    @staticmethod
    def _blocks(n_mat: sp.spmatrix | Array, n_band: int, bandwidth: int) -> tuple[Array, Array, Array]:
        """(band of ``A``, ``B``, ``C``) of a sparse or dense ``N``."""
        coo = sp.coo_matrix(n_mat)  # type: ignore[arg-type]
        coo.sum_duplicates()  # unique (row, column) pairs: the blocks fill by assignment
        r, c, v = coo.row, coo.col, coo.data
        n_g = coo.shape[0] - n_band
        in_a = (r < n_band) & (c <= r)
        if np.any(r[in_a] - c[in_a] > bandwidth):
            raise ValueError(f"arrowhead: the banded block has entries beyond bandwidth {bandwidth}")
        ab = np.zeros((bandwidth + 1, n_band))
        ab[r[in_a] - c[in_a], c[in_a]] = v[in_a]
        in_b = (r < n_band) & (c >= n_band)
        b = np.zeros((n_band, n_g))
        b[r[in_b], c[in_b] - n_band] = v[in_b]
        in_c = (r >= n_band) & (c >= n_band)
        cmat = np.zeros((n_g, n_g))
        cmat[r[in_c] - n_band, c[in_c] - n_band] = v[in_c]
        return ab, b, cmat

    @staticmethod
    def _check_pivots(pivots: Array, diagonal: Array, first: int, what: str) -> None:
        """:class:`NotPositiveDefiniteError` at the first pivot below :data:`PIVOT_RATIO_MIN` of its diagonal."""
        ratio = pivots / np.maximum(diagonal, 1e-300)
        bad = np.flatnonzero(~(ratio >= PIVOT_RATIO_MIN))
        if bad.size:
            raise NotPositiveDefiniteError(first + int(bad[0]), f"{what}: pivot keeps {ratio[bad[0]]:.1e} of its information")

    @staticmethod
    def _cholesky(factor: Callable[[], NDArray[np.floating[Any]]], first: int, what: str) -> Array:
        """``factor()``, its LinAlgError ("k-th leading minor not positive definite") as a
        :class:`NotPositiveDefiniteError` naming the unknown (``first + k - 1``); a factor that is
        not finite (overflow of a near-singular pivot) likewise."""
        try:
            chol = np.asarray(factor(), dtype=float)
        except np.linalg.LinAlgError as exc:
            digits = str(exc).split("-th", 1)[0].strip()
            k = int(digits) if digits.isdigit() else 1
            raise NotPositiveDefiniteError(first + k - 1, what) from None
        if not np.all(np.isfinite(chol)):
            raise NotPositiveDefiniteError(first, f"{what}: non-finite factor")
        return chol

    @staticmethod
    def assemble(diagonal: Array, lower: Array, border: Array, corner: Array) -> ArrowheadMatrix:
        """``N`` of block-tridiagonal ``A``, dense border and corner: ``diagonal`` (K, b, b) the
        blocks ``A_kk``, ``lower`` (K - 1, b, b) the blocks ``A_(k+1) k``, ``border`` (K, b, G) the
        rows of ``B``, ``corner`` (G, G) ``C`` (half-bandwidth ``2 b - 1``). For a problem that
        sums its normal equations block by block instead of forming ``J^T J``
        (:attr:`Linearization.normal`)."""
        n_k, nb, n_g = border.shape
        band = np.zeros((2 * nb, n_k * nb))
        i, j = np.meshgrid(np.arange(nb), np.arange(nb), indexing="ij")
        low = i >= j
        col = nb * np.arange(n_k)[:, None] + j[low][None, :]
        band[np.broadcast_to((i - j)[low], col.shape), col] = diagonal[:, low]
        if n_k > 1:
            col = nb * np.arange(n_k - 1)[:, None] + j.ravel()[None, :]
            band[np.broadcast_to(nb + (i - j).ravel(), col.shape), col] = lower.reshape(n_k - 1, -1)
        return ArrowheadMatrix(band, border.reshape(n_k * nb, n_g), corner)

    def _a_solve(self, rhs: Array) -> Array:
        import scipy.linalg as sla

        return np.asarray(sla.cho_solve_banded((self.a_band, True), rhs), dtype=float)

    def _s_solve(self, rhs: Array) -> Array:
        import scipy.linalg as sla

        return np.asarray(sla.cho_solve((self.s_chol, True), rhs), dtype=float) if self.s_chol.size else rhs[:0]

    def solve(self, rhs: Array) -> Array:
        """``N^-1 rhs`` for rhs (n,) or (n, k)."""
        r_a, r_g = rhs[: self.n_band], rhs[self.n_band :]
        y = self._a_solve(r_a)
        x_g = self._s_solve(r_g - self.b.T @ y)
        return np.concatenate([y - self.z @ x_g, x_g])

    def inverse_columns(self, cols: NDArray[np.int64]) -> Array:
        """Columns ``cols`` of ``N^-1`` (n, len(cols))."""
        e = np.zeros((self.n_band + self.z.shape[1], cols.size))
        e[cols, np.arange(cols.size)] = 1.0
        return self.solve(e)
