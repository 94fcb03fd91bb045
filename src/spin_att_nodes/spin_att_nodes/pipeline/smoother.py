"""The smoother stage: every single difference of the flight -> one continuous attitude (issue 13).

| topic | type | direction | meaning |
|---|---|---|---|
| ``/gnss/diff_phase`` | spin_att_msgs/DiffPhase | in | one arc per burst and PRN, Eq. (9), the whole flight |
| ``/attitude/batch`` | spin_att_msgs/AttitudeBatch | in | the batch solutions: the converged ones initialise the knots |
| ``/attitude/smoothed/solution`` | spin_att_msgs/SmoothedSolution | out | knots, global parameters, their covariances, integers, quality |
| ``/attitude/smoothed/quaternion`` | geometry_msgs/QuaternionStamped | out | smoothed attitude (eci), ``output_rate_hz``, one stream |
| ``/attitude/smoothed/angular_velocity`` | geometry_msgs/Vector3Stamped | out | smoothed body rate (body), same times |

The mathematics is :func:`spin_att_nodes.attitude.smoother.smooth` (multiple shooting over knots
every ``knot_spacing_s``, inertia ratios, principal-axis misalignment, baseline error, line bias
and its drift, differential phase pattern; sparse Levenberg-Marquardt). This stage gathers its inputs and
publishes its solution:

* **Arcs**: each DiffPhase message is reduced to one measurement exactly as the batch stage does
  (``arc_reduction``, :data:`.attitude.ARC_REDUCTIONS`); unusable arcs (a ``status_reason``, a
  non-finite value, a non-positive sigma: :func:`.attitude._usable`) are dropped and counted.
* **Antenna calibrations**: with ``antex_file_a`` / ``antex_file_b`` (as the ``attitude`` stage:
  :class:`.attitude.AntennaCalibrationConfig`) the model gains the antennas' differential PCO
  and PCV along the body-frame line of sight, by the batch's own code
  (:func:`..attitude.models.geometric_term`); the estimated pattern is then what they leave.
* **Initial states**: every converged ``/attitude/batch`` (t0, q0, omega0), rotated into the
  arcs' eci frame when its epoch differs (:func:`..gnss.frames.eci_epoch_change_quaternion`).
* **When**: with ``lag_s = 0`` (default) the whole flight is solved once, at the end of the input
  (``finish()``). With ``lag_s > 0`` (long recordings) the flight is cut into segments of
  ``lag_s`` from the first arc's stamp; segment ``k`` is solved from the arcs and batches stamped
  within ``lag_overlap_s`` of it, once both inputs have passed its end plus ``lag_overlap_s``
  (or at ``finish()``), and publishes the stream over its own ``lag_s`` only. Both rules depend
  on stamps and per-topic order alone, so the graph and ``process`` agree. Each segment
  estimates its own globals (inertia, pattern) from its own data, so segments differ from the
  whole-flight solve (300 s flight, ``lag_s`` 60: 0.19 deg median attitude, 0.08 deg/s rate) but
  meet smoothly: at a join the step between two samples differs from the whole-flight stream's
  by < 0.001 deg (they share ``lag_overlap_s`` of data). The cost per segment does not grow with
  the recording.
* **The stream**: stamps on one grid, the first arc's stamp plus ``n / output_rate_hz``, from the
  first to the last measurement, each from :func:`..attitude.smoother.sample` (the nearest knot
  propagated with the estimated inertia). Stamps leave in increasing order, each once; only a
  converged solution publishes a stream.

A solve that cannot run (no converged batch to start from, too few arcs, inconsistent data) or
does not converge publishes its SmoothedSolution with ``converged`` false and the reason; input
without a single usable arc publishes nothing and says so in one line (``causes``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spin_att_nodes.attitude import dynamics, smoother
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.gnss.frames import eci_epoch_change_quaternion
from spin_att_nodes.io.convert import (
    SMOOTHED_SOLUTION,
    gps_s_to_ns,
    ns_to_gps_s,
    smoothed_solution_to_msg,
)
from spin_att_nodes.io.typestore import header, msg_type, stamp_ns
from spin_att_nodes.pipeline.attitude import (
    ARC_REDUCTIONS,
    ATTITUDE_BATCH,
    DIFF_PHASE,
    QUATERNION_STAMPED,
    VECTOR3_STAMPED,
    AntennaCalibrationConfig,
    _usable,
)
from spin_att_nodes.pipeline.stage import Output

SOLUTION_TOPIC = "/attitude/smoothed/solution"
QUATERNION_TOPIC = "/attitude/smoothed/quaternion"
ANGULAR_VELOCITY_TOPIC = "/attitude/smoothed/angular_velocity"


@dataclass(frozen=True)
class SmootherConfig(AntennaCalibrationConfig):
    """Parameters of the ``attitude_smoother`` node (SI units in the names). Defaults: the nominal
    values and knowledge of mica_realistic (never its drawn truth), as ``attitude``."""

    inertia_kg_m2: tuple[float, ...] = field(
        default=(5.2, 5.0, 1.1), metadata={"description": "nominal body inertia J: 3 principal moments or 9 row-major values, kg m^2"}
    )
    inertia_sigma_fraction: float = field(
        default=0.0, metadata={"description": "prior 1-sigma of each principal moment, relative (knowledge; 0 holds the ratios)"}
    )
    principal_axis_sigma_deg: float = field(
        default=0.0, metadata={"description": "prior 1-sigma of the principal axes per axis, deg (knowledge; 0 holds them)"}
    )
    dissipation_coefficient_kg_m2_s: float = field(
        default=0.01, metadata={"description": "nominal boom dissipation coefficient, modelled in the propagation, kg m^2/s"}
    )
    dissipation_sigma_fraction: float = field(
        default=0.0, metadata={"description": "relative 1-sigma of the dissipation coefficient (process noise covers it)"}
    )
    baseline_sigma_m: float = field(
        default=0.0, metadata={"description": "prior 1-sigma of each baseline component, m (knowledge, as for attitude)"}
    )
    extra_acceleration_psd_rad2_s3: float = field(
        default=0.0, metadata={"description": "further white angular acceleration density per body axis, rad^2/s^3"}
    )
    line_bias_rw_psd_m2_s: float = field(default=5.0e-8, metadata={"description": "random-walk density of the line bias, m^2/s"})
    pattern_degree: int = field(default=12, metadata={"description": "differential phase pattern: real harmonics of degrees 2..L "
                                                      "(<= pattern_top_degree)"})
    pattern_sigma_m: float = field(
        default=0.0, metadata={"description": "prior RMS of the differential phase pattern over the sky, degrees 2..pattern_top_degree, "
                               "equal power per degree, m (knowledge; 0: none)"}
    )
    pattern_top_degree: int = field(
        default=12, metadata={"description": "top degree of the pattern's prior spectrum; the degrees above pattern_degree are a "
                              "consider term"}
    )
    phase_model_sigma_m: float = field(
        default=0.0, metadata={"description": "white model error per arc added to the tracker's sigma, m (knowledge)"}
    )
    knot_spacing_s: float = field(default=2.0, metadata={"description": "spacing of the knots, s (1-4)"})
    node_spacing_s: float = field(default=0.05, metadata={"description": "propagation grid around each knot, s"})
    max_step_s: float = field(default=dynamics.DEFAULT_MAX_STEP_S, metadata={"description": "RK4 step bound, s"})
    max_iterations: int = field(default=30, metadata={"description": "Levenberg-Marquardt iterations per solve at most"})
    max_outlier_rounds: int = field(default=4, metadata={"description": "arc exclusion and re-solve rounds at most"})
    outlier_probability: float = field(
        default=0.999, metadata={"description": "chi-square (1 dof) probability that accepts an arc's fixed residual"}
    )
    chi2_probability: float = field(default=0.999, metadata={"description": "chi-square quantile of the reported cost threshold"})
    covariance_chunk_knots: int = field(default=64, metadata={"description": "knots per chunk of the covariance solves"})
    arc_reduction: str = field(default="mean", metadata={"description": "one measurement per arc: mean | best_sample | gls"})
    sample_correlation_time_s: float = field(
        default=0.004, metadata={"description": "gls: correlation time of the smoothed phase errors within a burst, s"}
    )
    output_rate_hz: float = field(default=20.0, metadata={"description": "rate of the smoothed attitude stream, Hz"})
    lag_s: float = field(default=0.0, metadata={"description": "segment length for long recordings, s (0: the whole flight at the end)"})
    lag_overlap_s: float = field(default=10.0, metadata={"description": "data beyond each segment's ends that joins its solve, s"})

    def __post_init__(self) -> None:
        checks = [
            ("inertia_kg_m2", len(self.inertia_kg_m2) in (3, 9), "3 or 9 values"),
            ("arc_reduction", self.arc_reduction in ARC_REDUCTIONS, f"one of {', '.join(ARC_REDUCTIONS)}"),
            ("sample_correlation_time_s", 0.0 <= self.sample_correlation_time_s <= 1.0, "in [0, 1]"),
            ("output_rate_hz", self.output_rate_hz > 0.0, "> 0"),
            ("lag_s", self.lag_s == 0.0 or self.lag_s >= 2.0 * self.knot_spacing_s, "0 or >= 2 knot_spacing_s"),
            ("lag_overlap_s", self.lag_overlap_s >= 0.0, ">= 0"),
            ("pattern_degree", 0 <= self.pattern_degree <= self.pattern_top_degree, "in 0..pattern_top_degree"),
            ("pattern_top_degree", 2 <= self.pattern_top_degree <= 20, "in 2..20"),
            *self.antex_checks(),
        ]
        for name, ok, what in checks:
            if not ok:
                raise ValueError(f"{name}: must be {what}, got {getattr(self, name)!r}")
        try:
            self.settings()
        except smoother.SmootherError as exc:
            raise ValueError(str(exc)) from None

    def settings(self) -> smoother.SmootherSettings:
        """The smoother's settings these parameters describe."""
        j = np.asarray(self.inertia_kg_m2, dtype=float)
        return smoother.SmootherSettings(
            inertia_kg_m2=np.diag(j) if j.size == 3 else j.reshape(3, 3),
            inertia_sigma_fraction=self.inertia_sigma_fraction,
            principal_axis_sigma_rad=math.radians(self.principal_axis_sigma_deg),
            knot_spacing_s=self.knot_spacing_s,
            node_spacing_s=self.node_spacing_s,
            max_step_s=self.max_step_s,
            dissipation_coefficient_kg_m2_s=self.dissipation_coefficient_kg_m2_s,
            dissipation_sigma_fraction=self.dissipation_sigma_fraction,
            baseline_sigma_m=self.baseline_sigma_m,
            extra_acceleration_psd_rad2_s3=self.extra_acceleration_psd_rad2_s3,
            line_bias_rw_psd_m2_s=self.line_bias_rw_psd_m2_s,
            pattern_degree=self.pattern_degree,
            pattern_sigma_m=self.pattern_sigma_m,
            phase_model_sigma_m=self.phase_model_sigma_m,
            pattern_consider_degree=self.pattern_top_degree,
            max_iterations=self.max_iterations,
            max_outlier_rounds=self.max_outlier_rounds,
            outlier_probability=self.outlier_probability,
            chi2_probability=self.chi2_probability,
            covariance_chunk_knots=self.covariance_chunk_knots,
            phase_centre=self.phase_centre(),
        )


@dataclass(frozen=True)
class Arc:
    """One DiffPhase message reduced to its one measurement."""

    stamp_gps_s: float
    t_gps_s: float
    z_m: float
    sigma_m: float
    los_eci: np.ndarray
    baseline_body_m: np.ndarray
    prn: int
    arc_id: int
    wavelength_m: float
    eci_epoch_gps_s: float


def reduce_arc(msg: Any, config: SmootherConfig) -> Arc | None:
    """One DiffPhase message as its one measurement (``arc_reduction``, as the batch stage), None
    when it is unusable (:func:`.attitude._usable`, or a bad eci epoch or wavelength)."""
    if not _usable(msg) or not math.isfinite(float(msg.eci_epoch_gps_s)) or not float(msg.wavelength_m) > 0.0:
        return None
    t_stamp = ns_to_gps_s(stamp_ns(msg))
    t_rel = np.asarray(msg.t_rel_s, dtype=float)
    t_w, z_w, sigma_w = ARC_REDUCTIONS[config.arc_reduction](
        t_rel, np.asarray(msg.single_diff_range_m, dtype=float), np.asarray(msg.sigma_m, dtype=float),
        config.sample_correlation_time_s,
    )
    return Arc(
        stamp_gps_s=t_stamp, t_gps_s=t_stamp + float(t_w), z_m=float(z_w), sigma_m=float(sigma_w),
        los_eci=np.asarray(msg.los_eci, dtype=float), baseline_body_m=np.asarray(msg.baseline_body_m, dtype=float),
        prn=int(msg.prn), arc_id=int(msg.arc_id), wavelength_m=float(msg.wavelength_m),
        eci_epoch_gps_s=float(msg.eci_epoch_gps_s),
    )


def smoother_data(arcs: Sequence[Arc]) -> smoother.SmootherData:
    """The smoother's data of reduced arcs (one eci frame: the first arc's), times from the first arc's stamp."""
    t_ref = arcs[0].stamp_gps_s
    return smoother.SmootherData(
        t_ref_gps_s=t_ref,
        t_rel_s=np.array([a.t_gps_s - t_ref for a in arcs]),
        z_m=np.array([a.z_m for a in arcs]),
        sigma_m=np.array([a.sigma_m for a in arcs]),
        los_eci=np.array([a.los_eci for a in arcs]).reshape(-1, 3),
        baseline_body_m=np.array([a.baseline_body_m for a in arcs]).reshape(-1, 3),
        prn=np.array([a.prn for a in arcs], dtype=np.int64),
        arc_id=np.array([a.arc_id for a in arcs], dtype=np.int64),
        wavelength_m=arcs[0].wavelength_m,
        eci_epoch_gps_s=arcs[0].eci_epoch_gps_s,
    )


class SmootherStage:
    """Stage ``attitude_smoother`` (see the module docstring)."""

    name = "attitude_smoother"
    input_topics = {"/gnss/diff_phase": DIFF_PHASE, "/attitude/batch": ATTITUDE_BATCH}
    output_topics = {
        SOLUTION_TOPIC: SMOOTHED_SOLUTION,
        QUATERNION_TOPIC: QUATERNION_STAMPED,
        ANGULAR_VELOCITY_TOPIC: VECTOR3_STAMPED,
    }

    def __init__(self, config: SmootherConfig | None = None) -> None:
        self.config = config or SmootherConfig()
        self._settings = self.config.settings()
        self._arcs: list[Arc] = []
        self._starts: list[tuple[float, np.ndarray, np.ndarray, float]] = []  # (t0, q0, omega0, eci epoch)
        self._anchor_ns: int | None = None  # the first arc's stamp: origin of the segments and the stream grid
        self._last_arc_s = -math.inf
        self._last_batch_s = -math.inf
        self._dropped = 0
        self._segment = 0
        self._last_stream_ns: int | None = None
        self.causes: list[str] = []

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        """Buffer one arc or batch; with ``lag_s`` > 0, solve every segment both inputs have passed."""
        t_ns = stamp_ns(msg)
        t_s = ns_to_gps_s(t_ns)
        if topic == "/attitude/batch":
            self._last_batch_s = max(self._last_batch_s, t_s)
            q = np.array([msg.q0.x, msg.q0.y, msg.q0.z, msg.q0.w], dtype=float)
            w = np.array([msg.omega0_body_rad_s.x, msg.omega0_body_rad_s.y, msg.omega0_body_rad_s.z], dtype=float)
            epoch = float(msg.eci_epoch_gps_s)
            if msg.converged and np.all(np.isfinite(q)) and np.linalg.norm(q) > 0.0 and np.all(np.isfinite(w)) \
                    and math.isfinite(epoch):
                self._starts.append((t_s, quat.normalize(q), w, epoch))
        else:
            if self._anchor_ns is None:
                self._anchor_ns = t_ns
            self._last_arc_s = max(self._last_arc_s, t_s)
            self._add_arc(msg)
        out: list[Output] = []
        while self.config.lag_s > 0.0 and self._anchor_ns is not None:
            _, end = self._segment_span(self._segment)
            passed = end + self.config.lag_overlap_s
            if not (self._last_arc_s >= passed and self._last_batch_s >= passed):
                break
            out.extend(self._solve_segment(last=False))
        return out

    def finish(self) -> list[Output]:
        """End of stream: solve the whole flight (``lag_s`` = 0) or the segments still open."""
        if self._anchor_ns is None or not self._arcs:
            self.causes.append(f"{self.name}: no usable single differences ({self._dropped} unusable arcs): "
                               "no smoothed solution")
            return []
        if self.config.lag_s == 0.0:
            return self._solve(self._arcs, self._starts, -math.inf, math.inf)
        out: list[Output] = []
        while self._arcs and self._segment_span(self._segment)[0] <= self._last_arc_s:
            out.extend(self._solve_segment(last=self._segment_span(self._segment + 1)[0] > self._last_arc_s))
        return out

    def _add_arc(self, msg: Any) -> None:
        arc = reduce_arc(msg, self.config)
        if arc is None:
            self._dropped += 1
        else:
            self._arcs.append(arc)

    def _segment_span(self, k: int) -> tuple[float, float]:
        assert self._anchor_ns is not None
        a = ns_to_gps_s(self._anchor_ns)
        return a + k * self.config.lag_s, a + (k + 1) * self.config.lag_s

    def _solve_segment(self, last: bool) -> list[Output]:
        start, end = self._segment_span(self._segment)
        margin = self.config.lag_overlap_s
        self._segment += 1
        arcs = [a for a in self._arcs if start - margin <= a.stamp_gps_s < end + margin]
        starts = [s for s in self._starts if start - margin <= s[0] < end + margin]
        keep_from = self._segment_span(self._segment)[0] - margin
        self._arcs = [a for a in self._arcs if a.stamp_gps_s >= keep_from]
        self._starts = [s for s in self._starts if s[0] >= keep_from]
        if not arcs:
            return []
        return self._solve(arcs, starts, start, math.inf if last else end)

    def _solve(self, arcs: list[Arc], starts: list[tuple[float, np.ndarray, np.ndarray, float]],
               stream_from_s: float, stream_to_s: float) -> list[Output]:
        """Solve over ``arcs`` and publish the solution and its stream within [from, to)."""
        epoch = arcs[0].eci_epoch_gps_s
        other = sum(a.eci_epoch_gps_s != epoch for a in arcs)
        if other:
            self.causes.append(f"{self.name}: {other} arcs in another eci frame than the first arc's dropped")
            arcs = [a for a in arcs if a.eci_epoch_gps_s == epoch]
        data = smoother_data(arcs)
        t_ref = data.t_ref_gps_s
        initial = [smoother.InitialState(t, quat.multiply(eci_epoch_change_quaternion(e, epoch), q), w)
                   for t, q, w, e in starts]
        n_sats = len({a.prn for a in arcs})
        t_lo = max(stream_from_s, float(data.t_rel_s.min()) + t_ref)
        t_hi = min(stream_to_s, math.nextafter(float(data.t_rel_s.max()) + t_ref, math.inf))
        grid_ns = self._grid(t_lo, t_hi)
        stream_ns = (gps_s_to_ns(t_lo), gps_s_to_ns(t_hi))
        if not initial:
            return [self._failed(t_ref, epoch, stream_ns, data, n_sats, "no converged /attitude/batch to initialise from")]
        try:
            sol = smoother.smooth(data, initial, self._settings)
        except smoother.SmootherError as exc:
            return [self._failed(t_ref, epoch, stream_ns, data, n_sats, str(exc))]
        out = [Output.stamped(SOLUTION_TOPIC, SMOOTHED_SOLUTION, smoothed_solution_to_msg(sol, stream_ns, n_sats))]
        if sol.converged:
            out.extend(self._stream(sol, grid_ns))
        return out

    def _grid(self, t_lo_s: float, t_hi_s: float) -> np.ndarray:
        """Stream stamps (GPS ns) in [t_lo, t_hi) on the grid anchor + n / rate, after the last one published."""
        assert self._anchor_ns is not None
        period_ns = 1e9 / self.config.output_rate_hz
        lo, hi = gps_s_to_ns(t_lo_s) - self._anchor_ns, gps_s_to_ns(t_hi_s) - self._anchor_ns
        n = np.arange(math.ceil(lo / period_ns - 1e-9), math.ceil(hi / period_ns - 1e-9), dtype=np.int64)
        t_ns = self._anchor_ns + np.round(n * period_ns).astype(np.int64)
        t_ns = t_ns[(t_ns >= lo + self._anchor_ns) & (t_ns < hi + self._anchor_ns)]
        if self._last_stream_ns is not None:
            t_ns = t_ns[t_ns > self._last_stream_ns]
        return t_ns

    def _stream(self, sol: smoother.SmootherSolution, t_ns: np.ndarray) -> list[Output]:
        if t_ns.size == 0:
            return []
        self._last_stream_ns = int(t_ns[-1])
        s = smoother.sample(sol, np.array([ns_to_gps_s(int(t)) for t in t_ns]))
        q_cls, v_cls = msg_type("geometry_msgs/msg/Quaternion"), msg_type("geometry_msgs/msg/Vector3")
        out: list[Output] = []
        for i, t in enumerate(t_ns.tolist()):
            qi, wi = s.q[i], s.omega_rad_s[i]
            out.append(Output.stamped(QUATERNION_TOPIC, QUATERNION_STAMPED, msg_type(QUATERNION_STAMPED)(
                header=header(t, "eci"), quaternion=q_cls(x=qi[0], y=qi[1], z=qi[2], w=qi[3]))))
            out.append(Output.stamped(ANGULAR_VELOCITY_TOPIC, VECTOR3_STAMPED, msg_type(VECTOR3_STAMPED)(
                header=header(t, "body"), vector=v_cls(x=wi[0], y=wi[1], z=wi[2]))))
        return out

    def _failed(self, t_ref: float, epoch: float, stream_ns: tuple[int, int], data: smoother.SmootherData,
                n_sats: int, reason: str) -> Output:
        """A SmoothedSolution that says why there is no solution (no knots, ``converged`` false)."""
        t_ns = gps_s_to_ns(t_ref)
        nan = float("nan")
        msg = msg_type(SMOOTHED_SOLUTION)(
            header=header(t_ns, "eci"), eci_epoch_gps_s=epoch,
            stream_start_rel_s=(stream_ns[0] - t_ns) * 1e-9, stream_end_rel_s=(stream_ns[1] - t_ns) * 1e-9,
            knot_rel_s=np.zeros(0), knot_q=[], knot_omega_body_rad_s=[], knot_covariance=np.zeros(0),
            line_bias_m=np.zeros(0), line_bias_sigma_m=np.zeros(0), global_names=[], global_values=np.zeros(0),
            global_covariance=np.zeros(0), inertia_kg_m2=np.asarray(self._settings.inertia_kg_m2, dtype=float).reshape(9),
            nominal_inertia_kg_m2=np.asarray(self._settings.inertia_kg_m2, dtype=float).reshape(9), pattern_degree=0,
            pattern_coefficients_m=np.zeros(0), dynamics_estimated=[], knot_dynamics_cross_covariance=np.zeros(0),
            acceleration_psd_rad2_s3=nan, dissipation_coefficient_kg_m2_s=self.config.dissipation_coefficient_kg_m2_s,
            knot_spacing_s=self.config.knot_spacing_s,
            node_spacing_s=self.config.node_spacing_s, max_step_s=self.config.max_step_s,
            arc_prns=data.prn.astype(np.uint8), arc_ids=data.arc_id.astype(np.uint32),
            integer_ambiguities=np.zeros(data.n_arcs, dtype=np.int32), arc_ratio=np.full(data.n_arcs, nan),
            arc_success_rate=np.full(data.n_arcs, nan), arc_excluded=np.zeros(data.n_arcs, dtype=bool),
            arc_residual_m=np.full(data.n_arcs, nan), min_ratio=nan, success_rate=nan, excluded_arcs=0,
            num_measurements=data.n_arcs, num_satellites=n_sats, cost=nan, dof=0, chi2_threshold=nan, iterations=0,
            converged=False, status_reason=reason,
        )
        return Output.stamped(SOLUTION_TOPIC, SMOOTHED_SOLUTION, msg)
