"""The flight-long attitude smoother (issue 13): one continuous solution over the whole flight.

Where the paper (Section IV) solves independent 6 s batches, this solves one least-squares
problem over every single difference of the flight, by **multiple shooting**:

* **Knots** every ``knot_spacing_s`` (uniform from the first measurement, the last at or after
  the last one). Knot ``k`` holds the attitude ``q_k`` (multiplicative body-frame error
  ``dtheta_k``, as :mod:`.quaternion`), the body rate ``omega_k`` and the line bias ``b_k``.
* **Measurements**, Eq. (9) plus the pattern: each arc's one measurement (reduced as the batch
  does, :data:`spin_att_nodes.pipeline.attitude.ARC_REDUCTIONS`) at time ``t`` is predicted
  from its *nearest* knot by the torque-free propagation of Eqs. (10)-(12)
  (:func:`.dynamics.propagate_two_sided`, sensitivities ``Phi_tt``, ``Phi_tw``):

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
    line of sight (:mod:`.pattern`); prior: each coefficient ``pattern_sigma_m / sqrt(n)`` so the
    prior RMS of the whole pattern over the sky is ``pattern_sigma_m``. **Degree 0** is the line
    bias; **degree 1** is ``c . u``, exactly a baseline error ``db . u``, which the attitude and
    the baseline take up: it is left out (no prior tie-down);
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
* **Covariance** from the information matrix at the solution: per-knot 6x6 of
  ``(dtheta_k, domega_k)``, the globals' covariance, and their cross terms (chunked sparse
  solves, never the whole inverse). :func:`sample` propagates it from the nearest knot.
* **Cramér-Rao bound** (:func:`cramer_rao_bound`): the same information at given (true)
  states, integers known: the smoother's floor.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.attitude import dynamics

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

N_KNOT = 7
"""Unknowns per knot: dtheta (3, body, rad), domega (3, body, rad/s), line bias (1, m)."""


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
    node_spacing_s: float = 0.05
    """Propagation grid around each knot; a measurement is advanced from its nearest node
    (:func:`.dynamics.advance`, error ~ |omega_dot| (node/2)^2 / 2), s."""
    max_step_s: float = dynamics.DEFAULT_MAX_STEP_S
    dissipation_coefficient_kg_m2_s: float = 0.0
    """Nominal boom dissipation ``c`` (rigid_body section): sets the process noise (:func:`acceleration_psd`)."""
    extra_acceleration_psd_rad2_s3: float = 0.0
    """Further white angular acceleration density per body axis (other unmodelled torques), rad^2/s^3."""
    line_bias_rw_psd_m2_s: float = 5.0e-8
    """Random-walk density of the line bias, m^2/s (a few hundredths of a cycle in ten minutes)."""
    pattern_degree: int = 4
    """L: harmonics of degrees 2..L (< 2: no pattern)."""
    pattern_sigma_m: float = 0.0
    """Prior RMS of the differential pattern over the sky (knowledge ``phase_pattern_sigma_m``);
    0: no pattern estimated."""
    phase_model_sigma_m: float = 0.0
    """White model error per arc added to ``sigma_m`` in quadrature (knowledge), m."""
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

    def __post_init__(self) -> None:
        checks = [
            ("knot_spacing_s", 0.2 <= self.knot_spacing_s <= 30.0, "in [0.2, 30]"),
            ("node_spacing_s", 0.0 < self.node_spacing_s <= self.knot_spacing_s / 2.0, "in (0, knot_spacing_s / 2]"),
            ("inertia_sigma_fraction", 0.0 <= self.inertia_sigma_fraction < 0.5, "in [0, 0.5)"),
            ("principal_axis_sigma_rad", 0.0 <= self.principal_axis_sigma_rad < 0.2, "in [0, 0.2)"),
            ("dissipation_coefficient_kg_m2_s", self.dissipation_coefficient_kg_m2_s >= 0.0, ">= 0"),
            ("extra_acceleration_psd_rad2_s3", self.extra_acceleration_psd_rad2_s3 >= 0.0, ">= 0"),
            ("line_bias_rw_psd_m2_s", self.line_bias_rw_psd_m2_s > 0.0, "> 0"),
            ("pattern_sigma_m", self.pattern_sigma_m >= 0.0, ">= 0"),
            ("phase_model_sigma_m", self.phase_model_sigma_m >= 0.0, ">= 0"),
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
    """Names of the global parameters, e.g. ``inertia_ratio_x``, ``inertia_ratio_y``,
    ``axis_misalignment_x_rad`` .. ``_z_rad``, ``pattern_l2_m-2`` .., then the derived
    ``line_bias_m`` (first knot) and ``line_bias_drift_m_s`` (mean over the flight)."""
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


def acceleration_psd(settings: SmootherSettings, omega_rad_s: Array) -> float:
    """White angular-acceleration density per body axis ``q_a``, rad^2/s^3 (module docstring).

    The nominal dissipation torque ``tau = -c omega_perp`` (``omega_perp``: omega's part normal
    to ``h = J omega``) gives an angular acceleration of RMS ``a = c |omega_perp| / J_t``
    (``J_t``: the mean transverse moment) over the given (initial) rates; over one knot
    interval ``s`` it changes the rate by ``a s``, which a random walk of density
    ``q = a^2 s`` matches. Plus ``extra_acceleration_psd_rad2_s3``.
    """
    raise NotImplementedError("smoother-core: in progress (see /work/wt/SMOOTHER_API.md)")


def smooth(data: SmootherData, initial: Sequence[InitialState], settings: SmootherSettings) -> SmootherSolution:
    """Solve the whole flight (module docstring).

    Args:
        data: every arc of the flight (or of the lag window), one measurement each.
        initial: converged batch states (at least one), any order; their signs are made
            consistent and the knots are started from the nearest one by propagation.
        settings: knowledge and tuning.

    Raises:
        SmootherError: no data, no initial state, or fewer measurements than unknowns.
    """
    raise NotImplementedError("smoother-core: in progress (see /work/wt/SMOOTHER_API.md)")


def sample(solution: SmootherSolution, t_gps_s: Array) -> StreamSamples:
    """The continuous stream at ``t_gps_s`` (any order inside or near the knot span): each time
    propagated from its nearest knot with the estimated inertia, covariance
    ``Phi P_k Phi^T`` (with the dynamics globals' part) ``+ Q(t - t_k)``."""
    raise NotImplementedError("smoother-core: in progress (see /work/wt/SMOOTHER_API.md)")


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
    the integers are the true ones (rounding at the truth). The returned solution holds the
    truth at the knots and the inverse information as its covariance (``iterations = 0``);
    :func:`sample` gives the bound at any time.
    """
    raise NotImplementedError("smoother-core: in progress (see /work/wt/SMOOTHER_API.md)")
