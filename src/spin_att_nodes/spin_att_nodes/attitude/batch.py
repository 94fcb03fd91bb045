"""The attitude batch estimator of Section IV: LM with multiplicative steps, integers, restarts.

For one batch of single-differenced phases (Eq. 9) it estimates the attitude q0 and body rate
omega0 at the epoch t0, the common bias delta_rho0 and one integer per arc (relative to a
reference arc, whose integer delta_rho0 absorbs).

* **Cost** J(q0, omega0): for fixed (q0, omega0) the residual is linear in (delta_rho0, dn),
  so the bias is eliminated and the integers solved exactly (:func:`.models.fix_arc_integers`,
  the ILS optimum, identical to LAMBDA's); J is the weighted SSE that remains.
* **Step** (Eq. 15): Gauss-Newton in the 3-vector multiplicative perturbation of q0 (body
  frame, ``q0 <- q0 (x) exp(dtheta0/2)``, so ``dq0s = dtheta0/2``) and domega0, with the
  integers held at the current optimum and delta_rho0 eliminated, plus the soft-constraint
  rows ``gamma dq0s = 0`` and ``gamma T domega0 = 0`` (T = nominal spin period). A step is kept
  when the re-solved cost J_new < J; otherwise gamma grows (Levenberg-Marquardt): the one LM
  core of the attitude estimators (:func:`.solver.lock_step_lm`, with this damping as
  :class:`.solver.SoftConstraints`); the batch keeps only its linearisation and retraction.
* **Starts**: q0 uniform on SO(3), omega0 the nominal spin. Each round draws
  ``screen_starts`` of them; the best quarter by cost J take a few Gauss-Newton steps in q0
  alone and are ordered by the refined J (cheap: one shared propagation, :func:`_screen`);
  they enter LM in that order, in chunks whose members iterate in lock-step (one vectorised
  propagation per iteration). A start whose gamma = 0 step has
  ``|(dq0s, domega0)| > start_reject_norm`` is dropped at once (the paper's test).
* **Stopping**: after each chunk, stop when the best minimum is chi-square consistent
  (J <= chi2 quantile with M - 7 degrees of freedom), or when at least two starts reached
  the best minimum, every other minimum found costs ``distinct_cost_ratio`` times more and
  the best cost is within ``repeated_max_cost_ratio`` of the chi-square bound (sigmas
  somewhat optimistic). Otherwise go on until ``max_restarts`` starts were tried; then the
  best minimum is reported as not converged.
* **Quality**: at the solution the float integers come from the QR of Eq. (14) and LAMBDA
  gives the ratio and the bootstrapped success rate; the 6x6 covariance of
  (dtheta0_body, domega0_body) is the inverse Gauss-Newton information with the integers
  fixed and delta_rho0 eliminated, times the a-posteriori variance factor ``J / dof`` when
  that exceeds 1 (sigmas that the residuals show to be optimistic).

* **Extra models** (the joint solution, issue 7): further pluggable measurement models (e.g.
  magnetometer and HCI, :mod:`.mag_hci`) append their whitened rows to the residual and the
  Jacobian; they enter the cost, the steps, the chi-square degrees of freedom and the
  covariance, but not the delta_rho0 elimination or the integers.

Every sample passed in must be statistically independent of the others (the caller reduces
each arc to one measurement, :data:`spin_att_nodes.pipeline.attitude.ARC_REDUCTIONS`),
otherwise the covariance is optimistic. The epoch t0 may lie anywhere in the window (sample
times of either sign; the dynamics propagate both ways, :func:`.dynamics.propagate_two_sided`).
"""
from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes import aot
from spin_att_nodes.attitude import dynamics, lambda_, models, solver
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude.consider import consider_covariance, inertia_perturbations
from spin_att_nodes.gnss.antex import SingleDiffPhaseCentre

if TYPE_CHECKING:  # mag_hci imports this module
    from spin_att_nodes.attitude.mag_hci import ConsiderSigmas, MeasurementModel

kernels = aot.kernels("spin_att_nodes.attitude.kernels")
"""The compiled loops of :mod:`.attitude.kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

Array = NDArray[np.float64]

N_STATE = 6
N_REAL = N_STATE + 1  # attitude, rate, delta_rho0


def chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square quantile ``chi2.ppf(probability, dof)``, as scipy.stats computes it
    (``2 P^-1(dof / 2, probability)``), without importing scipy.stats (2.5 s of start-up)."""
    from scipy.special import gammaincinv  # on first use: start-up does not pay for it

    return float(2.0 * gammaincinv(0.5 * dof, probability))


class BatchError(ValueError):
    """The batch data or settings are inconsistent."""


@dataclass(frozen=True)
class BatchData:
    """The measurements of one batch; every sample independent (M rows)."""

    t_rel_s: Array
    """(M,) sample times relative to the batch epoch t0, s (either side: t0 may lie inside the window)."""
    z_m: Array
    """(M,) lambda * (phi_A - phi_B), m."""
    sigma_m: Array
    """(M,) 1-sigma of z, m."""
    los_eci: Array
    """(M, 3) unit line of sight rocket -> satellite, eci."""
    baseline_body_m: Array
    """(M, 3) baseline b_AB, body, m."""
    arc_index: NDArray[np.int64]
    """(M,) arc of each sample, 0..P-1 (every arc has its own integer)."""
    wavelength_m: float
    prn: NDArray[np.int64] | None = None
    """(M,) satellite of each sample (for the phase-pattern consider terms); None: unknown."""

    def __post_init__(self) -> None:
        m = self.z_m.shape[0]
        shapes = (self.t_rel_s.shape, self.sigma_m.shape, self.arc_index.shape, self.los_eci.shape, self.baseline_body_m.shape)
        if shapes != ((m,), (m,), (m,), (m, 3), (m, 3)):
            raise BatchError(f"batch data: inconsistent shapes {shapes} for {m} samples")
        if m and (self.arc_index.min() < 0 or np.unique(self.arc_index).size != self.arc_index.max() + 1):
            raise BatchError("batch data: arc_index must number the arcs 0..P-1 without gaps")
        if not (np.all(np.isfinite(self.z_m)) and np.all(self.sigma_m > 0.0) and np.all(np.isfinite(self.los_eci))):
            raise BatchError("batch data: non-finite measurement, line of sight or non-positive sigma")
        if not np.all(np.isfinite(self.t_rel_s)):
            raise BatchError("batch data: non-finite t_rel_s")

    @property
    def n_arcs(self) -> int:
        return int(self.arc_index.max()) + 1 if self.arc_index.size else 0


@dataclass(frozen=True)
class EstimatorSettings:
    """Known mass properties, nominal spin, and the search/termination tuning."""

    inertia_kg_m2: Array
    spin_period_s: float
    spin_axis_body: Array = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    max_step_s: float = dynamics.DEFAULT_MAX_STEP_S
    screen_starts: int = 2048
    screen_refine_steps: int = 3
    chunk: int = 8
    max_restarts: int = 64
    max_iterations: int = 40
    start_reject_norm: float = 1.0
    chi2_probability: float = 0.999
    same_minimum_rad: float = 1e-3
    distinct_cost_ratio: float = 4.0
    repeated_max_cost_ratio: float = 10.0
    gamma_initial_rel: float = 1e-3
    gamma_max_rel: float = 1e8
    phase_bias_sigma_m: float = 0.0
    """Consider term: each satellite's single differences off by a constant of this 1-sigma over
    the batch (the part of the antenna-pattern / vehicle-multipath error that the spin does not
    average out), m."""
    inertia_sigma_fraction: float = 0.0
    """Consider term: each principal moment known to this fraction (:mod:`.consider`)."""
    principal_axis_sigma_rad: float = 0.0
    """Consider term: the principal axes known to this angle per axis (:mod:`.consider`), rad."""
    baseline_sigma_m: float = 0.0
    """Consider term: each body component of the baseline known to this 1-sigma (antenna survey and
    horizontal phase-centre offsets), m."""
    extra_consider: ConsiderSigmas | None = None
    """Consider terms of the extra (magnetometer / HCI) models (:func:`.mag_hci.model_variants`)."""
    phase_centre: SingleDiffPhaseCentre | None = None
    """The antennas' phase-centre calibrations, a term of the measurement model
    (:func:`.models.predict_single_diff`); None: uncalibrated (the pattern is left to
    ``phase_bias_sigma_m``). The start screening ranks by the geometric term alone."""

    @property
    def nominal_omega_rad_s(self) -> Array:
        axis = np.asarray(self.spin_axis_body, dtype=float)
        return (2.0 * math.pi / self.spin_period_s) * axis / np.linalg.norm(axis)


@dataclass(frozen=True)
class BatchSolution:
    """The accepted solution and its quality (mirrors spin_att_msgs/AttitudeBatch)."""

    q0: Array
    omega0_rad_s: Array
    covariance: Array
    """(6, 6) of (dtheta0_body rad, domega0_body rad/s)."""
    delta_rho0_m: float
    integers: NDArray[np.int64]
    """(P,) integers relative to ``reference_arc`` (0 there)."""
    reference_arc: int
    cost: float
    chi2_threshold: float
    iterations: int
    restarts: int
    ratio: float
    success_rate: float
    converged: bool
    status_reason: str


SCREEN_REFINE_FRACTION = 0.25
"""Share of a round's draws, lowest J first, refined and ranked (the truth's basin ranked
within the best quarter on every default-bag batch even where its raw rank was poor)."""

SCREEN_MAX_STEP_RAD = 0.3
"""Largest Gauss-Newton step of a draw's refinement in :func:`_screen`, rad."""

NODE_GAP_S = 0.01
"""Phase samples closer than this in time (one burst) share a propagation node."""


def _burst_nodes(t_s: Array) -> tuple[Array, NDArray[np.int64], Array]:
    """Group sorted-or-not times into bursts: (node times, node of each time, offset from it)."""
    order = np.argsort(t_s, kind="stable")
    ts = t_s[order]
    group_sorted = np.concatenate([[0], np.cumsum(np.diff(ts) > NODE_GAP_S)]) if ts.size else np.zeros(0, dtype=np.int64)
    group = np.empty_like(group_sorted)
    group[order] = group_sorted
    n_groups = int(group.max()) + 1 if group.size else 0
    node_t = np.bincount(group, weights=t_s, minlength=n_groups) / np.maximum(np.bincount(group, minlength=n_groups), 1)
    return node_t, group.astype(np.int64), t_s - node_t[group]


class _Problem:
    """Pre-processed batch: unique times, weights, reference arc."""

    def __init__(self, data: BatchData, settings: EstimatorSettings, extra: Sequence[MeasurementModel] = ()) -> None:
        self.data = data
        self.settings = settings
        self.extra = tuple(extra)
        # The phase samples propagate to one node per burst and are advanced from it by their
        # small offset (dynamics.advance): one RK4 grid point per burst instead of per arc.
        node_t, node_of, self.time_shift_s = _burst_nodes(data.t_rel_s)
        times = [node_t] + [np.asarray(x.t_rel_s, dtype=float) for x in self.extra]
        self.t_unique, inverse = np.unique(np.concatenate(times), return_inverse=True)
        bounds = np.cumsum([0] + [t.size for t in times])
        self.time_index = inverse[: bounds[1]][node_of]
        self.extra_index = [inverse[bounds[i] : bounds[i + 1]] for i in range(1, len(times))]
        self.weight = 1.0 / data.sigma_m**2
        # Rows after the M phase rows are the extra models' whitened rows: unit weight, no delta_rho0.
        self.row_weight = np.concatenate([self.weight, np.ones(sum(x.n_rows for x in self.extra))])
        self.n_arcs = data.n_arcs
        arc_w = np.bincount(data.arc_index, weights=self.weight, minlength=self.n_arcs)
        self.reference_arc = int(np.argmax(arc_w))
        t = settings.spin_period_s
        self.damping = np.array([0.25, 0.25, 0.25, t * t, t * t, t * t])

    def variant(self, data: BatchData | None = None, settings: EstimatorSettings | None = None) -> _Problem:
        """This problem with ``data`` of the same times, sigmas and arcs (other baselines) or
        ``settings`` of the same spin period (another inertia): its nodes, weights and
        reference arc are kept, not recomputed (the consider terms' variants)."""
        out = copy.copy(self)
        out.data, out.settings = data or self.data, settings or self.settings
        return out

    def propagate(self, omega0: Array) -> dynamics.Propagation:
        return dynamics.propagate_two_sided(omega0, self.t_unique, self.settings.inertia_kg_m2, self.settings.max_step_s)

    def evaluate(self, q0: Array, prop: dynamics.Propagation) -> tuple[models.ArcIntegerFix, Array]:
        d = self.data
        h, h_jac = models.predict_single_diff(q0, prop, self.time_index, self.time_shift_s, d.los_eci, d.baseline_body_m,
                                              self.settings.phase_centre)
        fix = models.fix_arc_integers(d.z_m[None] - h, self.weight, d.arc_index, self.n_arcs, self.reference_arc, d.wavelength_m)
        if not self.extra:
            return fix, h_jac
        # Extra models: their whitened rows are appended to the residual and the Jacobian.
        rows = [x.whitened(q0, prop, idx) for x, idx in zip(self.extra, self.extra_index, strict=True)]
        r_x = np.concatenate([np.broadcast_to(r, (q0.shape[0], *r.shape[1:])) for r, _ in rows], axis=1)
        j_x = np.concatenate([np.broadcast_to(j, (q0.shape[0], *j.shape[1:])) for _, j in rows], axis=1)
        fix = models.ArcIntegerFix(
            fix.delta_rho0_m, fix.integers, np.concatenate([fix.residual_m, r_x], 1), fix.cost + np.einsum("kr,kr->k", r_x, r_x)
        )
        return fix, np.concatenate([h_jac, j_x], axis=1)

    def normal_equations(self, h_jac: Array, residual: Array) -> tuple[Array, Array]:
        """Gauss-Newton information and gradient with delta_rho0 eliminated (integers fixed)."""
        w, m = self.weight, self.weight.size
        hw = h_jac * self.row_weight[None, :, None]
        n_mat = np.einsum("kmi,kmj->kij", hw, h_jac)
        s = hw[:, :m].sum(axis=1)
        n_mat -= np.einsum("ki,kj->kij", s, s) / w.sum()
        grad = np.einsum("kmi,km->ki", hw, residual) - s * ((residual[:, :m] @ w) / w.sum())[:, None]
        return n_mat, grad

    def linearize(self, x: tuple[Array, Array]) -> solver.GaussNewton:
        """Eq. (14) at K points (q0, omega0) in normal form: the integers at their optimum,
        delta_rho0 eliminated (:meth:`normal_equations`)."""
        fix, h_jac = self.evaluate(x[0], self.propagate(x[1]))
        n_mat, grad = self.normal_equations(h_jac, fix.residual_m)
        return solver.GaussNewton(fix.cost, n_mat, grad)


def retract(x: tuple[Array, Array], dx: Array) -> tuple[Array, Array]:
    """The multiplicative step of Eq. (15) for K states (q0, omega0): ``q0 <- q0 (x) exp(dtheta0/2)``
    (``dq0s = dtheta0 / 2``), ``omega0 <- omega0 + domega0``."""
    q0, omega0 = x
    return quat.normalize(quat.multiply(q0, quat.from_rotation_vector(dx[:, :3]))), omega0 + dx[:, 3:]


LM_STOPPING_DECREASE_REL = 1e-10
"""A kept step that lowers J by at most this times (1 + J) ends a start (converged)."""
LM_PREDICTED_DECREASE_REL = 1e-9
"""A step whose predicted decrease is at most this times (1 + J) is not taken (at the minimum)."""


def _run_lm(prob: _Problem, q0: Array, omega0: Array) -> solver.LockStepResult[tuple[Array, Array]]:
    """Levenberg-Marquardt in lock-step for K starts (Section IV, steps 2-4) on the one core
    (:func:`.solver.lock_step_lm`) with Eq. (15)'s damping (:class:`.solver.SoftConstraints`).

    Starts whose gamma = 0 step has ``|(dq0s, domega0)| > start_reject_norm`` are rejected
    (the result's mask) without iterating.
    """
    st = prob.settings

    def reject(dx: Array) -> NDArray[np.bool_]:
        norm = np.sqrt(np.sum((0.5 * dx[:, :3]) ** 2, axis=1) + np.sum(dx[:, 3:] ** 2, axis=1))
        return np.asarray(norm > st.start_reject_norm)

    rule = solver.SoftConstraints(prob.damping, st.gamma_initial_rel, st.gamma_max_rel)
    stop = solver.Stopping(st.max_iterations, LM_STOPPING_DECREASE_REL, "before", LM_PREDICTED_DECREASE_REL)
    return solver.lock_step_lm(prob.linearize, retract, (q0, omega0), rule, stop, reject)


def _screen(prob: _Problem, rng: np.random.Generator) -> tuple[Array, Array]:
    """Draw ``screen_starts`` uniform q0 at the nominal spin, lowest cost J first.

    All draws share the one propagation of the nominal spin: ``h = los^T R(q0) b_t0`` with the
    baseline in body(t0) coordinates, ``dh/ddtheta0 = (b_t0 x A(q0) los)^T``. Before ranking,
    the best :data:`SCREEN_REFINE_FRACTION` of the draws by J (the others are dropped) take
    ``screen_refine_steps`` cheap Gauss-Newton steps in q0 alone (omega0 held at
    the nominal spin, integers re-solved, a step kept only if J drops, |step| <=
    :data:`SCREEN_MAX_STEP_RAD`), so a draw in the basin of the truth ranks by its basin rather
    than by its first guess. The paper's step-norm test is applied when a start enters LM.
    Compiled, one draw at a time (:func:`.kernels.screen_costs`, :func:`.kernels.screen_refine`):
    the same steps as numpy's vectorised code of before, to rounding (sums in another order).
    """
    st = prob.settings
    q0 = quat.random_uniform(rng, st.screen_starts)
    w_nom = st.nominal_omega_rad_s
    prop = prob.propagate(w_nom[None])
    d = prob.data
    p_m = dynamics.advance(prop, prob.time_index, prob.time_shift_s)[0][0]
    b_t0 = quat.rotate_body_to_eci(p_m, d.baseline_body_m)  # b in body(t0)
    los, b_t0, z = (np.ascontiguousarray(x, dtype=np.float64) for x in (d.los_eci, b_t0, d.z_m))
    args = (los, b_t0, z, prob.weight, np.ascontiguousarray(d.arc_index, dtype=np.int64), prob.n_arcs, prob.reference_arc,
            d.wavelength_m)
    cost = np.empty(q0.shape[0])
    kernels.screen_costs(q0, *args, cost)
    keep = np.argsort(cost, kind="stable")[: max(1, int(SCREEN_REFINE_FRACTION * q0.shape[0]))]
    q0 = np.ascontiguousarray(q0[keep])
    cost = np.empty(q0.shape[0])
    kernels.screen_refine(q0, *args, st.screen_refine_steps, SCREEN_MAX_STEP_RAD, cost)  # q0 in place
    order = np.argsort(cost, kind="stable")
    return q0[order], np.tile(w_nom, (order.size, 1))


def _same(q_a: Array, q_b: Array, tol_rad: float) -> bool:
    return float(np.linalg.norm(quat.attitude_error_body_rad(q_a, q_b))) < tol_rad


def solve_batch(
    data: BatchData,
    settings: EstimatorSettings,
    rng: np.random.Generator,
    extra_starts: tuple[tuple[Array, Array], ...] = (),
    extra_models: Sequence[MeasurementModel] = (),
) -> BatchSolution:
    """Estimate (q0, omega0, delta_rho0, integers) for one batch (Section IV).

    Args:
        data: independent samples of the batch (at least 8 arcs).
        settings: mass properties, nominal spin and search tuning.
        rng: the source of the random starts (seeded by the caller: deterministic).
        extra_starts: optional (q0, omega0) starts tried before the random ones (for instance
            the previous batch propagated to this epoch); random restarts follow as usual.
        extra_models: further measurement models (:class:`.mag_hci.MeasurementModel`, e.g. the
            magnetometer and HCI rows) whose whitened rows join the cost, the LM steps and the
            covariance (the joint solution); the random starts are still ranked by the phases.

    Raises:
        BatchError: fewer samples than 8 real unknowns plus one.
    """
    m = data.z_m.size
    if m < N_REAL + 1:
        raise BatchError(f"batch data: {m} samples cannot determine {N_REAL} real unknowns")
    prob = _Problem(data, settings, extra_models)
    dof = m - N_REAL + sum(x.n_rows - x.n_nuisance for x in prob.extra)
    threshold = chi2_quantile(settings.chi2_probability, dof)
    minima: list[tuple[float, Array, Array, int]] = []  # cost, q0, omega0, iterations
    restarts = 0
    stop_reason = ""

    def run(q0: Array, w0: Array) -> None:
        nonlocal restarts
        res = _run_lm(prob, q0, w0)
        restarts += int(np.count_nonzero(~res.rejected))
        for i in np.flatnonzero(~res.rejected):
            minima.append((float(res.system.cost[i]), res.x[0][i], res.x[1][i], int(res.iterations[i])))
        minima.sort(key=lambda x: x[0])

    def done() -> str:
        if not minima:
            return ""
        best = minima[0]
        if best[0] <= threshold:
            return "chi2"
        same = [_same(x[1], best[1], settings.same_minimum_rad) for x in minima[1:]]
        distinct_ok = all(x[0] >= settings.distinct_cost_ratio * best[0] for x, s in zip(minima[1:], same, strict=True) if not s)
        if any(same) and distinct_ok and best[0] <= settings.repeated_max_cost_ratio * threshold:
            return "repeated"
        return ""

    if extra_starts:
        run(np.array([s[0] for s in extra_starts], dtype=float), np.array([s[1] for s in extra_starts], dtype=float))
        stop_reason = done()
    tried = 0
    while not stop_reason and tried < settings.max_restarts:
        q_s, w_s = _screen(prob, rng)
        for lo in range(0, q_s.shape[0], settings.chunk):
            hi = min(lo + settings.chunk, q_s.shape[0], lo + settings.max_restarts - tried)
            if hi <= lo:
                break
            run(q_s[lo:hi], w_s[lo:hi])
            tried += hi - lo
            stop_reason = done()
            if stop_reason:
                break
    return _finish(prob, minima, restarts, threshold, dof, stop_reason)


WARM_UP_ARCS = 12
"""Arcs of :func:`warm_up`'s synthetic batch (the default ``min_arcs``)."""


def warm_up(settings: EstimatorSettings) -> None:
    """Load what :func:`solve_batch` compiles or imports on first use, without solving anything
    that matters: numba, the compiled kernels it runs (loaded from numba's disk cache, compiled
    there on a first run), scipy.special (:func:`chi2_quantile`).

    It solves a small synthetic batch (:data:`WARM_UP_ARCS` arcs of noise, a fixed seed, a few
    starts and iterations) with ``settings``' models, and a two-ambiguity LAMBDA problem, and
    discards both: the kernels see the argument types of a real batch, so a real batch after it
    finds them loaded (``tests/attitude/test_warm_up.py``). A caller that waits for its data
    anyway runs it ahead of the first batch (:class:`spin_att_nodes.pipeline.attitude.AttitudeStage`,
    in a thread); the results of later batches do not depend on whether it ran.
    """
    rng = np.random.default_rng(0)
    n = WARM_UP_ARCS
    los = rng.normal(size=(n, 3))
    data = BatchData(
        t_rel_s=np.linspace(-2.5, 2.5, n), z_m=rng.normal(0.0, 0.05, n), sigma_m=np.full(n, 0.003),
        los_eci=los / np.linalg.norm(los, axis=1, keepdims=True), baseline_body_m=np.tile([0.5, 0.0, 0.0], (n, 1)),
        arc_index=np.arange(n, dtype=np.int64), wavelength_m=0.19, prn=np.arange(n, dtype=np.int64) % 4 + 1,
    )
    solve_batch(data, replace(settings, screen_starts=16, chunk=2, max_restarts=2, max_iterations=3), rng)
    lambda_.solve(np.array([0.3, -1.2]), np.array([[0.5, 0.1], [0.1, 0.2]]))


def _consider_shifts(prob: _Problem, prop: dynamics.Propagation, q0: Array, w0: Array, fix: models.ArcIntegerFix,
                     h_jac: Array, n_mat: Array) -> list[Array]:
    """Estimate shifts ``dx_p`` of the consider terms (:mod:`.consider`): the inertia tensor's
    elements, the baseline's components and a constant phase error per satellite, at the
    solution ``q0``, ``w0`` propagated as ``prop`` (which a variant with the same inertia and
    times reuses)."""
    d, st = prob.data, prob.settings
    m = d.z_m.size

    def fixed(prob_k: _Problem) -> models.ArcIntegerFix:
        same = prob_k.settings is st and np.array_equal(prob_k.t_unique, prob.t_unique)
        return prob_k.evaluate(q0[None], prop if same else prob_k.propagate(w0[None]))[0]

    def raw(f: models.ArcIntegerFix) -> Array:  # z - h on the phase rows, the extra models' rows after them
        r = f.residual_m[0].copy()
        r[:m] += f.delta_rho0_m[0] + d.wavelength_m * f.integers[0][d.arc_index]
        return r

    base = raw(fix)
    shifts: list[Array] = []
    for j_k in inertia_perturbations(st.inertia_kg_m2, st.inertia_sigma_fraction, st.principal_axis_sigma_rad):
        shifts.append(raw(fixed(prob.variant(settings=replace(st, inertia_kg_m2=j_k)))) - base)
    for k in range(3) if st.baseline_sigma_m > 0.0 else ():
        data_k = replace(d, baseline_body_m=d.baseline_body_m + st.baseline_sigma_m * np.eye(3)[k])
        shifts.append(raw(fixed(prob.variant(data=data_k))) - base)
    if st.extra_consider is not None and prob.extra:
        from spin_att_nodes.attitude.mag_hci import model_variants

        for models_k in model_variants(list(prob.extra), st.extra_consider, q0[None], prop, prob.extra_index):
            prob_k = _Problem(d, st, models_k)
            shifts.append(raw(fixed(prob_k)) - base)
    if st.phase_bias_sigma_m > 0.0 and d.prn is not None:
        for prn in np.unique(d.prn):
            dr = np.zeros(base.size)
            dr[:m][d.prn == prn] = st.phase_bias_sigma_m
            shifts.append(dr)
    if not shifts:
        return []
    _, grads = prob.normal_equations(np.broadcast_to(h_jac, (len(shifts), *h_jac.shape[1:])), np.array(shifts))
    return list(np.linalg.solve(n_mat, grads.T).T)


def _finish(
    prob: _Problem, minima: list[tuple[float, Array, Array, int]], restarts: int, threshold: float, dof: int, stop: str
) -> BatchSolution:
    """Covariance, LAMBDA ratio and success rate at the best minimum."""
    d = prob.data
    if not minima:
        nan6 = np.full((N_STATE, N_STATE), np.nan)
        return BatchSolution(
            q0=np.full(4, np.nan), omega0_rad_s=np.full(3, np.nan), covariance=nan6, delta_rho0_m=math.nan,
            integers=np.zeros(prob.n_arcs, dtype=np.int64), reference_arc=prob.reference_arc, cost=math.nan,
            chi2_threshold=threshold, iterations=0, restarts=0, ratio=math.nan, success_rate=math.nan,
            converged=False, status_reason="every start was rejected by the step-norm test",
        )
    cost, q0, w0, iters = minima[0]
    prop = prob.propagate(w0[None])
    fix, h_jac = prob.evaluate(q0[None], prop)
    n_mat, _ = prob.normal_equations(h_jac, fix.residual_m)
    # A-posteriori variance factor: when the fit says the sigmas were optimistic (J / dof > 1),
    # the covariance grows by that factor; it never shrinks below the sigmas' own.
    covariance = np.linalg.inv(n_mat[0]) * max(1.0, float(fix.cost[0]) / dof)
    covariance = consider_covariance(covariance, _consider_shifts(prob, prop, q0, w0, fix, h_jac, n_mat[0]))
    # Eq. (14) float integers given (q0, omega0), then LAMBDA for the validation figures.
    n_hat, q_n, _ = models.float_ambiguities(
        fix.residual_m[0, : d.z_m.size] + d.wavelength_m * fix.integers[0][d.arc_index] + fix.delta_rho0_m[0],
        d.sigma_m,
        d.arc_index,
        prob.n_arcs,
        prob.reference_arc,
        d.wavelength_m,
    )
    others = np.array([p for p in range(prob.n_arcs) if p != prob.reference_arc], dtype=np.int64)
    integers = fix.integers[0].copy()
    try:
        lam = lambda_.solve(n_hat, q_n)
    except lambda_.LambdaError as exc:  # far from any integer vector: a poor fit, no validation
        ratio, success_rate, lambda_note = math.nan, math.nan, f"; {exc}"
    else:
        integers[others] = lam.best
        ratio, success_rate, lambda_note = lam.ratio, lam.success_rate, ""
    reasons = {
        "chi2": "",
        "repeated": "",
        "": f"no chi-square consistent or repeated minimum in {restarts} restarts (best cost {cost:.1f} > {threshold:.1f})",
    }
    return BatchSolution(
        q0=quat.normalize(q0),
        omega0_rad_s=w0,
        covariance=covariance,
        delta_rho0_m=float(fix.delta_rho0_m[0]),
        integers=integers,
        reference_arc=prob.reference_arc,
        cost=float(fix.cost[0]),
        chi2_threshold=threshold,
        iterations=iters,
        restarts=restarts,
        ratio=ratio,
        success_rate=success_rate,
        converged=bool(stop) and not lambda_note,
        status_reason=(reasons[stop] + lambda_note).lstrip("; "),
    )
