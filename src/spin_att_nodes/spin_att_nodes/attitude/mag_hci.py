"""Attitude from the magnetometer and the horizon crossing indicator (HCI): models and batch.

The paper checks its GPS attitude against an independent magnetometer + HCI solution; this
module is that solution, built on the same torque-free dynamics (Eqs. 10-12,
:mod:`.dynamics`) and the same state (q0, omega0 at the batch epoch t0).

**Measurement models** are pluggable: a model holds its measurement times ``t_rel_s`` and
returns, for candidates ``q0`` (K, 4) and a propagation on a time grid, its *whitened*
residual ``r`` (K, R) and the whitened Jacobian of its prediction ``J`` (K, R, 6) with respect
to the body-frame errors ``(dtheta0, domega0)`` (``q0 <- q0 (x) exp(dtheta0/2)``), with any
nuisance parameter already eliminated. So ``r(x + dx) ~ r - J dx``, the Gauss-Newton
information is ``J^T J`` and the cost ``r^T r``; a batch is a sum of models. The same models
feed the GPS batch as extra rows (:func:`spin_att_nodes.attitude.batch.solve_batch`,
``models=``), which is the joint GPS + magnetometer + HCI solution.

* :class:`MagModel`: ``b_body = A(q(t)) B_eci(r, t) + bias + w`` (white ``w`` of
  ``noise_sigma_t[i]`` per axis). The body-frame bias is constant and linear, so it is
  eliminated in closed form with its prior ``N(0, bias_sigma_t^2 I)`` (variable projection):
  with ``w_i = 1/s_i^2`` the bias estimate is ``sum_i w_i (z_i - h_i) / (sum_i w_i + 1/s_b^2)``,
  and the rows are ``(z_i - h_i - bias) / s_i`` plus the prior rows ``-bias / s_b``.
  ``dh/ddtheta(t) = [b_body x]`` (a body-frame rotation ``dtheta`` turns ``b`` into
  ``b + b x dtheta``), chained through ``Phi_tt`` and ``Phi_tw``.
* :class:`HciModel`: at each measured crossing time the boresight's nadir angle equals the
  Earth's angular radius (:mod:`spin_att_nodes.earth.horizon`): ``g(t_k) = alpha - rho = 0``.
  The residual is expressed in time, ``-g / |g_dot|`` over the timing sigma, with
  ``d alpha / d dtheta = (n_body x u_body)^T / sin(alpha)`` and ``g_dot = (d alpha / d dtheta)
  . omega`` (the spin moves the boresight; the nadir direction and rho change ~1e4 times
  slower). ``|g_dot|`` is floored at ``min_rate_rad_s`` (grazing crossings carry little).

**Estimator** (:func:`solve_mag_hci`): random q0 uniform on SO(3) at the nominal spin are
screened by cost (one shared propagation) and the best ``lm_starts`` enter a lock-step
Levenberg-Marquardt (Marquardt's diagonal scaling; the one LM core, :func:`.solver.lock_step_lm`
with :class:`.solver.Marquardt`, and the GPS batch's multiplicative step). The magnetometer fixes every direction but
the rotation about the field line, where the few HCI rows leave several local minima, so the
best of them is turned about the mean field direction to ``field_rotation_starts`` evenly
spaced angles at the nominal spin, ranked by cost (one shared propagation), and the cheapest
turn in each of ``lm_starts`` equal sectors of angle is iterated again (a start with a wrong
rate favours turns near itself, so the sectors keep the search spread); the lowest minimum
wins. Crossings whose time
residual exceeds ``outlier_sigma`` or whose predicted edge direction (space -> Earth means
``g_dot < 0``) disagrees with the measured one are dropped one at a time, worst first, and the
batch re-solved (spurious pulses), never below ``min_crossings``; at the end every dropped
crossing consistent with the final solution is taken back (one dropped while an outlier
still pulled the solution). The 6x6 covariance is the
inverse information with the bias marginalised (and the consider terms below). Converged = chi-square consistent cost
(``chi2_probability``) and at least ``min_crossings`` crossings (without them the rotation
about the field line is unobservable from the magnetometer).

**Consider covariance** (:mod:`.consider`): what the batch takes as known but the flight team
knows only to a 1-sigma (:class:`ConsiderSigmas`, from the scenario's knowledge section) is added
to the covariance as ``sum_p dx_p dx_p^T``: the inertia tensor's elements, a constant field error
beyond IGRF per eci axis, the magnetometer's scale factors, non-orthogonality, misalignment and
soft iron (each term of ``C - I``, acting on the predicted body field), its time tag, the HCI
boresight (two tilts), the horizon altitude (a common shift, and its variation with the tangent
point: ``a cos(az) + b sin(az)`` of each crossing's azimuth ``az``, which moves the two edges of a
turn differently) and the HCI timing bias. Each ``dx_p`` comes from the residual change of the
perturbed model at the solution. Before them, the covariance is scaled by the a-posteriori
variance factor ``cost / dof`` where that exceeds 1 (as the GPS batch's): the noise levels are
known only to a factor.

The epoch may lie inside the batch (:func:`.dynamics.propagate_two_sided`): with unmodelled torques the
torque-free fit is best in the middle of the window, which is where the mag/HCI stage puts it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import NamedTuple, Protocol, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes import aot
from spin_att_nodes.attitude import dynamics, solver
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude.batch import chi2_quantile, retract
from spin_att_nodes.attitude.consider import consider_covariance, inertia_perturbations
from spin_att_nodes.attitude.dynamics import propagate_two_sided
from spin_att_nodes.earth.horizon import azimuth_rad, earth_angular_radius_rad
from spin_att_nodes.earth.magfield import field_eci_t
from spin_att_nodes.gnss.frames import ecef_to_eci
from spin_att_nodes.gnss.receiver_path import ReceiverPath

mag_hci_kernels = aot.kernels("spin_att_nodes.attitude.mag_hci_kernels")
"""The compiled loops of :mod:`.attitude.mag_hci_kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

Array = NDArray[np.float64]
N_STATE = 6


class MagHciError(ValueError):
    """Inconsistent magnetometer / HCI data or settings."""


class MeasurementModel(Protocol):
    """A pluggable batch measurement model (see the module docstring)."""

    @property
    def t_rel_s(self) -> Array:
        """(N,) times (relative to the batch epoch) at which the model needs the state."""
        ...

    @property
    def n_rows(self) -> int:
        """Whitened rows contributed (for the degrees of freedom), after nuisance elimination."""
        ...

    @property
    def n_nuisance(self) -> int:
        """Nuisance parameters eliminated inside the model (for the degrees of freedom)."""
        ...

    def residual(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> Array:
        """The whitened residual of :meth:`whitened` alone (K, R), without the Jacobian (where
        only costs are needed: the screening of many starts, the consider terms)."""
        ...

    def whitened(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> tuple[Array, Array]:
        """Whitened residual (K, R) and prediction Jacobian (K, R, 6) for candidates q0 (K, 4).

        ``prop`` has leading axis K (or 1, shared by all candidates); ``time_index`` maps the
        model's ``t_rel_s`` into ``prop.t_s``.
        """
        ...


def _attitude_at(q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> Array:
    """``q(t) = q0 (x) p(t)`` (Eq. 12) at the model's times, (K, N, 4)."""
    return quat.multiply(q0[:, None, :], prop.p[:, time_index])


def _c(a: ArrayLike) -> Array:
    """A writable C-contiguous float64 copy (one array type for the compiled kernels)."""
    return np.array(a, dtype=np.float64, order="C")


class MagRows(NamedTuple):
    """:func:`.mag_hci_kernels.mag_rows`' outputs."""

    residual: Array
    jacobian: Array | None
    predicted_body_t: Array
    bias_body_t: Array


class LimbRows(NamedTuple):
    """:func:`.mag_hci_kernels.hci_rows`' outputs."""

    g_rad: Array
    dg_dtheta: Array
    g_dot_rad_s: Array
    residual: Array
    jacobian: Array | None


@dataclass(frozen=True)
class MagModel:
    """Magnetometer rows: ``b_body = A(q) B_eci + bias + w`` with the bias eliminated."""

    t_rel_s: Array
    """(M,) sample times relative to the epoch, s."""
    field_body_t: Array
    """(M, 3) measured field, body, tesla."""
    field_eci_t: Array
    """(M, 3) reference (IGRF) field at the rocket, eci, tesla."""
    noise_sigma_t: Array
    """(M,) white-noise 1-sigma per axis of each sample, tesla."""
    bias_sigma_t: float
    """Prior 1-sigma of the constant body-frame bias per axis, tesla (0: no bias)."""

    def __post_init__(self) -> None:
        m = self.t_rel_s.shape[0]
        shapes = (self.t_rel_s.shape, self.field_body_t.shape, self.field_eci_t.shape, self.noise_sigma_t.shape)
        if shapes != ((m,), (m, 3), (m, 3), (m,)):
            raise MagHciError(f"magnetometer data: inconsistent shapes for {m} samples")
        if not (np.all(np.isfinite(self.field_body_t)) and np.all(np.isfinite(self.field_eci_t))):
            raise MagHciError("magnetometer data: non-finite field")
        if not (np.all(self.noise_sigma_t > 0.0) and self.bias_sigma_t >= 0.0):
            raise MagHciError("magnetometer data: noise_sigma_t must be > 0 and bias_sigma_t >= 0")

    @property
    def n_rows(self) -> int:
        return 3 * self.t_rel_s.size + (3 if self.bias_sigma_t > 0.0 else 0)

    @property
    def n_nuisance(self) -> int:
        return 3 if self.bias_sigma_t > 0.0 else 0

    def predict_body_t(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> Array:
        """``A(q(t)) B_eci(t)`` without the bias, (K, M, 3)."""
        return self.rows(q0, prop, time_index, jacobian=False).predicted_body_t

    def bias_body_t(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> Array:
        """The eliminated bias estimate per candidate, (K, 3), tesla."""
        return self.rows(q0, prop, time_index, jacobian=False).bias_body_t

    @cached_property
    def _data(self) -> tuple[Array, Array, Array, Array]:
        """The kernel's inputs: measured and reference field, sigmas and the bias gain
        ``c_i = w_i / (sum_j w_j + w_b)`` with ``w = 1/sigma^2`` (bias = sum_i c_i (z_i - h_i); 0
        without a bias)."""
        w_n = self.noise_sigma_t**-2
        gain = np.zeros(self.t_rel_s.size) if self.bias_sigma_t == 0.0 else w_n / (w_n.sum() + self.bias_sigma_t**-2)
        return _c(self.field_body_t), _c(self.field_eci_t), _c(self.noise_sigma_t), _c(gain)

    def whitened(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> tuple[Array, Array]:
        rows = self.rows(q0, prop, time_index, jacobian=True)
        assert rows.jacobian is not None
        return rows.residual, rows.jacobian

    def residual(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> Array:
        return self.rows(q0, prop, time_index, jacobian=False).residual

    def rows(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64], jacobian: bool) -> MagRows:
        """Prediction, bias and whitened rows of candidates ``q0`` (:func:`.mag_hci_kernels.mag_rows`)."""
        k, m = q0.shape[0], self.t_rel_s.size
        out = MagRows(np.empty((k, self.n_rows)), np.empty((k, self.n_rows, N_STATE)) if jacobian else None,
                      np.empty((k, m, 3)), np.empty((k, 3)))
        mag_hci_kernels.mag_rows(_c(q0), prop.phi_theta_theta, prop.phi_theta_omega, time_index, *self._data,
                                 float(self.bias_sigma_t), out.residual,
                                 np.empty((0, 0, N_STATE)) if out.jacobian is None else out.jacobian,
                                 out.predicted_body_t, out.bias_body_t)
        return out


EDGE_SPACE_TO_EARTH = 0
EDGE_EARTH_TO_SPACE = 1


@dataclass(frozen=True)
class HciModel:
    """HCI rows: the boresight's nadir angle equals the Earth's angular radius at each crossing."""

    t_rel_s: Array
    """(H,) measured crossing times relative to the epoch, s."""
    boresight_body: Array
    """(H, 3) unit boresight of the sensor of each crossing, body."""
    position_eci_m: Array
    """(H, 3) rocket position at each crossing, eci, m."""
    edge: NDArray[np.int64]
    """(H,) EDGE_SPACE_TO_EARTH or EDGE_EARTH_TO_SPACE."""
    timing_sigma_s: Array
    """(H,) 1-sigma of each crossing time, s."""
    horizon_altitude_m: float
    """Height of the sensed horizon above the ellipsoid, m."""
    min_rate_rad_s: float = 0.05
    """Floor of |d(nadir angle)/dt| in the time conversion, rad/s."""
    horizon_offset_m: Array | None = None
    """(H,) change of the horizon altitude at each crossing (the consider terms of its variation
    with the tangent point, :func:`model_variants`), m; None: none."""

    def __post_init__(self) -> None:
        h = self.t_rel_s.shape[0]
        shapes = (self.t_rel_s.shape, self.boresight_body.shape, self.position_eci_m.shape, self.edge.shape, self.timing_sigma_s.shape)
        if shapes != ((h,), (h, 3), (h, 3), (h,), (h,)):
            raise MagHciError(f"HCI data: inconsistent shapes {shapes} for {h} crossings")
        if not (np.all(np.isfinite(self.position_eci_m)) and np.all(self.timing_sigma_s > 0.0)):
            raise MagHciError("HCI data: non-finite position or non-positive timing sigma")

    @property
    def n_rows(self) -> int:
        return int(self.t_rel_s.size)

    @property
    def n_nuisance(self) -> int:
        return 0

    def subset(self, keep: NDArray[np.bool_]) -> HciModel:
        """The model with only the crossings where ``keep`` is true."""
        return replace(
            self, t_rel_s=self.t_rel_s[keep], boresight_body=self.boresight_body[keep],
            position_eci_m=self.position_eci_m[keep], edge=self.edge[keep], timing_sigma_s=self.timing_sigma_s[keep],
            horizon_offset_m=None if self.horizon_offset_m is None else self.horizon_offset_m[keep],
        )

    @cached_property
    def _geometry(self) -> tuple[Array, Array, Array]:
        """What does not depend on the attitude: the unit nadir (eci) and boresight (body) per
        crossing and the Earth's angular radius ``rho`` there."""
        r = self.position_eci_m
        altitude = self.horizon_altitude_m if self.horizon_offset_m is None else self.horizon_altitude_m + self.horizon_offset_m
        return (_c(-r / np.linalg.norm(r, axis=-1, keepdims=True)),
                _c(self.boresight_body / np.linalg.norm(self.boresight_body, axis=-1, keepdims=True)),
                _c(np.broadcast_to(earth_angular_radius_rad(r, altitude), self.t_rel_s.shape)))

    def limb(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> tuple[Array, Array, Array]:
        """``g = alpha - rho`` (K, H) rad, ``dg/ddtheta(t)`` (K, H, 3) and ``g_dot`` (K, H) rad/s."""
        rows = self.rows(q0, prop, time_index, jacobian=False)
        return rows.g_rad, rows.dg_dtheta, rows.g_dot_rad_s

    def rows(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64], jacobian: bool) -> LimbRows:
        """Limb function, its rate and the whitened time rows of candidates ``q0``
        (:func:`.mag_hci_kernels.hci_rows`)."""
        k, h = q0.shape[0], self.t_rel_s.size
        out = LimbRows(np.empty((k, h)), np.empty((k, h, 3)), np.empty((k, h)), np.empty((k, h)),
                       np.empty((k, h, N_STATE)) if jacobian else None)
        mag_hci_kernels.hci_rows(_c(q0), prop.phi_theta_theta, prop.phi_theta_omega, prop.omega_rad_s, time_index,
                                 *self._geometry, self._sigma, float(self.min_rate_rad_s), out.g_rad, out.dg_dtheta,
                                 out.g_dot_rad_s, out.residual,
                                 np.empty((0, 0, N_STATE)) if out.jacobian is None else out.jacobian)
        return out

    @cached_property
    def _sigma(self) -> Array:
        return _c(self.timing_sigma_s)

    def whitened(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> tuple[Array, Array]:
        rows = self.rows(q0, prop, time_index, jacobian=True)
        assert rows.jacobian is not None
        return rows.residual, rows.jacobian

    def residual(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> Array:
        return self.rows(q0, prop, time_index, jacobian=False).residual

    def edge_consistent(self, q0: Array, prop: dynamics.Propagation, time_index: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(K, H) true where the predicted crossing direction matches the measured edge."""
        _, _, g_dot = self.limb(q0, prop, time_index)
        return np.where(self.edge == EDGE_SPACE_TO_EARTH, g_dot < 0.0, g_dot > 0.0)


@dataclass(frozen=True)
class ConsiderSigmas:
    """1-sigma of what the mag/HCI batch takes as known (module docstring); 0 leaves a term out."""

    inertia_fraction: float = 0.0
    principal_axis_rad: float = 0.0
    field_model_t: float = 0.0
    mag_scale: float = 0.0
    mag_nonorthogonality_rad: float = 0.0
    mag_misalignment_rad: float = 0.0
    mag_soft_iron: float = 0.0
    mag_time_tag_s: float = 0.0
    hci_boresight_rad: float = 0.0
    hci_horizon_altitude_m: float = 0.0
    hci_horizon_variation_m: float = 0.0
    """Each of the amplitudes ``a, b`` of ``a cos(az) + b sin(az)``, the horizon altitude's variation
    with the azimuth ``az`` of the crossing (its tangent point), which a common shift misses: the
    two edges of a turn see the horizon at different azimuths."""
    hci_timing_bias_s: float = 0.0


@dataclass(frozen=True)
class MagHciSettings:
    """Mass properties, nominal spin and the search / acceptance tuning."""

    inertia_kg_m2: Array
    spin_period_s: float
    spin_axis_body: Array = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    max_step_s: float = dynamics.DEFAULT_MAX_STEP_S
    screen_starts: int = 512
    lm_starts: int = 3
    field_rotation_starts: int = 36
    max_iterations: int = 40
    chi2_probability: float = 0.999
    outlier_sigma: float = 5.0
    min_crossings: int = 2
    consider: ConsiderSigmas = field(default_factory=ConsiderSigmas)

    @property
    def nominal_omega_rad_s(self) -> Array:
        axis = np.asarray(self.spin_axis_body, dtype=float)
        return (2.0 * math.pi / self.spin_period_s) * axis / np.linalg.norm(axis)


@dataclass(frozen=True)
class MagHciSolution:
    """The accepted state at the epoch and its quality."""

    q0: Array
    omega0_rad_s: Array
    covariance: Array
    """(6, 6) of (dtheta0_body rad, domega0_body rad/s), bias marginalised."""
    mag_bias_body_t: Array
    """(3,) estimated magnetometer bias, body, tesla (zeros without a magnetometer model)."""
    cost: float
    chi2_threshold: float
    iterations: int
    restarts: int
    num_measurements: int
    crossings_used: int
    crossings_rejected: int
    converged: bool
    status_reason: str


def build_mag_model(
    t_rel_s: Array, field_body_t: Array, path: ReceiverPath, t_ref_gps_s: float, eci_epoch_gps_s: float,
    noise_sigma_t: float, bias_sigma_t: float, bin_s: float, model_sigma_t: float,
) -> MagModel:
    """Magnetometer rows of one batch (times ``t_rel_s`` after ``t_ref_gps_s``): samples averaged
    in ``bin_s`` bins, IGRF at the rocket (on the receiver's ``path``).

    Averaging ``n`` samples divides the white noise by ``sqrt(n)``; ``model_sigma_t`` is added in
    quadrature to every bin: the error of the model itself per bin (unmodelled torques such as
    boom dissipation over the batch, IGRF versus the real field, sensor scale and misalignment),
    which averaging does not reduce. At the nominal 0.3 Hz spin a 0.1 s bin shrinks the spinning
    transverse field by ``1 - (omega bin)^2 / 24 ~ 0.15 %`` and shifts nothing (the bin time is the
    mean sample time), far below the averaged noise.
    """
    ok = np.all(np.isfinite(field_body_t), axis=1)
    t_rel_s, field_body_t = t_rel_s[ok], field_body_t[ok]
    bins, inverse, counts = np.unique(np.floor(t_rel_s / bin_s), return_inverse=True, return_counts=True)
    # (bincount with weights is float64; numpy's stubs type it as integer counts)
    t_bin = np.bincount(inverse, weights=t_rel_s, minlength=bins.size) / counts
    b_bin = cast(Array, np.stack([np.bincount(inverse, weights=field_body_t[:, i], minlength=bins.size) for i in range(3)], -1))
    b_bin /= counts[:, None]
    b_eci = (
        field_eci_t(path.position_ecef_m_at(t_ref_gps_s + t_bin), t_ref_gps_s + t_bin, eci_epoch_gps_s)
        if t_bin.size else np.zeros((0, 3))
    )
    return MagModel(t_bin, b_bin, b_eci, np.sqrt(noise_sigma_t**2 / counts + model_sigma_t**2), bias_sigma_t)


def build_hci_model(
    t_rel_s: Array, boresight_body: Array, edge: NDArray[np.int64], timing_sigma_s: Array,
    path: ReceiverPath, t_ref_gps_s: float, eci_epoch_gps_s: float, horizon_altitude_m: float, min_rate_rad_s: float,
) -> HciModel:
    """HCI rows of one batch (times ``t_rel_s`` after ``t_ref_gps_s``): the rocket's eci position
    at each crossing, on the receiver's ``path``."""
    r_eci = ecef_to_eci(path.position_ecef_m_at(t_ref_gps_s + t_rel_s), t_ref_gps_s + t_rel_s, eci_epoch_gps_s)
    return HciModel(t_rel_s, boresight_body, r_eci.reshape(-1, 3), edge, timing_sigma_s, horizon_altitude_m, min_rate_rad_s)


class _Stack:
    """The models of one batch on a shared time grid."""

    def __init__(self, models: list[MeasurementModel], settings: MagHciSettings, grid: _Stack | None = None) -> None:
        """``grid``: a stack whose models have the same times, whose grid is taken over."""
        self.models = models
        self.settings = settings
        self.t_unique: Array
        self.index: list[NDArray[np.int64]]
        self._last: tuple[bytes, dynamics.Propagation] | None = None
        if grid is not None:
            self.t_unique, self.index = grid.t_unique, grid.index
            return
        times = [np.asarray(m.t_rel_s, dtype=float) for m in models]
        t_all = np.concatenate(times)
        # RK4 nodes: the measurement times themselves (0.1 s apart for the magnetometer bins)
        # plus fillers wherever a gap exceeds max_step_s, instead of a uniform grid on top:
        # np.linspace(a, b, n)[1:-1] with n = ceil((b - a) / max_step_s) + 1, for every gap at once.
        nodes = np.unique(np.append(t_all, 0.0))
        gap = np.diff(nodes)
        big = np.flatnonzero(gap > settings.max_step_s)
        n = np.ceil(gap[big] / settings.max_step_s).astype(np.int64) + 1
        step = gap[big] / (n - 1)
        of = np.repeat(np.arange(big.size), n - 2)
        i = np.arange(of.size) - np.repeat(np.cumsum(n - 2) - (n - 2), n - 2) + 1
        fill = i.astype(float) * step[of] + nodes[big][of]
        self.t_unique = np.unique(np.concatenate([nodes, fill]))
        inverse = np.searchsorted(self.t_unique, t_all)
        bounds = np.cumsum([0] + [t.size for t in times])
        self.index = [inverse[bounds[i] : bounds[i + 1]] for i in range(len(models))]

    def propagate(self, omega0: Array) -> dynamics.Propagation:
        """The propagation of candidate rates ``omega0`` (K, 3) on the grid; the last one is kept
        (the screening and the turns about the field share the nominal spin's, the outlier scores
        and the covariance the solution's)."""
        key = np.ascontiguousarray(omega0, dtype=float).tobytes() + bytes(str(np.shape(omega0)), "ascii")
        if self._last is None or self._last[0] != key:
            # the node grid already bounds every step by max_step_s
            self._last = key, propagate_two_sided(omega0, self.t_unique, self.settings.inertia_kg_m2, math.inf)
        return self._last[1]

    def residual(self, q0: Array, prop: dynamics.Propagation) -> Array:
        """The stacked whitened residual of :meth:`evaluate` alone (K, R)."""
        parts = [m.residual(q0, prop, idx) for m, idx in zip(self.models, self.index, strict=True)]
        return np.concatenate([np.broadcast_to(p, (q0.shape[0], *p.shape[1:])) for p in parts], axis=1)

    def evaluate(self, q0: Array, prop: dynamics.Propagation) -> tuple[Array, Array]:
        """Stacked whitened residual (K, R) and Jacobian (K, R, 6)."""
        parts = [m.whitened(q0, prop, idx) for m, idx in zip(self.models, self.index, strict=True)]
        k = q0.shape[0]
        r = np.concatenate([np.broadcast_to(p[0], (k, *p[0].shape[1:])) for p in parts], axis=1)
        j = np.concatenate([np.broadcast_to(p[1], (k, *p[1].shape[1:])) for p in parts], axis=1)
        return r, j

    def linearize(self, x: tuple[Array, Array]) -> solver.GaussNewton:
        """The Gauss-Newton system of K states (q0, omega0) (Eq. 14 in normal form)."""
        return solver.GaussNewton.whitened(*self.evaluate(x[0], self.propagate(x[1])))

    @property
    def dof(self) -> int:
        return sum(m.n_rows - m.n_nuisance for m in self.models) - N_STATE


LM_DAMPING = solver.Marquardt(initial=1e-3)
"""Marquardt's relative damping, ``(N + lam diag(N)) dx = g`` (Eq. 15's soft constraints scaled
per unknown by its own information)."""
LM_DECREASE_REL = 1e-6
"""A kept step that lowers the cost by at most this times (1 + J) ends a start (1e-6 of
chi-square: converged)."""


def _lm(stack: _Stack, q0: Array, omega0: Array, max_iterations: int) -> tuple[Array, Array, Array, NDArray[np.int64]]:
    """Lock-step Levenberg-Marquardt for K starts on the one core (:func:`.solver.lock_step_lm`);
    returns (q0, omega0, cost, iterations)."""
    res = solver.lock_step_lm(stack.linearize, retract, (q0, omega0), LM_DAMPING,
                              solver.Stopping(max_iterations, LM_DECREASE_REL, "after"))
    return res.x[0], res.x[1], res.system.cost, res.iterations


def solve_mag_hci(
    mag: MagModel | None, hci: HciModel | None, settings: MagHciSettings, rng: np.random.Generator
) -> MagHciSolution:
    """Estimate (q0, omega0) of one batch from magnetometer and HCI rows (module docstring).

    Raises:
        MagHciError: neither model has data.
    """
    mag = mag if mag is not None and mag.t_rel_s.size else None
    hci = hci if hci is not None and hci.t_rel_s.size else None
    if mag is None and hci is None:
        raise MagHciError("mag/HCI batch: no magnetometer samples and no HCI crossings")
    models: list[MeasurementModel] = [m for m in (mag, hci) if m is not None]
    stack = _Stack(models, settings)
    if stack.dof < 1:
        raise MagHciError(f"mag/HCI batch: {stack.dof + N_STATE} rows cannot determine {N_STATE} unknowns")
    # Screening: uniform q0 at the nominal spin share one propagation.
    w_nom = settings.nominal_omega_rad_s
    q_s = quat.random_uniform(rng, settings.screen_starts)
    r_s = stack.residual(q_s, stack.propagate(w_nom[None]))
    order = np.argsort(np.einsum("kr,kr->k", r_s, r_s), kind="stable")[: settings.lm_starts]
    q0, w0, cost, iters = _lm(stack, q_s[order].copy(), np.tile(w_nom, (order.size, 1)), settings.max_iterations)
    best = int(np.argmin(cost))
    restarts = int(order.size)
    if mag is not None and hci is not None:
        # The magnetometer fixes all but the rotation about the field line: scan it.
        axis = mag.field_eci_t.mean(axis=0)
        angles = 2.0 * math.pi * np.arange(settings.field_rotation_starts) / settings.field_rotation_starts
        turns = quat.from_rotation_vector(angles[:, None] * (axis / np.linalg.norm(axis))[None])
        q_r = quat.normalize(quat.multiply(turns, q0[best][None]))
        r_r = stack.residual(q_r, stack.propagate(w_nom[None]))
        # the cheapest turn of each of lm_starts equal sectors (a wrong rate can favour one side)
        sectors = np.array_split(np.arange(angles.size), min(settings.lm_starts, angles.size))
        c_r = np.einsum("kr,kr->k", r_r, r_r)
        pick = np.array([sec[np.argmin(c_r[sec])] for sec in sectors])
        q0, w0, cost, iters = _lm(stack, q_r[pick], np.tile(w_nom, (pick.size, 1)), settings.max_iterations)
        best = int(np.argmin(cost))
        restarts += int(pick.size)
    q_b, w_b, it_b = q0[best : best + 1].copy(), w0[best : best + 1].copy(), int(iters[best])
    all_hci = hci
    rejected = 0
    while hci is not None and hci.t_rel_s.size > settings.min_crossings:
        score = _hci_scores(stack, hci, q_b, w_b)
        worst = int(np.argmax(score))
        if score[worst] <= settings.outlier_sigma:
            break
        hci = hci.subset(np.arange(hci.t_rel_s.size) != worst)
        rejected += 1
        stack = _Stack([m for m in (mag, hci) if m is not None], settings)
        q_b, w_b, _, i_b = _lm(stack, q_b, w_b, settings.max_iterations)
        it_b += int(i_b[0])
    if rejected and all_hci is not None and hci is not None:
        # a good crossing dropped while an outlier still pulled the solution comes back
        full = _Stack([m for m in (mag, all_hci) if m is not None], settings)
        keep = _hci_scores(full, all_hci, q_b, w_b) <= settings.outlier_sigma
        if keep.sum() > hci.t_rel_s.size:
            hci = all_hci.subset(keep)
            rejected = int((~keep).sum())
            stack = _Stack([m for m in (mag, hci) if m is not None], settings)
            q_b, w_b, _, i_b = _lm(stack, q_b, w_b, settings.max_iterations)
            it_b += int(i_b[0])
    return _finish(stack, mag, hci, q_b, w_b, it_b, restarts, rejected)


def _hci_scores(stack: _Stack, hci: HciModel, q_b: Array, w_b: Array) -> Array:
    """|time residual| in sigmas per crossing; infinite where the predicted edge is wrong."""
    prop = stack.propagate(w_b)
    r_h = hci.residual(q_b, prop, stack.index[-1])
    return np.where(hci.edge_consistent(q_b, prop, stack.index[-1])[0], np.abs(r_h[0]), np.inf)


def _calibration_terms(c: ConsiderSigmas) -> list[Array]:
    """Each term of the magnetometer's ``C - I`` at its 1-sigma: scale, non-orthogonality,
    misalignment (skew) and soft iron (symmetric)."""
    unit = np.eye(3)
    terms = [c.mag_scale * np.outer(unit[k], unit[k]) for k in range(3)]
    terms += [c.mag_nonorthogonality_rad * np.outer(unit[a], unit[b]) for a, b in ((1, 0), (2, 0), (2, 1))]
    terms += [c.mag_misalignment_rad * np.cross(np.eye(3), unit[k]) for k in range(3)]
    terms += [c.mag_soft_iron * (np.outer(unit[a], unit[b]) + np.outer(unit[b], unit[a])) / (1 + (a == b))
              for a in range(3) for b in range(a, 3)]
    return [t for t in terms if np.any(t)]


def model_variants(models: list[MeasurementModel], c: ConsiderSigmas, q_b: Array, prop: dynamics.Propagation,
                   index: list[NDArray[np.int64]]) -> list[list[MeasurementModel]]:
    """``models`` with one magnetometer or HCI consider term (module docstring) applied at a time,
    at the solution ``q_b`` (1, 4) propagated as ``prop`` (``index``: each model's time indices)."""
    variants: list[list[MeasurementModel]] = []

    def swap(old: MeasurementModel, new: MeasurementModel) -> None:
        variants.append([new if m is old else m for m in models])

    for model, idx in zip(models, index, strict=True):
        if isinstance(model, MagModel):
            b_pred = model.predict_body_t(q_b, prop, idx)[0]
            for k in range(3) if c.field_model_t > 0.0 else ():
                swap(model, replace(model, field_eci_t=model.field_eci_t + c.field_model_t * np.eye(3)[k]))
            for term in _calibration_terms(c):
                swap(model, replace(model, field_body_t=model.field_body_t + b_pred @ term.T))
            if c.mag_time_tag_s > 0.0:
                swap(model, replace(model, t_rel_s=model.t_rel_s + c.mag_time_tag_s))
        elif isinstance(model, HciModel):
            bore = model.boresight_body
            mean = bore.mean(axis=0) / np.linalg.norm(bore.mean(axis=0))
            tilt = np.cross(mean, [1.0, 0.0, 0.0] if abs(mean[0]) < 0.9 else [0.0, 1.0, 0.0])
            tilt /= np.linalg.norm(tilt)
            for axis in (tilt, np.cross(mean, tilt)) if c.hci_boresight_rad > 0.0 else ():
                turned = bore * math.cos(c.hci_boresight_rad) + np.cross(axis, bore) * math.sin(c.hci_boresight_rad)
                swap(model, replace(model, boresight_body=turned))
            if c.hci_horizon_altitude_m > 0.0:
                swap(model, replace(model, horizon_altitude_m=model.horizon_altitude_m + c.hci_horizon_altitude_m))
            if c.hci_horizon_variation_m > 0.0:
                bore_eci = quat.rotate_body_to_eci(_attitude_at(q_b, prop, idx)[0], bore)
                az = azimuth_rad(bore_eci, model.position_eci_m)
                for wave in (np.cos(az), np.sin(az)):
                    swap(model, replace(model, horizon_offset_m=c.hci_horizon_variation_m * wave))
            if c.hci_timing_bias_s > 0.0:
                swap(model, replace(model, t_rel_s=model.t_rel_s + c.hci_timing_bias_s))
    return variants


def _consider_shifts(stack: _Stack, prop: dynamics.Propagation, q_b: Array, w_b: Array, r0: Array, j0: Array,
                     n_mat: Array) -> list[Array]:
    """Estimate shifts ``dx_p`` of the consider terms (module docstring) at the solution
    ``q_b``, ``w_b`` propagated as ``prop``. A variant whose models keep their times keeps the
    stack's grid, and its propagation too where the inertia is the stack's."""
    st = stack.settings
    c = st.consider
    variants: list[tuple[list[MeasurementModel], MagHciSettings]] = [
        (stack.models, replace(st, inertia_kg_m2=j_k))
        for j_k in inertia_perturbations(st.inertia_kg_m2, c.inertia_fraction, c.principal_axis_rad)
    ]
    variants += [(m, st) for m in model_variants(stack.models, c, q_b, prop, stack.index)]
    shifts = []
    for models, settings in variants:
        same_times = all(a.t_rel_s is b.t_rel_s or np.array_equal(a.t_rel_s, b.t_rel_s)
                         for a, b in zip(models, stack.models, strict=True))
        s_k = _Stack(models, settings, stack if same_times else None)
        r_k = s_k.residual(q_b, prop if same_times and settings is st else s_k.propagate(w_b))
        shifts.append(np.linalg.solve(n_mat, j0.T @ (r_k[0] - r0)))
    return shifts


def _finish(
    stack: _Stack, mag: MagModel | None, hci: HciModel | None, q_b: Array, w_b: Array, iters: int, restarts: int, rejected: int
) -> MagHciSolution:
    settings = stack.settings
    prop = stack.propagate(w_b)
    r, j = stack.evaluate(q_b, prop)
    cost = float(r[0] @ r[0])
    threshold = chi2_quantile(settings.chi2_probability, stack.dof)
    n_mat = j[0].T @ j[0]
    n_cross = 0 if hci is None else int(hci.t_rel_s.size)
    bias = np.zeros(3) if mag is None else mag.bias_body_t(q_b, prop, stack.index[0])[0]
    reason = ""
    if n_cross < settings.min_crossings:
        reason = f"{n_cross} HCI crossing(s) (< {settings.min_crossings}): the rotation about the field line is unobservable"
    elif mag is None:
        reason = "no magnetometer samples in the window"
    elif np.linalg.cond(n_mat) > 1e14:
        reason = "mag/HCI information matrix is singular"
    # a-posteriori variance factor, as in the GPS batch: the noise levels are known to a factor
    # (knowledge.noise_level_sigma_log), so residuals that say the sigmas were optimistic
    # (cost / dof > 1) grow the covariance; it never shrinks below the sigmas' own
    covariance = np.full((N_STATE, N_STATE), np.nan) if reason else consider_covariance(
        np.linalg.inv(n_mat) * max(1.0, cost / stack.dof), _consider_shifts(stack, prop, q_b, w_b, r[0], j[0], n_mat))
    if not reason and cost > threshold:
        reason = f"cost {cost:.1f} above the chi-square bound {threshold:.1f}"
    return MagHciSolution(
        q0=quat.normalize(q_b[0]),
        omega0_rad_s=w_b[0].copy(),
        covariance=0.5 * (covariance + covariance.T),
        mag_bias_body_t=bias,
        cost=cost,
        chi2_threshold=threshold,
        iterations=iters,
        restarts=restarts,
        num_measurements=sum(m.n_rows for m in stack.models),
        crossings_used=n_cross,
        crossings_rejected=rejected,
        converged=not reason,
        status_reason=reason,
    )
