"""One Gauss-Newton / Levenberg-Marquardt core for the attitude estimators (Eqs. 14-15).

A problem is its linearisation and its retraction, over its own state type ``S``:

* ``linearize(x)``: the whitened residual and Jacobian with the convention of the batch (Eq. 14),
  ``r(x (+) dx) ~ r - J dx``, so the Gauss-Newton step solves ``(J^T J) dx = J^T r`` and the
  cost is ``r^T r`` (chi-square units); a problem may hand over its normal equations
  ``N dx = g`` directly (the batch eliminates delta_rho0 in them, :class:`GaussNewton`);
* ``retract(x, dx)``: apply a step (e.g. the multiplicative quaternion step of Eq. 15).

Every estimator takes its steps with the same step / accept / stop logic:

* **Step**: the damped normal equations ``(N + D) dx = g``, ``D`` from a damping rule
  (:class:`Marquardt`, :class:`SoftConstraints`; the rule keeps one state per start).
* **Accept**: a step is kept when the re-linearised cost drops; the rule then relaxes its damping,
  else it stiffens it and the start tries again from the same point (Levenberg-Marquardt).
* **Stop** (:class:`Stopping`): converged when a kept step lowered the cost by at most
  ``decrease_rel (1 + J)``, or (before a step) when it predicts a decrease below
  ``predicted_rel (1 + J)``; not converged when the rule's damping is exhausted without a
  decrease, or after ``max_iterations``.

Two drivers run it: :func:`lock_step_lm` iterates K starts in lock-step (dense n x n normal
equations per start, one vectorised linearisation of every start still iterating per step: the
GPS batch's and the mag/HCI batch's random starts), and :func:`levenberg_marquardt` one start,
dense or scipy.sparse ``N``, with the Gauss-Newton decrement test and a pluggable linear solve
(the flight-long smoother). :func:`solve_normal` is the one linear solve: dense Cholesky-free
``numpy.linalg.solve`` or sparse LU (SuperLU with COLAMD ordering) for a sparse ``N``.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Literal, Protocol, TypeAlias, TypeVar

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # scipy.sparse on first use, in the functions that test for it: ~0.2 s less start-up
    import scipy.sparse as sp

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]
S = TypeVar("S")


GN_DAMPING = 1e-12
"""Relative damping of the Gauss-Newton solve (a numerical floor on the diagonal); below it the
LM step is the Gauss-Newton step."""


@dataclass(frozen=True)
class ArrowheadMatrix:
    """A symmetric ``N = [[A, B], [B^T, C]]`` held by its structure (:class:`Arrowhead`): ``A``
    banded in LAPACK lower band storage, the border ``B`` and the corner ``C`` dense. Built by
    :meth:`Arrowhead.assemble`; the LM core damps it (:meth:`Marquardt.damped_one`) and :meth:`Arrowhead.factor`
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


NormalMatrix: TypeAlias = "Array | sp.csc_matrix | ArrowheadMatrix"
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
class GaussNewton:
    """The Gauss-Newton system of K starts at their points: cost ``J`` (K,), information ``N``
    (K, n, n) and gradient ``g`` (K, n), the step solving ``N dx = g`` (Eq. 14 in normal form)."""

    cost: Array
    n_mat: Array
    grad: Array

    @staticmethod
    def whitened(residual: Array, jacobian: Array) -> GaussNewton:
        """From whitened residuals (K, R) and Jacobians (K, R, n): ``N = J^T J``, ``g = J^T r``."""
        return GaussNewton(
            np.einsum("kr,kr->k", residual, residual),
            np.einsum("kri,krj->kij", jacobian, jacobian),
            np.einsum("kri,kr->ki", jacobian, residual),
        )


class Damping(Protocol):
    """A damping rule: the matrix ``D`` added to ``N`` and how it changes, per start; its state
    is one row per start (K, s)."""

    def start(self, n_diag: Array) -> Array:
        """The state of K starts from the diagonals of their information at the start (K, n)."""
        ...

    def damped(self, n_mat: Array, state: Array) -> Array:
        """``N + D`` for K starts (K, n, n)."""
        ...

    def after(self, state: Array, better: Mask) -> Array:
        """The state after a step that lowered the cost (``better``) or did not."""
        ...

    def exhausted(self, state: Array) -> Mask:
        """Starts whose damping has grown past its bound (no decrease can be found)."""
        ...


def _marquardt_diagonal(diag: Array, mu: Array, floor_rel: float) -> Array:
    """``mu diag(N)``, each diagonal element floored at ``floor_rel`` times the largest (rows K)."""
    top = np.maximum(diag.max(axis=-1, keepdims=True), 1e-300)
    return mu[..., None] * np.maximum(diag, floor_rel * top)


@dataclass(frozen=True)
class Marquardt:
    """Marquardt's relative damping ``D = mu diag(N)`` (Eq. 15's soft constraints scaled per
    unknown by its own information): ``mu`` starts at ``initial``, shrinks by ``down`` after a
    kept step and grows by ``up`` (from at least ``minimum``) after a rejected one; exhausted
    beyond ``maximum``. The effective ``mu`` is at least ``minimum`` and each diagonal element at
    least ``floor_rel`` times the largest (numerical floors; 0: none). State: ``[mu]``."""

    initial: float = 1e-4
    up: float = 10.0
    down: float = 10.0
    maximum: float = 1e10
    minimum: float = 0.0
    floor_rel: float = 0.0

    def start(self, n_diag: Array) -> Array:
        return np.full((n_diag.shape[0], 1), self.initial)

    def damped(self, n_mat: Array, state: Array) -> Array:
        scale = _marquardt_diagonal(np.einsum("kii->ki", n_mat), np.maximum(state[:, 0], self.minimum), self.floor_rel)
        return n_mat + scale[:, :, None] * np.eye(n_mat.shape[-1])

    def damped_one(self, n_mat: NormalMatrix, mu: float) -> NormalMatrix:
        """``N + D`` of one start, ``N`` dense, sparse or arrowhead."""
        scale = _marquardt_diagonal(np.asarray(n_mat.diagonal()), np.array(max(mu, self.minimum)), self.floor_rel)
        if isinstance(n_mat, ArrowheadMatrix):
            return n_mat.plus_diagonal(scale)
        import scipy.sparse as sp

        if sp.issparse(n_mat):
            return (n_mat + sp.diags(scale)).tocsc()
        return np.asarray(n_mat) + np.diag(scale)

    def after(self, state: Array, better: Mask) -> Array:
        return np.where(better[:, None], state / self.down, np.maximum(state, self.minimum) * self.up)

    def exhausted(self, state: Array) -> Mask:
        return np.asarray(state[:, 0] > self.maximum)


@dataclass(frozen=True)
class SoftConstraints:
    """Eq. (15)'s damping: the rows ``gamma W dx = 0`` appended to Eq. (14), ``D = gamma^2 W^2``
    with the fixed ``weight_sq = diag(W^2)`` (the batch: ``dq0s = dtheta0 / 2`` and ``T domega0``,
    so ``[1/4, 1/4, 1/4, T^2, T^2, T^2]``). ``gamma`` is 0 (the Gauss-Newton step) until a step
    fails; it then starts at ``initial_rel`` times the start's unit ``s`` (the mean of
    ``sqrt(N_ii / W_ii^2)`` at the start) and grows by ``sqrt(10)`` per failure, shrinks by 10
    per kept step and drops back to 0 below ``initial_rel s``; exhausted beyond ``max_rel s``.
    State: ``[gamma, s]``."""

    weight_sq: Array
    initial_rel: float
    max_rel: float

    def start(self, n_diag: Array) -> Array:
        scale = np.sqrt(n_diag / self.weight_sq[None]).mean(axis=1)
        return np.stack([np.zeros(scale.size), scale], axis=1)

    def damped(self, n_mat: Array, state: Array) -> Array:
        damp = state[:, 0, None] ** 2 * self.weight_sq[None]
        return n_mat + damp[:, :, None] * np.eye(n_mat.shape[-1])[None]

    def after(self, state: Array, better: Mask) -> Array:
        gamma, unit = state[:, 0], self.initial_rel * state[:, 1]
        gamma = np.where(better, gamma / 10.0, np.where(gamma == 0.0, unit, gamma * math.sqrt(10.0)))
        gamma = np.where(better & (gamma < unit), 0.0, gamma)
        return np.stack([gamma, state[:, 1]], axis=1)

    def exhausted(self, state: Array) -> Mask:
        return np.asarray(state[:, 0] > self.max_rel * state[:, 1])


@dataclass(frozen=True)
class Stopping:
    """When a start stops (module docstring). ``decrease_of``: the cost the decrease is compared
    with, before or after the step; ``predicted_rel``: None for no test before a step."""

    max_iterations: int
    decrease_rel: float
    decrease_of: Literal["before", "after"] = "after"
    predicted_rel: float | None = None


def judge(damping: Damping, state: Array, cost: Array, cost_new: Array, stop: Stopping) -> tuple[Mask, Array, Mask, Mask]:
    """The accept / stop logic of one step of K starts: ``(better, state, converged, stuck)``:
    kept steps, the rule's new state, starts converged by a small decrease, starts whose
    damping is exhausted without a decrease."""
    better = cost_new < cost
    state = damping.after(state, better)
    ref = cost if stop.decrease_of == "before" else cost_new
    converged = better & (cost - cost_new <= stop.decrease_rel * (1.0 + ref))
    return better, state, converged, ~better & damping.exhausted(state)


def take(tree: Any, idx: NDArray[np.int64]) -> Any:
    """Rows ``idx`` of every array in a tuple / dataclass of arrays with a leading start axis."""
    if isinstance(tree, np.ndarray):
        return tree[idx]
    if isinstance(tree, tuple):
        return tuple(take(t, idx) for t in tree)
    return dataclasses.replace(tree, **{f.name: take(getattr(tree, f.name), idx) for f in dataclasses.fields(tree)})


def put(tree: Any, idx: NDArray[np.int64], new: Any) -> Any:
    """A copy of ``tree`` with its rows ``idx`` replaced by ``new`` (same structure)."""
    if isinstance(tree, np.ndarray):
        out = tree.copy()
        out[idx] = new
        return out
    if isinstance(tree, tuple):
        return tuple(put(t, idx, n) for t, n in zip(tree, new, strict=True))
    return dataclasses.replace(
        tree, **{f.name: put(getattr(tree, f.name), idx, getattr(new, f.name)) for f in dataclasses.fields(tree)}
    )


@dataclass(frozen=True)
class LockStepResult(Generic[S]):
    """K starts after :func:`lock_step_lm`: their points and Gauss-Newton systems there, the
    steps tried per start and the starts rejected at once."""

    x: S
    system: GaussNewton
    iterations: NDArray[np.int64]
    rejected: Mask


def lock_step_lm(
    linearize: Callable[[S], GaussNewton],
    retract: Callable[[S, Array], S],
    x0: S,
    damping: Damping,
    stop: Stopping,
    reject_first: Callable[[Array], Mask] | None = None,
) -> LockStepResult[S]:
    """Levenberg-Marquardt for K starts in lock-step (module docstring).

    ``x0`` is an array, or a tuple or dataclass of arrays, with a leading start axis K
    (:func:`take`); ``linearize`` gets the starts still iterating, stacked.
    ``reject_first(dx)`` marks starts whose first step (damping at its start: the Gauss-Newton
    step of :class:`SoftConstraints`) disqualifies them; they are dropped without a step (the
    batch's step-norm test, Section IV step 2).
    """
    system = linearize(x0)
    x = x0
    k = system.cost.size
    state = damping.start(np.einsum("kii->ki", system.n_mat))
    iterations = np.zeros(k, dtype=np.int64)
    active = np.ones(k, dtype=bool)
    rejected = np.zeros(k, dtype=bool)
    for trial in range(stop.max_iterations):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        n_mat, grad, cost = system.n_mat[idx], system.grad[idx], system.cost[idx]
        dx = np.asarray(np.linalg.solve(damping.damped(n_mat, state[idx]), grad[:, :, None])[:, :, 0], dtype=np.float64)
        if trial == 0 and reject_first is not None:
            rejected = reject_first(dx)
            keep = ~rejected
            active &= keep
            idx, dx, n_mat, grad, cost = idx[keep], dx[keep], n_mat[keep], grad[keep], cost[keep]
            if idx.size == 0:
                break
        at_min = np.zeros(idx.size, dtype=bool)
        if stop.predicted_rel is not None:
            pred = 2.0 * np.einsum("ki,ki->k", grad, dx) - np.einsum("ki,kij,kj->k", dx, n_mat, dx)
            at_min = pred <= stop.predicted_rel * (1.0 + cost)
        iterations[idx] += 1
        tried = np.flatnonzero(~at_min)
        cost_new = np.full(idx.size, np.inf)
        if tried.size:
            x_try = retract(take(x, idx[tried]), dx[tried])
            sys_try = linearize(x_try)
            cost_new[tried] = sys_try.cost
        better, state_i, converged, stuck = judge(damping, state[idx], cost, cost_new, stop)
        state[idx] = state_i
        if better.any():
            keep_try = np.flatnonzero(better[tried])
            x = put(x, idx[better], take(x_try, keep_try))
            system = put(system, idx[better], take(sys_try, keep_try))
        active[idx[at_min | converged | stuck]] = False
    return LockStepResult(x, system, iterations, rejected)


@dataclass(frozen=True)
class LMSettings:
    """Settings of :func:`levenberg_marquardt`: :class:`Marquardt` damping (with the
    :data:`GN_DAMPING` floors) and its stopping tolerances."""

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

    @property
    def damping(self) -> Marquardt:
        return Marquardt(self.damping_initial, self.damping_up, self.damping_down, self.damping_max, GN_DAMPING, 1e-12)

    @property
    def stopping(self) -> Stopping:
        return Stopping(self.max_iterations, self.cost_tolerance, "after")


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
    import scipy.sparse as sp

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
    import scipy.sparse as sp

    if sp.issparse(n_mat):
        import scipy.sparse.linalg as spla

        return np.asarray(spla.splu(sp.csc_matrix(n_mat)).solve(np.asarray(rhs, dtype=float)), dtype=float)
    return np.asarray(np.linalg.solve(n_mat, rhs), dtype=float)


def levenberg_marquardt(
    linearize: Callable[[S], Linearization],
    retract: Callable[[S, Array], S],
    x0: S,
    settings: LMSettings | None = None,
    linear_solve: Callable[[NormalMatrix, Array], Array] | None = None,
) -> LMResult[S]:
    """Minimise ``r(x)^T r(x)`` from one start ``x0`` (module docstring), any state type, ``N``
    dense, sparse or arrowhead; ``linear_solve(N, g)`` replaces :func:`solve_normal` (e.g. an
    :class:`Arrowhead` factorisation for a smoother).

    Before each step from a new point it stops (converged) when the Gauss-Newton decrement
    ``g^T N^-1 g`` (what a full step could still gain) is below ``cost_tolerance (1 + J)`` plus
    the absolute ``decrement_tolerance``; while ``mu`` is at the floor the damped step is that
    Gauss-Newton step (one factorisation per point). Steps count when kept.
    """
    st = settings or LMSettings()
    rule, stop = st.damping, st.stopping
    solve = linear_solve or solve_normal
    x, lin = x0, linearize(x0)
    cost = lin.cost
    state = rule.start(np.zeros((1, 0)))
    n_mat, grad = normal_equations(lin)
    for it in range(1, st.max_iterations + 1):
        dx_gn = solve(rule.damped_one(n_mat, GN_DAMPING), grad)
        if float(grad @ dx_gn) <= st.cost_tolerance * (1.0 + cost) + st.decrement_tolerance:
            return LMResult(x, lin, cost, it - 1, True, "Gauss-Newton decrement below tolerance")
        while True:
            mu = float(state[0, 0])
            dx = dx_gn if mu <= GN_DAMPING else solve(rule.damped_one(n_mat, mu), grad)
            x_new = retract(x, dx)
            lin_new = linearize(x_new)
            better, state, converged, stuck = judge(rule, state, np.full(1, cost), np.full(1, lin_new.cost), stop)
            if better[0]:
                break
            if stuck[0]:
                return LMResult(x, lin, cost, it - 1, False, "no decrease at the largest damping")
        x, lin, cost = x_new, lin_new, lin_new.cost
        if converged[0]:
            return LMResult(x, lin, cost, it, True, "cost decrease below tolerance")
        n_mat, grad = normal_equations(lin)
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
        import scipy.sparse as sp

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
