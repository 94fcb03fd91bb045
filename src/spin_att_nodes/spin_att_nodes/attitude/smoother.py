"""The flight-long attitude smoother (issue 13): one continuous solution over the whole flight.

Where the paper (Section IV) solves independent 6 s batches, this solves one least-squares
problem over every single difference of the flight, by **multiple shooting**:

* **Knots** every ``knot_spacing_s`` (uniform from the first measurement, the last at or after
  the last one). Knot ``k`` holds the attitude ``q_k`` (multiplicative body-frame error
  ``dtheta_k``, as :mod:`.quaternion`), the body rate ``omega_k`` and the line bias ``b_k``.
* **Measurements**, Eq. (9) plus the pattern: each arc's one measurement (reduced as the batch
  does, :data:`spin_att_nodes.pipeline.attitude.ARC_REDUCTIONS`) at time ``t`` is predicted
  from its *nearest* knot by the propagation of Eqs. (10)-(12) with the nominal boom
  dissipation torque (:func:`.dynamics.propagate_two_sided`, sensitivities ``Phi_tt``, ``Phi_tw``):

      z = los_eci^T A^T(q(t)) b_AB + b_k + pattern(A(q(t)) los_eci) + lambda n_arc + w

  with ``w`` white of variance ``sigma_m^2 + phase_model_sigma_m^2`` (the tracker's sigma and
  the knowledge's single-difference model error, as the batch).
* **Continuity defects** between consecutive knots: knot ``k`` propagated over ``s`` must
  meet knot ``k + 1`` up to the effect of unmodelled torques, a white angular acceleration of
  spectral density ``q_a`` per body axis, ``Q_k = q_a int_0^s Phi(s, tau) G G^T Phi^T(s, tau) dtau``
  (``G = [0; I]``), and the bias performs a random walk of density ``q_b``. ``q_a`` is derived
  from the knowledge (:func:`acceleration_psd`): the nominal boom dissipation torque
  ``c |omega_perp|`` (:mod:`spin_att_nodes.sim.rigid_body`'s model, nominal coefficient) at the
  initial states, as the acceleration whose effect over one knot interval it equals.
* **Global parameters** with priors from the knowledge (never the truth):
  * the two inertia ratios ``rho_x = J_xx / J_zz``, ``rho_y = J_yy / J_zz`` (torque-free motion
    depends on ratios only), prior from the principal moments' relative 1-sigma
    ``inertia_sigma_fraction`` (``var rho_i = 2 f^2 rho_i^2``, ``cov = f^2 rho_x rho_y``: they
    share ``J_zz``);
  * the principal-axis misalignment, a small rotation ``alpha`` (3) of the principal axes,
    ``J = R(alpha) diag(J) R(alpha)^T``, prior ``principal_axis_sigma_rad`` per axis;
  * the differential phase pattern, real spherical harmonics of degrees 2..L of the body-frame
    line of sight (:mod:`.pattern`), beyond the antennas' calibrations when the settings give
    them (``phase_centre``, ANTEX, applied as in the batch: :func:`.models.geometric_term`).
    Prior: one stated spectrum for the whole pattern, the knowledge's ``pattern_sigma_m``
    (``phase_pattern_sigma_m``) spread with equal power over the degrees
    2..``pattern_consider_degree`` (``top``) and evenly over each degree's ``2l + 1`` harmonics
    (:func:`.pattern.coefficient_sigmas_m`: the spectrum of reflections from surfaces at
    distances spread up to the farthest, which sets ``top``, :func:`.pattern.degree_rms_m`), so
    a coefficient of degree ``l`` has 1-sigma ``pattern_sigma_m / sqrt((top - 1)(2l + 1))``
    whatever L is, and the degrees above L keep their share as a consider term (**Consider
    covariance**); nothing of the spectrum is counted twice. **Degree 0** is the line bias; **degree 1** is ``c . u``,
    exactly a baseline error ``db . u``, which the attitude and the baseline take up: it is
    left out (no prior tie-down; the baseline error's own prior, below, bounds it);
  * the baseline's error ``db`` (body, 3), prior ``baseline_sigma_m`` per component (the antenna
    survey and horizontal phase-centre offsets: the batch's consider term), entering as
    ``db . u``; with the misalignment it is what limits the body-frame attitude (a rotation
    about the baseline is seen only through the dynamics);
  * the line bias is the knot state ``b_k`` (the constant: its level; the drift: its random
    walk); the solution reports ``line_bias_m`` (at the first knot) and ``line_bias_drift_m_s``
    (mean rate over the flight) among the globals.
  A global whose prior sigma is 0 is held at its prior (the ideal world's knowledge).
* **Integers**: one per arc. Given the state at every iteration the arc's integer is the
  exact ILS optimum, ``round((z - h - b - pattern) / lambda)`` (one measurement per arc: the
  scalar case of :func:`.models.fix_arc_integers`); the quality figures are LAMBDA's ratio and
  bootstrapped success rate of that scalar problem given the state (as the batch reports them
  given its q0, omega0).
* **Outliers**: after convergence, arcs whose fixed whitened residual fails the chi-square test
  (1 degree of freedom, ``outlier_probability``) are excluded and the problem is re-solved;
  their count is reported.
* **Solver**: Levenberg-Marquardt over all knots and globals (:mod:`.solver`), the normal
  equations assembled and factored with scipy.sparse (block-banded knots plus dense global
  columns: an arrowhead), never a dense matrix of the whole flight. Initialised from the
  batches (their quaternions made sign-consistent, :func:`.quaternion.same_hemisphere`, and
  propagated to the knots from the nearest batch epoch).
* **Covariance** from the information matrix at the solution, times the a-posteriori variance
  of unit weight ``J / dof``, plus the consider terms below: per-knot 6x6 of
  ``(dtheta_k, domega_k)``, the globals' covariance, and their cross terms (chunked sparse
  solves, never the whole inverse). :func:`sample` propagates it from the nearest knot. The
  factor ``J / dof`` is applied both ways only when the weights are the tracker's white sigmas
  alone (no model-error budget: the ideal world's knowledge), where it is an unbiased estimate
  of the unit variance (relative 1-sigma ``sqrt(2 / dof)``, 4 % over ~1300 arcs). With a
  model-error budget it is ``max(1, J / dof)``, as the batch: part of a correlated model error
  goes into the estimate (attitude, pattern, bias) instead of the residuals, so a small
  ``J / dof`` is no evidence that the budget was too large.
* **Consider covariance** (:mod:`.consider`, Bierman 1977 Ch. VII): the pattern above the
  estimated degrees (vehicle multipath, fine structure of the phase centres) is not estimated
  but is a fixed function of the body-frame line of sight, so one satellite's error repeats
  every spin and the knots' errors correlate over the flight: no white weight covers it. It is
  taken as the harmonics of degrees ``L + 1 .. pattern_consider_degree`` (``L`` = the
  estimated ``pattern_degree``; 1 when none is estimated), each off by the spectrum's
  sigma of its degree, ``pattern_consider_sigma_m / sqrt((top - 1)(2l + 1))``
  (:func:`.pattern.coefficient_sigmas_m`; ``pattern_consider_sigma_m`` is the RMS of the whole
  spectrum, by default the knowledge's ``phase_pattern_sigma_m``, as the prior's); each adds
  ``dx_p dx_p^T`` with
  ``dx_p = N^-1 J^T W dr_p`` (``dr_p`` its residual change at the arcs' body-frame lines of
  sight). ``pattern_consider_degree`` (12), the spectrum's top, bounds the angular scale
  (~15 deg, ``2 k h`` of a reflector ``h`` = 0.18 m from the antennas: the deck and mast
  around them); finer structure is left to the white ``phase_model_sigma_m``. The inertia,
  misalignment and baseline are estimated with their knowledge priors (globals above), so
  they need no consider term.
* **Cramér-Rao bound** (:func:`cramer_rao_bound`): the same information at given (true)
  states, integers known: the smoother's floor.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.attitude import dynamics, models, pattern, solver
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude.batch import chi2_quantile
from spin_att_nodes.gnss.antex import SingleDiffPhaseCentre

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

N_KNOT = 7
"""Unknowns per knot: dtheta (3, body, rad), domega (3, body, rad/s), line bias (1, m)."""
KNOT_BANDWIDTH = 2 * N_KNOT - 1
"""Half-bandwidth of the knots' block of the normal equations: a defect couples neighbours only."""


class SmootherError(ValueError):
    """Inconsistent smoother data, initial states or settings (one-line message)."""


@dataclass(frozen=True)
class SmootherData:
    """Every single difference of the flight, one measurement per arc (M rows).

    The arcs are reduced to one measurement each exactly as the batch stage does
    (``ARC_REDUCTIONS[arc_reduction]`` of :mod:`spin_att_nodes.pipeline.attitude`); ``sigma_m``
    is that measurement's own sigma, WITHOUT the model error (the smoother adds
    ``phase_model_sigma_m`` in quadrature itself).
    """

    t_ref_gps_s: float
    """Reference epoch of ``t_rel_s`` (GPS s), e.g. the first arc's stamp."""
    t_rel_s: Array
    """(M,) measurement times relative to ``t_ref_gps_s``, s."""
    z_m: Array
    """(M,) lambda (phi_A - phi_B), m."""
    sigma_m: Array
    """(M,) 1-sigma of z (tracker only), m."""
    los_eci: Array
    """(M, 3) unit line of sight rocket -> satellite, eci (of ``eci_epoch_gps_s``)."""
    baseline_body_m: Array
    """(M, 3) baseline b_AB, body, m."""
    prn: IntArray
    """(M,) satellite of each arc."""
    arc_id: IntArray
    """(M,) the DiffPhase ``arc_id`` of each arc (one integer per row)."""
    wavelength_m: float
    eci_epoch_gps_s: float
    """GPS time at which the eci frame of ``los_eci`` coincides with ECEF."""

    def __post_init__(self) -> None:
        m = self.z_m.shape[0]
        shapes = (self.t_rel_s.shape, self.sigma_m.shape, self.prn.shape, self.arc_id.shape, self.los_eci.shape,
                  self.baseline_body_m.shape)
        if shapes != ((m,), (m,), (m,), (m,), (m, 3), (m, 3)):
            raise SmootherError(f"smoother data: inconsistent shapes {shapes} for {m} arcs")
        finite = all(bool(np.all(np.isfinite(a))) for a in (self.t_rel_s, self.z_m, self.los_eci, self.baseline_body_m))
        if not (finite and bool(np.all(self.sigma_m > 0.0)) and bool(np.all(np.isfinite(self.sigma_m)))):
            raise SmootherError("smoother data: non-finite time, measurement, line of sight or baseline, or sigma <= 0")
        if not (self.wavelength_m > 0.0 and math.isfinite(self.t_ref_gps_s)):
            raise SmootherError("smoother data: wavelength_m must be > 0 and t_ref_gps_s finite")

    @property
    def n_arcs(self) -> int:
        return int(self.z_m.size)


@dataclass(frozen=True)
class InitialState:
    """One starting state, e.g. a converged batch's (t0, q0, omega0) (``/attitude/batch``)."""

    t_gps_s: float
    q: Array
    """(4,) [x, y, z, w], body in eci (of the data's ``eci_epoch_gps_s``)."""
    omega_rad_s: Array
    """(3,) body rate, body."""


@dataclass(frozen=True)
class SmootherSettings:
    """Knowledge (nominal values and 1-sigmas, from the parameter file) and solver tuning."""

    inertia_kg_m2: Array
    """Nominal inertia tensor (3, 3) or principal moments (3,), kg m^2 (body z the minor axis)."""
    inertia_sigma_fraction: float = 0.0
    """Prior: each principal moment known to this fraction (knowledge); 0 holds the ratios."""
    principal_axis_sigma_rad: float = 0.0
    """Prior: the principal axes known to this angle per axis (knowledge), rad; 0 holds them."""
    knot_spacing_s: float = 2.0
    """Spacing s of the knots (1-4 s), s."""
    node_spacing_s: float = 0.1
    """Propagation grid around each knot; a measurement is advanced from its nearest node
    (:func:`.dynamics.advance`, error ~ |omega_dot| (node/2)^2 / 2), s."""
    max_step_s: float = dynamics.DEFAULT_MAX_STEP_S
    dissipation_coefficient_kg_m2_s: float = 0.0
    """Nominal boom dissipation ``c`` (rigid_body section), modelled in the propagation
    (:func:`.dynamics.propagate`, the torque of :func:`dissipation_acceleration`)."""
    dissipation_sigma_fraction: float = 0.0
    """Relative 1-sigma of ``c``: the process noise covers it (:func:`acceleration_psd`); the
    knowledge section gives none (the nominal value is taken as known): 0."""
    extra_acceleration_psd_rad2_s3: float = 0.0
    """Further white angular acceleration density per body axis (other unmodelled torques), rad^2/s^3."""
    line_bias_rw_psd_m2_s: float = 5.0e-8
    """Random-walk density of the line bias, m^2/s (a few hundredths of a cycle in ten minutes)."""
    pattern_degree: int = 12
    """L: harmonics of degrees 2..L (< 2: no pattern), at most ``pattern_consider_degree``; by
    default all of the prior's spectrum (nothing left to the consider term). Each degree up to
    12 lowers the 60 s flights' cost by several times what a degree of noise would (the
    F-test of README, The flight-long smoother)."""
    pattern_sigma_m: float = 0.0
    """Prior RMS over the sky of the whole differential pattern, degrees 2..``pattern_consider_degree``
    (knowledge ``phase_pattern_sigma_m``), equal power per degree
    (:func:`.pattern.coefficient_sigmas_m`); 0: no pattern estimated."""
    phase_model_sigma_m: float = 0.0
    """White model error per arc added to ``sigma_m`` in quadrature (knowledge), m."""
    pattern_consider_sigma_m: float | None = None
    """Consider term: RMS over the sky of the whole pattern spectrum (degrees
    2..``pattern_consider_degree``), of which the degrees above ``pattern_degree`` are considered
    at their share, m (module docstring, **Consider covariance**); None: ``phase_model_sigma_m``
    (the knowledge's single-difference budget, ``phase_pattern_sigma_m``, as the batch stage
    takes it); 0: none."""
    pattern_consider_degree: int = 12
    """Top degree of the pattern's spectrum: of the prior and the considered pattern (module
    docstring, **Consider covariance**)."""
    baseline_sigma_m: float = 0.0
    """Prior 1-sigma of each body component of the baseline error (antenna survey and horizontal
    phase-centre offsets, knowledge); 0 holds the baseline as given."""
    max_iterations: int = 30
    """Levenberg-Marquardt iterations per solve."""
    max_outlier_rounds: int = 4
    """Exclusion / re-solve rounds."""
    outlier_probability: float = 0.999
    """Chi-square (1 dof) acceptance probability of an arc's whitened fixed residual."""
    chi2_probability: float = 0.999
    """For the reported ``chi2_threshold`` of the total cost."""
    covariance_chunk_knots: int = 64
    """Knots per chunk of the sparse covariance solves (memory bound, not accuracy)."""
    phase_centre: SingleDiffPhaseCentre | None = None
    """The antennas' calibrations (ANTEX), or None (uncalibrated): their differential PCO and
    PCV join the prediction as in the batch (:func:`.models.geometric_term`); the estimated
    pattern is then what the calibrations leave."""

    def __post_init__(self) -> None:
        checks = [
            ("knot_spacing_s", 0.2 <= self.knot_spacing_s <= 30.0, "in [0.2, 30]"),
            ("node_spacing_s", 0.0 < self.node_spacing_s <= self.knot_spacing_s / 2.0, "in (0, knot_spacing_s / 2]"),
            ("inertia_sigma_fraction", 0.0 <= self.inertia_sigma_fraction < 0.5, "in [0, 0.5)"),
            ("principal_axis_sigma_rad", 0.0 <= self.principal_axis_sigma_rad < 0.2, "in [0, 0.2)"),
            ("dissipation_coefficient_kg_m2_s", self.dissipation_coefficient_kg_m2_s >= 0.0, ">= 0"),
            ("dissipation_sigma_fraction", 0.0 <= self.dissipation_sigma_fraction <= 10.0, "in [0, 10]"),
            ("extra_acceleration_psd_rad2_s3", self.extra_acceleration_psd_rad2_s3 >= 0.0, ">= 0"),
            ("line_bias_rw_psd_m2_s", self.line_bias_rw_psd_m2_s > 0.0, "> 0"),
            ("pattern_sigma_m", self.pattern_sigma_m >= 0.0, ">= 0"),
            ("phase_model_sigma_m", self.phase_model_sigma_m >= 0.0, ">= 0"),
            ("pattern_consider_sigma_m", self.pattern_consider_sigma_m is None or self.pattern_consider_sigma_m >= 0.0,
             ">= 0 or None"),
            ("pattern_consider_degree", self.pattern_consider_degree >= max(2, self.pattern_degree), ">= 2 and >= pattern_degree"),
            ("baseline_sigma_m", 0.0 <= self.baseline_sigma_m < 0.1, "in [0, 0.1)"),
            ("max_iterations", self.max_iterations >= 1, ">= 1"),
            ("max_outlier_rounds", self.max_outlier_rounds >= 0, ">= 0"),
            ("outlier_probability", 0.0 < self.outlier_probability < 1.0, "in (0, 1)"),
            ("chi2_probability", 0.0 < self.chi2_probability < 1.0, "in (0, 1)"),
            ("covariance_chunk_knots", self.covariance_chunk_knots >= 1, ">= 1"),
        ]
        for name, ok, what in checks:
            if not ok:
                raise SmootherError(f"{name}: must be {what}, got {getattr(self, name)!r}")
        dynamics.validate_inertia(self.inertia_kg_m2)


@dataclass(frozen=True)
class ArcQuality:
    """Per-arc integer figures (P = the data's arcs, in the data's order)."""

    arc_id: IntArray
    prn: IntArray
    integer: IntArray
    """Fixed integer of each arc, cycles (absolute: the line bias carries no integer)."""
    residual_m: Array
    """Fixed residual z - prediction - lambda n, m."""
    ratio: Array
    """LAMBDA ratio (second-best / best squared norm) of the arc's scalar ILS given the state."""
    success_rate: Array
    """Bootstrapped success rate of that scalar problem given the state."""
    excluded: NDArray[np.bool_]
    """True where the arc failed the chi-square test and was left out."""


@dataclass(frozen=True)
class SmootherSolution:
    """The smoothed flight: knots, globals, quality (mirrors spin_att_msgs/SmoothedSolution)."""

    t_ref_gps_s: float
    eci_epoch_gps_s: float
    knot_t_gps_s: Array
    """(N,) knot times, GPS s."""
    q: Array
    """(N, 4) attitude at the knots, [x, y, z, w], body in eci, hemisphere-continuous."""
    omega_rad_s: Array
    """(N, 3) body rates at the knots."""
    covariance: Array
    """(N, 6, 6) of (dtheta_body rad, domega_body rad/s) at each knot."""
    line_bias_m: Array
    """(N,) line bias at each knot, m."""
    line_bias_sigma_m: Array
    """(N,) its 1-sigma, m."""
    global_names: tuple[str, ...]
    """Names of the global parameters: ``inertia_ratio_x``, ``inertia_ratio_y``,
    ``axis_misalignment_{x,y,z}_rad``, ``baseline_error_{x,y,z}_m``, ``pattern_l{l}_m{m}`` (when
    estimated), then the derived ``line_bias_m`` (first knot) and ``line_bias_drift_m_s`` (mean
    over the flight)."""
    global_values: Array
    """(G,) their values (held ones at their prior)."""
    global_covariance: Array
    """(G, G) their covariance (0 rows/columns for held ones)."""
    inertia_kg_m2: Array
    """(3, 3) the estimated tensor (nominal J_zz scale: only ratios are observable)."""
    pattern_degree: int
    pattern_coefficients_m: Array
    """(n,) the pattern's harmonics (:mod:`.pattern` order), m (zeros without a pattern)."""
    arcs: ArcQuality
    excluded_arcs: int
    converged: bool
    iterations: int
    cost: float
    """Whitened sum of squares at the solution (measurements, defects, priors)."""
    dof: int
    chi2_threshold: float
    status_reason: str
    knot_dynamics_cross_covariance: Array = field(default_factory=lambda: np.zeros((0, 6, 0)))
    """(N, 6, D) covariance of each knot's (dtheta, domega) with the D estimated dynamics globals
    (inertia ratios, misalignment), for :func:`sample`."""
    acceleration_psd_rad2_s3: float = 0.0
    """The process-noise density used (:func:`acceleration_psd`), for :func:`sample`."""
    nominal_inertia_kg_m2: Array = field(default_factory=lambda: np.eye(3))
    """The prior (nominal) tensor the dynamics globals are relative to."""
    dynamics_estimated: tuple[str, ...] = ()
    """Names of the estimated dynamics globals (the D of the cross covariance), in order."""
    knot_spacing_s: float = 2.0
    node_spacing_s: float = 0.1
    max_step_s: float = dynamics.DEFAULT_MAX_STEP_S
    dissipation_coefficient_kg_m2_s: float = 0.0
    """The nominal dissipation the propagation models (:func:`sample` applies it too)."""

    def inertia_ratios(self) -> tuple[Array, Array]:
        """(rho_x, rho_y) and their 2x2 covariance."""
        i = [self.global_names.index("inertia_ratio_x"), self.global_names.index("inertia_ratio_y")]
        return self.global_values[i], self.global_covariance[np.ix_(i, i)]


@dataclass(frozen=True)
class StreamSamples:
    """The continuous solution at requested times (from :func:`sample`)."""

    t_gps_s: Array
    q: Array
    """(T, 4) body in eci, hemisphere-continuous."""
    omega_rad_s: Array
    """(T, 3) body rates."""
    covariance: Array
    """(T, 6, 6) of (dtheta_body, domega_body): the nearest knot's covariance propagated, with
    the dynamics globals' uncertainty and the process noise over the gap."""


ACCELERATION_PSD_FLOOR_RAD2_S3 = 1e-12
"""Floor of the process noise: the propagation's own approximations (RK4, the quadrature of
the dynamics globals' sensitivities, the advance from the nearest node), ~1.5e-6 rad/s and rad per 2 s
knot interval (sqrt(q s), sqrt(q s^3 / 3))."""

DYNAMICS_NAMES = ("inertia_ratio_x", "inertia_ratio_y", "axis_misalignment_x_rad", "axis_misalignment_y_rad",
                  "axis_misalignment_z_rad")
BASELINE_NAMES = ("baseline_error_x_m", "baseline_error_y_m", "baseline_error_z_m")
FD_STEP = 1e-6
"""Forward-difference step of the inertia parameters in the sensitivities (ratios ~ 4.7, angles in rad)."""
CONTINUATION_START_RAD2_S3 = 1e-4
"""Process noise of the first (loosest) solve: 0.014 rad/s per 2 s knot interval, several times
the batches' disagreement."""
CONTINUATION_FACTOR = 1000.0
DECREMENT_TOLERANCE_CHI2 = 1e-2
"""Converged when a full Gauss-Newton step would gain less than this (chi-square units): the
optimum is within 0.1 sigma (the Jacobian's approximations next to the stiff defects allow
little finer)."""


def acceleration_psd(settings: SmootherSettings, omega_rad_s: Array) -> float:
    """White angular-acceleration density per body axis ``q_a``, rad^2/s^3 (module docstring).

    The nominal dissipation torque ``tau = -c omega_perp`` (``omega_perp``: omega's part normal
    to ``h = J omega``) gives the angular acceleration ``a = J^-1 tau``; ``omega_perp`` is the
    transverse rate, which turns in the body at the nutation rate
    ``lambda = omega_z (J_z - J_t) / J_t`` (``J_t``: the mean transverse moment), so over one knot
    interval ``s`` the torque-free model misses ``|int a dt| = |a| |2 sin(lambda s / 2) / lambda|``
    of rate (``|a| s`` without nutation). A random walk of density ``q`` per axis misses
    ``3 q s`` in mean square, so ``q = mean(|a|^2) (2 sin(lambda s / 2) / lambda)^2 / (3 s)`` over
    the given (initial) rates, plus ``extra_acceleration_psd_rad2_s3``, floored at
    :data:`ACCELERATION_PSD_FLOOR_RAD2_S3`.
    """
    j = dynamics.validate_inertia(settings.inertia_kg_m2)
    w = np.atleast_2d(np.asarray(omega_rad_s, dtype=float))
    s = settings.knot_spacing_s
    c_sigma = settings.dissipation_sigma_fraction * settings.dissipation_coefficient_kg_m2_s
    acc = dissipation_acceleration(w, j, c_sigma)
    j_t = 0.5 * (j[0, 0] + j[1, 1])
    lam = np.abs(w[:, 2] * (j[2, 2] - j_t) / j_t)
    gain = np.where(lam * s > 1e-9, (2.0 * np.sin(0.5 * lam * s) / np.maximum(lam, 1e-300)) ** 2, s * s)
    a2 = float(np.mean(np.sum(acc * acc, axis=1) * gain)) if w.size else 0.0
    q = a2 / (3.0 * s) + settings.extra_acceleration_psd_rad2_s3
    return max(q, ACCELERATION_PSD_FLOOR_RAD2_S3)


# --- the inertia parametrisation -------------------------------------------------------------


@dataclass(frozen=True)
class _InertiaFrame:
    """The nominal tensor's principal frame ``V`` (columns nearest body x, y, z) and moments."""

    axes: Array
    moments: Array

    @staticmethod
    def of(inertia_kg_m2: Array) -> _InertiaFrame:
        j = dynamics.validate_inertia(inertia_kg_m2)
        lam, vec = np.linalg.eigh(j)
        order = [int(np.argmax(np.abs(vec[i]))) for i in range(3)]
        if sorted(order) != [0, 1, 2]:  # degenerate: keep eigh's order
            order = [0, 1, 2]
        v = vec[:, order]
        v = v * np.sign(np.diag(v))[None, :]
        return _InertiaFrame(v, lam[order])

    def nominal_params(self) -> Array:
        return np.array([self.moments[0] / self.moments[2], self.moments[1] / self.moments[2], 0.0, 0.0, 0.0])

    def tensor(self, params: Array) -> Array:
        """``J = V R(alpha) diag(rho_x J_z, rho_y J_z, J_z) R(alpha)^T V^T``."""
        r = self.axes @ quat.rotation_matrix(quat.from_rotation_vector(params[2:5]))
        d = self.moments[2] * np.array([params[0], params[1], 1.0])
        j = (r * d[None, :]) @ r.T
        return 0.5 * (j + j.T)

    def params_of(self, inertia_kg_m2: Array) -> Array:
        """(rho_x, rho_y, alpha) of a tensor near the nominal one (inverse of :meth:`tensor`)."""
        jp = self.axes.T @ dynamics.validate_inertia(inertia_kg_m2) @ self.axes
        fr = _InertiaFrame.of(jp)
        rot = fr.axes
        if np.linalg.det(rot) < 0.0:
            rot = rot * np.array([1.0, 1.0, -1.0])[None, :]
        alpha = quat.to_rotation_vector(quat.from_rotation_matrix(rot))
        return np.array([fr.moments[0] / fr.moments[2], fr.moments[1] / fr.moments[2], *alpha])


def dynamics_params(nominal_inertia_kg_m2: Array, inertia_kg_m2: Array) -> Array:
    """The dynamics globals ``(rho_x, rho_y, alpha_x, alpha_y, alpha_z)`` (names
    :data:`DYNAMICS_NAMES`) of a tensor relative to the nominal one's principal frame, e.g. of a
    simulated world's true tensor for scoring."""
    return _InertiaFrame.of(nominal_inertia_kg_m2).params_of(inertia_kg_m2)



# --- the state and the problem ---------------------------------------------------------------


@dataclass(frozen=True)
class _State:
    q: Array
    """(N, 4) knot attitudes."""
    omega: Array
    """(N, 3) knot rates."""
    bias: Array
    """(N,) knot line biases, m."""
    dyn: Array
    """(5,) rho_x, rho_y, alpha (3)."""
    pattern: Array
    """(n,) harmonics, m."""
    baseline: Array
    """(3,) baseline error, body, m."""


def _flat(prop: dynamics.Propagation) -> dynamics.Propagation:
    """A (N, G) propagation of N knots on G common offsets as one (N G) history."""
    n, g = prop.p.shape[:2]
    return dynamics.Propagation(
        t_s=np.tile(prop.t_s, n), p=prop.p.reshape(n * g, 4), omega_rad_s=prop.omega_rad_s.reshape(n * g, 3),
        phi_theta_theta=prop.phi_theta_theta.reshape(n * g, 3, 3), phi_theta_omega=prop.phi_theta_omega.reshape(n * g, 3, 3),
        phi_omega_omega=prop.phi_omega_omega.reshape(n * g, 3, 3),
    )


class _KnotGrid:
    """Knot times and the common propagation offsets ``[-s/2 .. s]`` (node spacing), with the
    nearest knot, node and small remainder of any time."""

    def __init__(self, knot_t_rel_s: Array, settings: SmootherSettings) -> None:
        s, node = settings.knot_spacing_s, settings.node_spacing_s
        self.knot_t = knot_t_rel_s
        self.spacing = s
        n_back = math.ceil(0.5 * s / node)
        n_fwd = math.ceil(s / node)
        self.offsets = np.concatenate([np.linspace(-n_back * node, 0.0, n_back + 1)[:-1], np.linspace(0.0, s, n_fwd + 1)])
        self.j0 = n_back
        self.j_end = self.offsets.size - 1
        self.max_step_s = settings.max_step_s

    def locate(self, t_rel_s: Array) -> tuple[IntArray, IntArray, Array, Array]:
        """(knot, flat node index, remainder from the node, offset from the knot) of each time."""
        k = np.clip(np.rint((t_rel_s - self.knot_t[0]) / self.spacing), 0, self.knot_t.size - 1).astype(np.int64)
        off = t_rel_s - self.knot_t[k]
        j = np.clip(np.rint(off / (self.offsets[1] - self.offsets[0])).astype(np.int64) + self.j0, 0, self.offsets.size - 1)
        return k, k * self.offsets.size + j, off - self.offsets[j], off

    def propagate(self, omega: Array, inertia: Array, dissipation_coefficient_kg_m2_s: float) -> dynamics.Propagation:
        return dynamics.propagate_two_sided(omega, self.offsets, inertia, self.max_step_s, dissipation_coefficient_kg_m2_s)


def _phi6(prop: dynamics.Propagation, j: int | slice) -> Array:
    """``[[Phi_tt, Phi_tw], [0, Phi_ww]]`` at node(s) ``j`` of a (N, G) propagation, (N, ..., 6, 6)."""
    tt, tw, ww = prop.phi_theta_theta[:, j], prop.phi_theta_omega[:, j], prop.phi_omega_omega[:, j]
    top = np.concatenate([tt, tw], axis=-1)
    bottom = np.concatenate([np.zeros_like(ww), ww], axis=-1)
    return np.concatenate([top, bottom], axis=-2)


def _defect_whitening(grid: _KnotGrid, prop: dynamics.Propagation, q_a: float) -> Array:
    """``Q_k^-1/2`` (N-1, 6, 6) of the continuity defects: ``Q = q_a int_0^s Phi(s, tau) G G^T
    Phi(s, tau)^T dtau``, ``Phi(s, tau) = Phi(s) Phi(tau)^-1`` (trapezoid over the forward nodes)."""
    tau = grid.offsets[grid.j0 :]
    phi = _phi6(prop, slice(grid.j0, None))[:-1]  # (N-1, F, 6, 6): knots 0..N-2
    m = np.linalg.solve(np.swapaxes(phi, -1, -2), np.swapaxes(phi[:, -1:], -1, -2))  # (Phi(s) Phi(tau)^-1)^T
    m = np.swapaxes(m, -1, -2)[..., :, 3:]  # (N-1, F, 6, 3)
    w = np.zeros(tau.size)
    w[1:] += 0.5 * np.diff(tau)
    w[:-1] += 0.5 * np.diff(tau)
    q = q_a * np.einsum("f,kfia,kfja->kij", w, m, m) + 1e-30 * np.eye(6)
    return np.linalg.inv(np.linalg.cholesky(q))


def _right_jacobian_inverse(phi: Array) -> Array:
    """``Jr^-1(phi)`` (..., 3, 3) of SO(3): ``log(exp(phi) exp(d)) = phi + Jr^-1(phi) d + O(d^2)``,
    ``Jr^-1 = I + [phi x]/2 + (1/t^2 - (1 + cos t) / (2 t sin t)) [phi x]^2``, ``t = |phi|``."""
    t = np.linalg.norm(phi, axis=-1)
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    c = np.where(small, 1.0 / 12.0 + t**2 / 720.0, 1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    px = quat.cross_matrix(phi)
    return np.eye(3) + 0.5 * px + c[..., None, None] * (px @ px)


def _forced_response(grid: _KnotGrid, prop: dynamics.Propagation, forcing: Array) -> Array:
    """``dx(t) = Phi(t) int_0^t Phi(tau)^-1 [0; F(tau)] dtau`` on every node (variation of
    constants on the variational equations) for rate forcings ``F`` (N, G, 3, K); fourth-order
    quadrature over the nodes (:func:`_cumulative_integral`), outward from the knot both ways.
    With ``Phi = [[A, B], [0, C]]`` (``A`` a rotation) ``Phi^-1 [0; F] = [-A^T B C^-1 F; C^-1 F]``.
    Returns (N, G, 6, K)."""
    y = _solve3(prop.phi_omega_omega, forcing)
    integrand = np.concatenate([-np.swapaxes(prop.phi_theta_theta, -1, -2) @ (prop.phi_theta_omega @ y), y], axis=-2)
    j0, off = grid.j0, grid.offsets
    acc = np.zeros_like(integrand)
    acc[:, j0:] = _cumulative_integral(integrand[:, j0:], float(off[-1] - off[j0]) / (off.size - 1 - j0))
    if j0:
        acc[:, j0::-1] = -_cumulative_integral(integrand[:, j0::-1], float(off[j0] - off[0]) / j0)
    a_th, a_w = acc[..., :3, :], acc[..., 3:, :]
    return np.concatenate([prop.phi_theta_theta @ a_th + prop.phi_theta_omega @ a_w, prop.phi_omega_omega @ a_w], axis=-2)


def _solve3(m: Array, rhs: Array) -> Array:
    """``m^-1 rhs`` for stacks of 3x3 ``m`` (..., 3, 3) and ``rhs`` (..., 3, K), by the adjugate
    (one vectorised pass instead of a LAPACK call per matrix)."""
    c0 = np.cross(m[..., 1, :], m[..., 2, :])
    c1 = np.cross(m[..., 2, :], m[..., 0, :])
    c2 = np.cross(m[..., 0, :], m[..., 1, :])
    det = np.sum(m[..., 0, :] * c0, axis=-1)
    inv = np.stack([c0, c1, c2], axis=-1) / det[..., None, None]
    return np.asarray(inv @ rhs, dtype=float)


def _cumulative_integral(f: Array, h: float) -> Array:
    """``int_0^{t_j} f`` on the uniform nodes ``t_j = j h`` of axis 1 (``f``: (N, n + 1, ...)),
    fourth order: each interval by the cubic through its four nearest nodes (one-sided at the
    ends; the trapezoid when n < 3). The integrand of :func:`_forced_response` turns with the
    spin (~0.1 rad per node), where the trapezoid's relative error (w h)^2 / 12 ~ 1e-3 put the
    Jacobian of the stiff defects that far off their residuals: the Gauss-Newton steps then
    failed to converge; this one is ~1e-5 off."""
    n = f.shape[1] - 1
    if n < 3:
        inc = 0.5 * h * (f[:, 1:] + f[:, :-1])
    else:
        inc = np.empty_like(f[:, 1:])
        inc[:, 1:-1] = (h / 24.0) * (13.0 * (f[:, 1:-2] + f[:, 2:-1]) - f[:, :-3] - f[:, 3:])
        inc[:, 0] = (h / 24.0) * (9.0 * f[:, 0] + 19.0 * f[:, 1] - 5.0 * f[:, 2] + f[:, 3])
        inc[:, -1] = (h / 24.0) * (9.0 * f[:, -1] + 19.0 * f[:, -2] - 5.0 * f[:, -3] + f[:, -4])
    out = np.zeros_like(f)
    out[:, 1:] = np.cumsum(inc, axis=1)
    return out


def dissipation_acceleration(omega_rad_s: Array, inertia_kg_m2: Array, coefficient_kg_m2_s: float) -> Array:
    """``J^-1 tau`` of the boom dissipation torque ``tau = -c (omega - (omega . h) h / |h|^2)``,
    ``h = J omega`` (the rigid-body model of :mod:`spin_att_nodes.sim.rigid_body` with the nominal
    coefficient), rad/s^2, for rates (..., 3)."""
    h = omega_rad_s @ inertia_kg_m2.T
    w_perp = omega_rad_s - (np.sum(omega_rad_s * h, axis=-1) / np.sum(h * h, axis=-1))[..., None] * h
    return -coefficient_kg_m2_s * w_perp @ np.linalg.inv(inertia_kg_m2).T


def _propagate_knots(grid: _KnotGrid, omega: Array, frame: _InertiaFrame, dyn: Array, est: IntArray,
                     coefficient: float) -> tuple[dynamics.Propagation, Array]:
    """The knots propagated over the grid with the nominal boom dissipation torque
    (:func:`.dynamics.propagate_two_sided`, Eqs. 10-12 plus ``-c omega_perp``, in the RK4 with
    its variational equation), and d(dtheta(t), omega(t)) / d(dynamics globals ``est``) on every
    node (N, G, 6, D): a change ``dg`` forces ``domega_dot`` by ``df/dg`` (``f`` = Eq. 11 plus
    the dissipation, by differences), integrated along the propagation
    (:func:`_forced_response`)."""
    inertia = frame.tensor(dyn)
    prop = grid.propagate(omega, inertia, coefficient)
    w = prop.omega_rad_s
    if est.size == 0:
        return prop, np.zeros((*w.shape[:2], 6, 0))
    f0 = _omega_dot(w, inertia, coefficient)
    cols = []
    for i in est:
        dyn_i = dyn.copy()
        dyn_i[i] += FD_STEP
        cols.append((_omega_dot(w, frame.tensor(dyn_i), coefficient) - f0) / FD_STEP)
    return prop, _forced_response(grid, prop, np.stack(cols, axis=-1))


def _omega_dot(omega_rad_s: Array, inertia_kg_m2: Array, coefficient_kg_m2_s: float) -> Array:
    """Eq. (11) plus the dissipation's ``J^-1 tau`` (:func:`dissipation_acceleration`)."""
    return dynamics.euler_omega_dot(omega_rad_s, inertia_kg_m2) + dissipation_acceleration(omega_rad_s, inertia_kg_m2,
                                                                                           coefficient_kg_m2_s)


def _advance_sensitivity(sens: Array, omega_nodes: Array, node: IntArray, dt_s: Array) -> Array:
    """``d dtheta(t) / d g`` at ``t = node + dt`` (M, 3, D) from the nodes' sensitivities (N, G, 6, D):
    one Euler step of its variational equation ``d/dt S_theta = -[omega x] S_theta + S_omega``
    (as :func:`.dynamics.advance` steps ``Phi_tw``), so the measurements' Jacobian follows the
    residual between the nodes to ``O(dt^2)``."""
    s = sens.reshape(sens.shape[0] * sens.shape[1], 6, sens.shape[-1])[node]
    w = omega_nodes[node]
    return s[:, :3] + dt_s[:, None, None] * (s[:, 3:] - np.cross(w[:, :, None], s[:, :3], axis=1))


@dataclass(frozen=True)
class _Evaluation:
    """Everything one linearisation produced (besides the Linearization itself)."""

    integers: IntArray
    residual_m: Array
    """(M,) fixed residual of every arc (excluded ones too), m."""
    prop: dynamics.Propagation
    u_body: Array
    """(M, 3) body-frame line of sight of every arc at its time."""


class _Problem:
    """The multiple-shooting least squares of one data set (module docstring)."""

    def __init__(self, data: SmootherData, settings: SmootherSettings, knot_t_rel_s: Array) -> None:
        self.data = data
        self.settings = settings
        self.grid = _KnotGrid(knot_t_rel_s, settings)
        self.frame = _InertiaFrame.of(settings.inertia_kg_m2)
        self.n_knots = knot_t_rel_s.size
        self.sigma = np.hypot(data.sigma_m, settings.phase_model_sigma_m)
        self.k_meas, self.node_meas, self.dt_meas, _ = self.grid.locate(data.t_rel_s)
        self.used = np.ones(data.n_arcs, dtype=bool)
        # Dynamics globals: estimated where the knowledge gives them a non-zero prior sigma.
        f, a = settings.inertia_sigma_fraction, settings.principal_axis_sigma_rad
        self.dyn_prior = self.frame.nominal_params()
        rho = self.dyn_prior[:2]
        prior_cov = np.zeros((5, 5))
        prior_cov[:2, :2] = f**2 * np.array([[2.0 * rho[0] ** 2, rho[0] * rho[1]], [rho[0] * rho[1], 2.0 * rho[1] ** 2]])
        prior_cov[2:, 2:] = a**2 * np.eye(3)
        self.dyn_est = np.flatnonzero(np.diag(prior_cov) > 0.0)
        sub = prior_cov[np.ix_(self.dyn_est, self.dyn_est)]
        self.dyn_prior_whitening = np.linalg.inv(np.linalg.cholesky(sub)) if self.dyn_est.size else np.zeros((0, 0))
        self.n_pattern = pattern.n_coefficients(settings.pattern_degree) if settings.pattern_sigma_m > 0.0 else 0
        top = settings.pattern_consider_degree
        self.pattern_sigma = pattern.coefficient_sigmas_m(settings.pattern_sigma_m, top, settings.pattern_degree)[: self.n_pattern]
        self.n_baseline = 3 if settings.baseline_sigma_m > 0.0 else 0
        self.col_globals = N_KNOT * self.n_knots
        self.n_linear = self.n_baseline + self.n_pattern
        """Globals that enter the measurements linearly: baseline error (3), then the pattern."""
        self.linear_prior_sigma = np.concatenate([np.full(self.n_baseline, settings.baseline_sigma_m), self.pattern_sigma])
        self.n_unknowns = self.col_globals + self.dyn_est.size + self.n_linear
        self.q_a = ACCELERATION_PSD_FLOOR_RAD2_S3
        self.defect_whitening = np.zeros((max(self.n_knots - 1, 0), 6, 6))
        self.bias_sigma = math.sqrt(settings.line_bias_rw_psd_m2_s * settings.knot_spacing_s)

    def inertia(self, dyn: Array) -> Array:
        return self.frame.tensor(dyn)

    def propagate(self, x: _State) -> tuple[dynamics.Propagation, Array]:
        """The knots' propagation and dynamics sensitivities (:func:`_propagate_knots`)."""
        return _propagate_knots(self.grid, x.omega, self.frame, x.dyn, self.dyn_est, self.settings.dissipation_coefficient_kg_m2_s)

    def set_process_noise(self, x: _State, q_a: float) -> None:
        """Defect weights at the state ``x`` (held fixed during one LM solve)."""
        self.q_a = q_a
        if self.n_knots > 1:
            self.defect_whitening = _defect_whitening(self.grid, self.propagate(x)[0], q_a)

    def retract(self, x: _State, dx: Array) -> _State:
        d = dx[: self.col_globals].reshape(self.n_knots, N_KNOT)
        dyn = x.dyn.copy()
        dyn[self.dyn_est] += dx[self.col_globals : self.col_globals + self.dyn_est.size]
        return _State(
            q=quat.normalize(quat.multiply(x.q, quat.from_rotation_vector(d[:, :3]))),
            omega=x.omega + d[:, 3:6],
            bias=x.bias + d[:, 6],
            dyn=dyn,
            pattern=x.pattern + dx[self.col_globals + self.dyn_est.size + self.n_baseline :],
            baseline=x.baseline + (dx[self.col_globals + self.dyn_est.size :][: self.n_baseline] if self.n_baseline else 0.0),
        )

    def evaluate(self, x: _State, jacobian: bool = True) -> tuple[solver.Linearization, _Evaluation]:
        """Residual, normal equations and (``jacobian``) the sparse Jacobian (measurements,
        defects, priors) with the integers fixed."""
        d, g = self.data, self.grid
        prop, sens = self.propagate(x)  # sens: (N, G, 6, D)
        flat = _flat(prop)
        p_m, phi_tt, phi_tw = dynamics.advance(flat, self.node_meas, self.dt_meas)
        k = self.k_meas
        q_t = quat.multiply(x.q[k], p_m)
        u = quat.rotate_eci_to_body(q_t, d.los_eci)
        h, grad = models.geometric_term(u, d.baseline_body_m + x.baseline, self.settings.phase_centre)  # grad: dh / d dtheta(t)
        h = h + x.bias[k]
        y_lm = np.zeros((u.shape[0], 0))
        if self.n_pattern:
            y_lm, p0, dp_dtheta = pattern.pattern_rotation_gradient(x.pattern, u, self.settings.pattern_degree)
            h = h + p0
            grad[:, :3] += dp_dtheta  # d pattern / d dtheta(t): u -> u + u x dtheta
        r_fix = d.z_m - h
        integers = np.rint(r_fix / d.wavelength_m).astype(np.int64)
        res_m = r_fix - d.wavelength_m * integers
        # Dynamics globals: sensitivities by quadrature along the propagation.
        n_d = self.dyn_est.size
        dth_meas = _advance_sensitivity(sens, flat.omega_rad_s, self.node_meas, self.dt_meas)
        dth_end = sens[:, g.j_end, :3]
        dw_end = sens[:, g.j_end, 3:]
        rows: list[IntArray] = []
        cols: list[IntArray] = []
        vals: list[Array] = []
        resid: list[Array] = []
        n_row = 0
        # Measurement rows (used arcs).
        use = np.flatnonzero(self.used)
        s_u = self.sigma[use]
        jac_m = np.concatenate([
            np.einsum("mi,mij->mj", grad[use], phi_tt[use]), np.einsum("mi,mij->mj", grad[use], phi_tw[use]),
            np.ones((use.size, 1)), np.einsum("mi,mic->mc", grad[use], dth_meas[use]), u[use, : self.n_baseline], y_lm[use],
        ], axis=1) / s_u[:, None]
        kc = N_KNOT * k[use]
        col_k = kc[:, None] + np.arange(N_KNOT)[None, :]
        r_m = res_m[use] / s_u
        # J^T r of the measurement rows by blocks (the knots' 7 columns, the dense globals): their
        # sparse triplets (the bulk of J) are built only when J itself is wanted.
        grad_n: Array = np.bincount(col_k.ravel(), weights=(jac_m[:, :N_KNOT] * r_m[:, None]).ravel(),
                                    minlength=self.n_unknowns).astype(float)
        grad_n[self.col_globals:] += jac_m[:, N_KNOT:].T @ r_m
        if jacobian:
            col_m = np.concatenate([col_k, np.broadcast_to(self.col_globals + np.arange(n_d + self.n_linear),
                                                           (use.size, n_d + self.n_linear))], axis=1)
            rows.append(np.repeat(np.arange(use.size), col_m.shape[1]))
            cols.append(col_m.ravel())
            vals.append(jac_m.ravel())
        resid.append(r_m)
        n_row += use.size
        n_sparse = len(rows)  # the triplets from here on (defects, bias walk, priors) enter J^T r below
        # Continuity defects (knots k -> k + 1).
        if self.n_knots > 1:
            n_l = self.n_knots - 1
            q_pred = quat.multiply(x.q[:-1], prop.p[:-1, g.j_end])
            e_th = quat.attitude_error_body_rad(x.q[1:], q_pred)
            e = np.concatenate([e_th, x.omega[1:] - prop.omega_rad_s[:-1, g.j_end]], 1)
            # e_theta = log(q_pred^-1 q_k+1): d/d dtheta_k+1 = Jr^-1(e), d/d(pred error) = -Jl^-1(e) = -Jr^-1(-e).
            de = np.zeros((n_l, 6, 12 + n_d))
            de[:, :, :6] = -_phi6(prop, g.j_end)[:-1]
            de[:, :3, 12:] = -dth_end[:-1]
            de[:, 3:, 12:] = -dw_end[:-1]
            de[:, :3] = np.einsum("kij,kjc->kic", _right_jacobian_inverse(-e_th), de[:, :3])
            de[:, :3, 6:9] = _right_jacobian_inverse(e_th)
            de[:, 3:, 9:12] = np.eye(3)
            wde = self.defect_whitening @ de
            base = N_KNOT * np.arange(n_l)
            c_link = np.concatenate([base[:, None] + np.arange(6), base[:, None] + N_KNOT + np.arange(6),
                                     np.broadcast_to(self.col_globals + np.arange(n_d), (n_l, n_d))], axis=1)
            r_idx = n_row + 6 * np.arange(n_l)[:, None] + np.arange(6)[None, :]
            rows.append(np.repeat(r_idx.ravel(), 12 + n_d))
            cols.append(np.repeat(c_link[:, None, :], 6, axis=1).ravel())
            vals.append(wde.ravel())
            resid.append(-np.einsum("kij,kj->ki", self.defect_whitening, e).ravel())
            n_row += 6 * n_l
            # Line-bias random walk.
            rb = n_row + np.arange(n_l)
            rows.append(np.repeat(rb, 2))
            cols.append(np.stack([base + 6, base + N_KNOT + 6], 1).ravel())
            vals.append(np.tile([-1.0, 1.0], n_l) / self.bias_sigma)
            resid.append(-(x.bias[1:] - x.bias[:-1]) / self.bias_sigma)
            n_row += n_l
        # Priors of the globals.
        if n_d:
            rows.append(np.repeat(n_row + np.arange(n_d), n_d))
            cols.append(np.tile(self.col_globals + np.arange(n_d), n_d))
            vals.append(self.dyn_prior_whitening.ravel())
            resid.append(-self.dyn_prior_whitening @ (x.dyn - self.dyn_prior)[self.dyn_est])
            n_row += n_d
        if self.n_linear:
            rows.append(n_row + np.arange(self.n_linear))
            cols.append(self.col_globals + n_d + np.arange(self.n_linear))
            vals.append(1.0 / self.linear_prior_sigma)
            resid.append(-np.concatenate([x.baseline[: self.n_baseline], x.pattern]) / self.linear_prior_sigma)
            n_row += self.n_linear
        r_all = np.concatenate(resid)
        if len(rows) > n_sparse:
            r_c, c_c = np.concatenate(rows[n_sparse:]), np.concatenate(cols[n_sparse:])
            grad_n += np.bincount(c_c, weights=np.concatenate(vals[n_sparse:]) * r_all[r_c], minlength=self.n_unknowns)
        n_mat = self._normal_matrix(k[use], jac_m, wde if self.n_knots > 1 else np.zeros((0, 6, 12 + n_d)))
        jac = None
        if jacobian:
            import scipy.sparse as sp  # on first use, as in :mod:`.solver`: importing the module stays light

            jac = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_row, self.n_unknowns))
        lin = solver.Linearization(r_all, jac, (n_mat, grad_n))
        return lin, _Evaluation(integers, res_m, prop, u)

    def _normal_matrix(self, k_m: IntArray, jac_m: Array, wde: Array) -> solver.ArrowheadMatrix:
        """``J^T J`` of :meth:`evaluate`'s rows summed block by block (:meth:`.solver.Arrowhead.assemble`):
        each measurement row (knot ``k``'s 7 columns, the globals) adds to ``A_kk``, ``B_k`` and
        ``C``; each defect (knots ``k``, ``k + 1``, the dynamics globals) to ``A_kk``,
        ``A_(k+1)(k+1)``, ``A_(k+1)k``, ``B_k``, ``B_(k+1)`` and ``C``; the bias walk and the priors
        likewise. Never forms ``J^T J`` from the sparse ``J``."""
        n_k, n_d = self.n_knots, self.dyn_est.size
        n_g = self.n_unknowns - self.col_globals
        j7, jg = jac_m[:, :N_KNOT], jac_m[:, N_KNOT:]
        import scipy.sparse as sp

        # S (7N, M): row 7k + i holds column i of the knot-block rows of knot k, so S @ [j7, jg] sums them per knot
        s_k = sp.csr_matrix((j7.ravel(), ((N_KNOT * k_m)[:, None] + np.arange(N_KNOT)[None, :]).ravel(),
                             np.arange(k_m.size + 1) * N_KNOT), shape=(k_m.size, N_KNOT * n_k)).T.tocsr()
        sums = np.asarray(s_k @ jac_m).reshape(n_k, N_KNOT, N_KNOT + n_g)
        diagonal = np.ascontiguousarray(sums[:, :, :N_KNOT])
        border = np.ascontiguousarray(sums[:, :, N_KNOT:])
        corner = jg.T @ jg
        lower = np.zeros((max(n_k - 1, 0), N_KNOT, N_KNOT))
        if n_k > 1:
            left, right, dyn = wde[:, :, :6], wde[:, :, 6:12], wde[:, :, 12:]
            diagonal[:-1, :6, :6] += np.einsum("kai,kaj->kij", left, left)
            diagonal[1:, :6, :6] += np.einsum("kai,kaj->kij", right, right)
            lower[:, :6, :6] = np.einsum("kai,kaj->kij", right, left)
            border[:-1, :6, :n_d] += np.einsum("kai,kaj->kij", left, dyn)
            border[1:, :6, :n_d] += np.einsum("kai,kaj->kij", right, dyn)
            corner[:n_d, :n_d] += np.einsum("kai,kaj->ij", dyn, dyn)
            w_b = 1.0 / self.bias_sigma**2
            diagonal[:-1, 6, 6] += w_b
            diagonal[1:, 6, 6] += w_b
            lower[:, 6, 6] = -w_b
        if n_d:
            corner[:n_d, :n_d] += self.dyn_prior_whitening.T @ self.dyn_prior_whitening
        if self.n_linear:
            corner[n_d:, n_d:] += np.diag(1.0 / self.linear_prior_sigma**2)
        return solver.Arrowhead.assemble(diagonal, lower, border, corner)

    def linearize(self, x: _State) -> solver.Linearization:
        return self.evaluate(x)[0]

    def linearize_normal(self, x: _State) -> solver.Linearization:
        """:meth:`linearize` without the sparse ``J`` (the LM steps need only the normal equations)."""
        return self.evaluate(x, jacobian=False)[0]

    def undetermined(self, exc: solver.NotPositiveDefiniteError) -> str:
        """One line for normal equations that are not positive definite: the unknown whose pivot
        failed (a knot's component and time, or a global) and what the data were."""
        i = exc.unknown
        if i < self.col_globals:
            comp = ("dtheta_x", "dtheta_y", "dtheta_z", "omega_x", "omega_y", "omega_z", "line bias")[i % N_KNOT]
            where = f"knot {i // N_KNOT} ({comp}, t = {self.grid.knot_t[i // N_KNOT]:+.1f} s from the first arc)"
        else:
            names = [DYNAMICS_NAMES[j] for j in self.dyn_est] + list(BASELINE_NAMES[: self.n_baseline]) \
                + (pattern.harmonic_names(self.settings.pattern_degree) if self.n_pattern else [])
            where = f"global {names[min(i - self.col_globals, len(names) - 1)]}"
        used = np.flatnonzero(self.used)
        n_sats = np.unique(self.data.prn[used]).size
        return (f"smoother: the normal equations are not positive definite at {where}: {used.size} arcs of {n_sats} "
                f"satellites do not determine the state there")

    def linear_solve(self, n_mat: solver.NormalMatrix, rhs: Array) -> Array:
        """The normal equations' solve: banded knots, dense globals (:class:`.solver.Arrowhead`)."""
        return solver.Arrowhead.factor(n_mat, self.col_globals, KNOT_BANDWIDTH).solve(rhs)


# --- driver ----------------------------------------------------------------------------------


def _knot_times(data: SmootherData, settings: SmootherSettings) -> Array:
    t0, t1 = float(data.t_rel_s.min()), float(data.t_rel_s.max())
    n = max(2, math.ceil((t1 - t0) / settings.knot_spacing_s - 1e-9) + 1)
    return np.asarray(t0 + settings.knot_spacing_s * np.arange(n), dtype=float)


def _initial_state(prob: _Problem, initial: Sequence[InitialState]) -> _State:
    """Knots from the nearest initial state, propagated with the nominal inertia and dissipation; the line bias
    from the circular mean of the geometric residuals (mod lambda)."""
    d = prob.data
    t_init = np.array([s.t_gps_s for s in initial]) - d.t_ref_gps_s
    knot_t = prob.grid.knot_t
    nearest = np.argmin(np.abs(knot_t[:, None] - t_init[None, :]), axis=1)
    q = np.zeros((knot_t.size, 4))
    w = np.zeros((knot_t.size, 3))
    inertia = prob.inertia(prob.dyn_prior)
    for i in np.unique(nearest):
        sel = np.flatnonzero(nearest == i)
        st = initial[int(i)]
        prop = dynamics.propagate_two_sided(np.asarray(st.omega_rad_s, dtype=float), knot_t[sel] - t_init[i], inertia,
                                            prob.settings.max_step_s, prob.settings.dissipation_coefficient_kg_m2_s)
        q[sel] = dynamics.attitude(quat.normalize(np.asarray(st.q, dtype=float)), prop)
        w[sel] = prop.omega_rad_s
    q = quat.same_hemisphere(quat.normalize(q))
    x = _State(q, w, np.zeros(knot_t.size), prob.dyn_prior.copy(), np.zeros(prob.n_pattern), np.zeros(3))
    res = prob.evaluate(x, jacobian=False)[1].residual_m + 0.0
    # z - h (mod lambda): the bias is the circular mean of the residuals on the lambda circle.
    lam = d.wavelength_m
    phase = np.angle(np.sum(np.exp(2j * math.pi * res / lam) / prob.sigma**2))
    return _State(q, w, np.full(knot_t.size, lam * phase / (2.0 * math.pi)), x.dyn, x.pattern, x.baseline)


def _selected_inverse(lu: solver.Arrowhead, prob: _Problem) -> tuple[Array, Array, Array, Array]:
    """Blocks of ``N^-1`` by chunked solves of the arrowhead factorisation (never the whole
    inverse): per-knot 7x7, knot-dynamics (N, 7, D), and the columns of the globals, first and
    last bias (n, G + 2)."""
    n_k, n_d = prob.n_knots, prob.dyn_est.size
    knot_blocks = np.zeros((n_k, N_KNOT, N_KNOT))
    cross = np.zeros((n_k, N_KNOT, n_d))
    chunk = prob.settings.covariance_chunk_knots
    for lo in range(0, n_k, chunk):
        hi = min(lo + chunk, n_k)
        c = np.arange(N_KNOT * lo, N_KNOT * hi)
        e = np.zeros((prob.n_unknowns, c.size))
        e[c, np.arange(c.size)] = 1.0
        x = lu.solve(e)
        blk = x[c].reshape(hi - lo, N_KNOT, hi - lo, N_KNOT)
        knot_blocks[lo:hi] = blk[np.arange(hi - lo), :, np.arange(hi - lo), :]
        dyn_rows = x[prob.col_globals : prob.col_globals + n_d].reshape(n_d, hi - lo, N_KNOT)
        cross[lo:hi] = np.transpose(dyn_rows, (1, 2, 0))
    g_cols = np.concatenate([np.arange(prob.col_globals, prob.n_unknowns), [6, N_KNOT * (n_k - 1) + 6]])
    e = np.zeros((prob.n_unknowns, g_cols.size))
    e[g_cols, np.arange(g_cols.size)] = 1.0
    xg = lu.solve(e)
    return knot_blocks, cross, xg[g_cols], g_cols


def _white_error_model(settings: SmootherSettings) -> bool:
    """True when the weights are the tracker's own sigmas alone (no model-error budget, no
    consider term): then ``J / dof`` estimates the variance of unit weight (relative 1-sigma
    ``sqrt(2 / dof)``) either way (module docstring, **Covariance**)."""
    s_c = settings.phase_model_sigma_m if settings.pattern_consider_sigma_m is None else settings.pattern_consider_sigma_m
    return settings.phase_model_sigma_m == 0.0 and s_c == 0.0


def _consider_shifts(prob: _Problem, lin: solver.Linearization, lu: solver.Arrowhead, ev: _Evaluation) -> Array:
    """(P, n) estimate shifts ``dx_p = N^-1 J^T W dr_p`` (:mod:`.consider`) of each harmonic
    above the estimated degrees, off by its 1-sigma (module docstring, **Consider covariance**);
    (0, n) when there is none."""
    st = prob.settings
    s_c = st.phase_model_sigma_m if st.pattern_consider_sigma_m is None else st.pattern_consider_sigma_m
    low = (st.pattern_degree if prob.n_pattern else 1) + 1
    use = np.flatnonzero(prob.used)
    if s_c <= 0.0 or use.size == 0 or st.pattern_consider_degree < low:
        return np.zeros((0, prob.n_unknowns))
    y = pattern.real_harmonics(ev.u_body[use], st.pattern_consider_degree, min_degree=low)
    # whitened residual change of each harmonic at its sigma (the measurement rows come first)
    sig = pattern.coefficient_sigmas_m(s_c, st.pattern_consider_degree, st.pattern_consider_degree, min_degree=low)
    dr = y * sig[None, :] / prob.sigma[use][:, None]
    assert lin.jacobian is not None  # _solution's linearisation has it
    import scipy.sparse as sp

    j_m = sp.csr_matrix(lin.jacobian)[: use.size]
    return np.asarray(lu.solve(np.asarray(j_m.T @ dr, dtype=float)), dtype=float).T


def _arc_quality(prob: _Problem, ev: _Evaluation) -> tuple[Array, Array]:
    """LAMBDA's ratio and bootstrapped success rate of each arc's scalar ILS given the state:
    float ambiguity ``a = (z - h) / lambda`` of variance ``(sigma / lambda)^2``; best integer
    at ``|r|``, runner-up at ``lambda - |r|`` (scalar case of :func:`.lambda_.solve`)."""
    lam = prob.data.wavelength_m
    r = np.abs(ev.residual_m)
    with np.errstate(divide="ignore"):
        ratio = np.where(r > 0.0, ((lam - r) / np.maximum(r, 1e-300)) ** 2, np.inf)
    sd = prob.sigma / lam
    from scipy.special import erf

    return ratio, np.asarray(erf(1.0 / (2.0 * math.sqrt(2.0) * sd)), dtype=float)


def _solution(prob: _Problem, x: _State, lin: solver.Linearization, ev: _Evaluation, iterations: int, converged: bool,
              reason: str, posterior: bool) -> SmootherSolution:
    d, st = prob.data, prob.settings
    n_mat, _ = solver.normal_equations(lin)
    n_rows = lin.residual.size
    dof = n_rows - prob.n_unknowns
    cost = lin.cost
    lu = solver.Arrowhead.factor(n_mat, prob.col_globals, KNOT_BANDWIDTH)
    knot_blocks, cross, g_block, g_cols = _selected_inverse(lu, prob)
    if posterior:  # the a-posteriori variance factor and the consider terms (module docstring)
        unit = cost / max(dof, 1)
        factor = unit if _white_error_model(st) else max(1.0, unit)
        dx = _consider_shifts(prob, lin, lu, ev)
        dx_k = dx[:, : prob.col_globals].reshape(dx.shape[0], prob.n_knots, N_KNOT)
        dx_d = dx[:, prob.col_globals : prob.col_globals + prob.dyn_est.size]
        knot_blocks = factor * knot_blocks + np.einsum("pki,pkj->kij", dx_k, dx_k)
        cross = factor * cross + np.einsum("pki,pj->kij", dx_k, dx_d)
        g_block = factor * g_block + dx[:, g_cols].T @ dx[:, g_cols]
    n_d, n_b, n_p = prob.dyn_est.size, prob.n_baseline, prob.n_pattern
    # Globals: the 5 dynamics and 3 baseline names (held: prior, zero covariance), pattern, derived bias terms.
    names = [*DYNAMICS_NAMES, *BASELINE_NAMES, *(pattern.harmonic_names(st.pattern_degree) if n_p else []), "line_bias_m",
             "line_bias_drift_m_s"]
    span = float(prob.grid.knot_t[-1] - prob.grid.knot_t[0])
    values = np.concatenate([x.dyn, x.baseline, x.pattern, [x.bias[0], (x.bias[-1] - x.bias[0]) / span]])
    # Linear map from the solved columns (est dyn, baseline, pattern, b_first, b_last) to the names.
    t_map = np.zeros((len(names), g_cols.size))
    for c, i in enumerate(prob.dyn_est):
        t_map[i, c] = 1.0
    t_map[5 : 5 + n_b, n_d : n_d + n_b] = np.eye(n_b)
    t_map[8 : 8 + n_p, n_d + n_b : n_d + n_b + n_p] = np.eye(n_p)
    t_map[-2, -2] = 1.0
    t_map[-1, -2], t_map[-1, -1] = -1.0 / span, 1.0 / span
    g_cov = t_map @ g_block @ t_map.T
    ratio, success = _arc_quality(prob, ev)
    chi2 = chi2_quantile(st.chi2_probability, max(dof, 1))
    return SmootherSolution(
        t_ref_gps_s=d.t_ref_gps_s,
        eci_epoch_gps_s=d.eci_epoch_gps_s,
        knot_t_gps_s=d.t_ref_gps_s + prob.grid.knot_t,
        q=quat.same_hemisphere(x.q),
        omega_rad_s=x.omega,
        covariance=knot_blocks[:, :6, :6].copy(),
        line_bias_m=x.bias,
        line_bias_sigma_m=np.sqrt(knot_blocks[:, 6, 6]),
        global_names=tuple(names),
        global_values=values,
        global_covariance=0.5 * (g_cov + g_cov.T),
        inertia_kg_m2=prob.inertia(x.dyn),
        pattern_degree=st.pattern_degree if n_p else 0,
        pattern_coefficients_m=x.pattern,
        arcs=ArcQuality(d.arc_id, d.prn, ev.integers, ev.residual_m, ratio, success, ~prob.used),
        excluded_arcs=int(np.count_nonzero(~prob.used)),
        converged=converged,
        iterations=iterations,
        cost=cost,
        dof=dof,
        chi2_threshold=chi2,
        status_reason=reason,
        knot_dynamics_cross_covariance=cross[:, :6, :],
        acceleration_psd_rad2_s3=prob.q_a,
        nominal_inertia_kg_m2=dynamics.validate_inertia(st.inertia_kg_m2),
        dynamics_estimated=tuple(DYNAMICS_NAMES[i] for i in prob.dyn_est),
        knot_spacing_s=st.knot_spacing_s,
        node_spacing_s=st.node_spacing_s,
        max_step_s=st.max_step_s,
        dissipation_coefficient_kg_m2_s=st.dissipation_coefficient_kg_m2_s,
    )


def smooth(data: SmootherData, initial: Sequence[InitialState], settings: SmootherSettings) -> SmootherSolution:
    """Solve the whole flight (module docstring).

    Args:
        data: every arc of the flight (or of the lag window), one measurement each.
        initial: converged batch states (at least one), any order; their signs need not agree:
            each knot starts from the nearest one, propagated with the nominal inertia.
        settings: knowledge and tuning.

    Raises:
        SmootherError: no data, no initial state, fewer measurements than unknowns, or normal
            equations that are not positive definite (the arcs do not determine the state: one
            line naming the first undetermined unknown, :meth:`_Problem.undetermined`).
    """
    if data.n_arcs == 0 or not initial:
        raise SmootherError("smoother: needs at least one arc and one initial (batch) state")
    prob = _Problem(data, settings, _knot_times(data, settings))
    if data.n_arcs <= N_KNOT + prob.dyn_est.size + prob.n_linear:
        raise SmootherError(f"smoother: {data.n_arcs} arcs are too few for the unknowns")
    try:
        return _smooth(prob, initial)
    except solver.NotPositiveDefiniteError as exc:
        raise SmootherError(prob.undetermined(exc)) from None


def _smooth(prob: _Problem, initial: Sequence[InitialState]) -> SmootherSolution:
    """:func:`smooth` after its checks."""
    settings = prob.settings
    x = _initial_state(prob, initial)
    q_a = acceleration_psd(settings, x.omega)
    # Stop when a full Gauss-Newton step could gain, or the step taken did gain, less than
    # DECREMENT_TOLERANCE_CHI2 (the relative cost_tolerance scaled by the number of arcs ~ the cost).
    lm = solver.LMSettings(max_iterations=settings.max_iterations, decrement_tolerance=DECREMENT_TOLERANCE_CHI2,
                           cost_tolerance=DECREMENT_TOLERANCE_CHI2 / (1.0 + prob.data.n_arcs))
    threshold = chi2_quantile(settings.outlier_probability, 1)
    iterations = 0
    result: solver.LMResult[_State] | None = None
    # Continuation: the batches' knots disagree by far more than a stiff process noise allows, so
    # the defects are first weighted loosely (the knots fit their own data) and tightened by
    # CONTINUATION_FACTOR per solve down to q_a; each outlier round starts again one step looser
    # than q_a from the last solution (without the arcs it excluded, the stiff solve alone
    # crawls: its Gauss-Newton steps overshoot in the weakly determined dynamics globals).
    n_loose = max(0, math.ceil(math.log(CONTINUATION_START_RAD2_S3 / q_a) / math.log(CONTINUATION_FACTOR)))
    schedule = [q_a * CONTINUATION_FACTOR**m for m in range(n_loose, -1, -1)]
    for round_ in range(settings.max_outlier_rounds + 1):
        for q_stage in schedule if round_ == 0 else schedule[-2:]:
            prob.set_process_noise(x, q_stage)
            result = solver.levenberg_marquardt(prob.linearize_normal, prob.retract, x, lm, prob.linear_solve)
            x, iterations = result.x, iterations + result.iterations
        ev = prob.evaluate(x, jacobian=False)[1]
        bad = prob.used & ((ev.residual_m / prob.sigma) ** 2 > threshold)
        if not bad.any() or round_ == settings.max_outlier_rounds:
            break
        prob.used &= ~bad
    assert result is not None
    lin, ev = prob.evaluate(x)
    return _solution(prob, x, lin, ev, iterations, result.converged, "" if result.converged else result.reason, True)


SAMPLE_NODE_SPACING_S = 0.02
"""Node spacing of :func:`sample`'s propagation: the advance error is then below 2e-6 rad."""


def _gap_noise(q_a: float, off_s: Array) -> Array:
    """Process noise over a gap ``o`` from a knot, (T, 6, 6): ``q_a [[|o|^3/3, sgn(o) o^2/2],
    [sgn(o) o^2/2, |o|]]`` per axis (the body's rotation over half a knot interval neglected)."""
    a = np.abs(off_s)
    blk = q_a * np.stack([np.stack([a**3 / 3.0, np.sign(off_s) * a**2 / 2.0], -1),
                          np.stack([np.sign(off_s) * a**2 / 2.0, a], -1)], -2)  # (T, 2, 2)
    return np.einsum("tab,ij->taibj", blk, np.eye(3)).reshape(-1, 6, 6)


def sample(solution: SmootherSolution, t_gps_s: Array) -> StreamSamples:
    """The continuous stream at ``t_gps_s`` (inside or near the knot span): each time propagated
    from its nearest knot with the estimated inertia, covariance ``Phi P_k Phi^T`` plus the
    dynamics globals' part (``Phi_g``, forward differences) plus the gap's process noise."""
    sol = solution
    t = np.asarray(t_gps_s, dtype=float).reshape(-1)
    # a finer grid than the solve's: the advance from the nearest node errs by ~|omega_dot| dt^2 / 2
    settings = SmootherSettings(inertia_kg_m2=sol.nominal_inertia_kg_m2, knot_spacing_s=sol.knot_spacing_s,
                                node_spacing_s=min(sol.node_spacing_s, SAMPLE_NODE_SPACING_S), max_step_s=sol.max_step_s)
    grid = _KnotGrid(sol.knot_t_gps_s - sol.t_ref_gps_s, settings)
    k, node, dt, off = grid.locate(t - sol.t_ref_gps_s)
    frame = _InertiaFrame.of(sol.nominal_inertia_kg_m2)
    dyn = frame.params_of(sol.inertia_kg_m2)
    names = sol.dynamics_estimated
    est = np.array([DYNAMICS_NAMES.index(n) for n in names], dtype=np.int64)
    prop, sens = _propagate_knots(grid, sol.omega_rad_s, frame, dyn, est, sol.dissipation_coefficient_kg_m2_s)
    flat = _flat(prop)
    p, phi_tt, phi_tw = dynamics.advance(flat, node, dt)
    w_node = flat.omega_rad_s[node]
    w = w_node + dt[:, None] * _omega_dot(w_node, sol.inertia_kg_m2, sol.dissipation_coefficient_kg_m2_s)
    phi = np.zeros((t.size, 6, 6))
    phi[:, :3, :3], phi[:, :3, 3:], phi[:, 3:, 3:] = phi_tt, phi_tw, flat.phi_omega_omega[node]
    cov = phi @ sol.covariance[k] @ np.swapaxes(phi, 1, 2)
    if names:
        phi_g = sens.reshape(-1, 6, est.size)[node]
        gi = [sol.global_names.index(n) for n in names]
        p_g = sol.global_covariance[np.ix_(gi, gi)]
        c_kg = phi @ sol.knot_dynamics_cross_covariance[k] @ np.swapaxes(phi_g, 1, 2)
        cov = cov + c_kg + np.swapaxes(c_kg, 1, 2) + phi_g @ p_g @ np.swapaxes(phi_g, 1, 2)
    cov = cov + _gap_noise(sol.acceleration_psd_rad2_s3, off)
    q = quat.multiply(sol.q[k], p)
    return StreamSamples(t, quat.same_hemisphere(quat.normalize(q)), w, 0.5 * (cov + np.swapaxes(cov, 1, 2)))


def cramer_rao_bound(
    data: SmootherData,
    settings: SmootherSettings,
    t_truth_gps_s: Array,
    q_truth: Array,
    omega_truth_rad_s: Array,
    line_bias_m: float,
    inertia_kg_m2: Array | None = None,
) -> SmootherSolution:
    """The smoother's information matrix evaluated at given (true) states: the CRB.

    The truth histories (T,) are interpolated to the knots (slerp, linear); the globals are
    taken at ``inertia_kg_m2`` (the true tensor when known, else the nominal) and a zero pattern;
    the integers are the true ones (rounding at the truth), every arc used. The process noise is
    that of :func:`smooth` (from the knowledge at the true rates). The returned solution holds
    the truth at the knots and the inverse information as its covariance (``iterations = 0``,
    no a-posteriori variance factor); :func:`sample` gives the bound at any time.
    """
    prob = _Problem(data, settings, _knot_times(data, settings))
    t_rel = np.asarray(t_truth_gps_s, dtype=float) - data.t_ref_gps_s
    knot_t = prob.grid.knot_t
    q = quat.slerp_history(t_rel, quat.same_hemisphere(np.asarray(q_truth, dtype=float)), knot_t)
    w = np.stack([np.interp(knot_t, t_rel, np.asarray(omega_truth_rad_s)[:, i]) for i in range(3)], -1)
    dyn = prob.frame.params_of(inertia_kg_m2) if inertia_kg_m2 is not None else prob.dyn_prior.copy()
    x = _State(q, w, np.full(knot_t.size, float(line_bias_m)), dyn, np.zeros(prob.n_pattern), np.zeros(3))
    prob.set_process_noise(x, acceleration_psd(settings, w))
    lin, ev = prob.evaluate(x)
    try:
        return _solution(prob, x, lin, ev, 0, True, "Cramér-Rao bound at the given states", False)
    except solver.NotPositiveDefiniteError as exc:
        raise SmootherError(prob.undetermined(exc)) from None
