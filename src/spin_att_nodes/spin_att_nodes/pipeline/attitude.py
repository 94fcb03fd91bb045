"""The attitude stage: single differences -> batch attitude solutions (Section IV).

| topic | type | direction | meaning |
|---|---|---|---|
| ``/gnss/diff_phase`` | spin_att_msgs/DiffPhase | in | one arc per burst and PRN, Eq. (9) |
| ``/attitude/batch`` | spin_att_msgs/AttitudeBatch | out | q0, omega0 at each batch epoch t0 (``header.stamp``), covariance, integers, quality |
| ``/attitude/quaternion`` | geometry_msgs/QuaternionStamped | out | propagated attitude (eci), ``output_rate_hz``, one stream (:mod:`.stream`) |
| ``/attitude/angular_velocity`` | geometry_msgs/Vector3Stamped | out | propagated body rate (body), same times |

Batch windows start at ``t_first + k batch_period_s`` (t_first: the first arc's stamp); a batch
holds the arcs whose samples all lie in its window ``[start, start + batch_length_s]``. Its
epoch t0, where q0, omega0 and the covariance apply, is ``start + epoch_offset_s``, by default
the window middle: there the attitude error is not inflated by the rate error times the
window length, and an unmodelled torque (the boom dissipation of the default scenario) bends
the torque-free fit least. ``header.stamp`` = t0, ``window_start_rel_s = -epoch_offset_s``,
``window_end_rel_s = batch_length_s - epoch_offset_s``; the dynamics propagate both ways from
t0 (:func:`.dynamics.propagate_two_sided`). A batch is solved once an arc
stamped at or after its window end arrives, so the output does not depend on interleaving; at
``finish()`` the open batches whose window ends at most ``end_tolerance_s`` after the last
sample are solved (a window the stream covers only partly is not). Its random starts come
from ``numpy.random.default_rng([seed, k])``.

Honest weighting: the smoother's samples inside one burst share most of their data, so they
are not independent. Each arc is reduced to one measurement, by ``arc_reduction``
(:data:`ARC_REDUCTIONS`): ``mean`` (default) takes the weighted mean of its samples with the
sigma that fully correlated errors give it (:func:`.models.correlated_mean`), the errors being
nearly so with the project's tracker (lag-1 correlation 0.99995) but not quite (a random slope
across the burst, which the mean partly averages out: on the default bag the per-arc error is
2.66 mm against 2.83 mm for the best sample); ``best_sample`` takes its smallest-sigma sample;
``gls`` takes the GLS estimate of its value under an exponential
correlation with correlation time ``sample_correlation_time_s`` (:func:`.models.reduce_arc`),
for trackers whose errors decorrelate within a burst (an earlier tracker version: 4 ms).

Antenna calibrations: with ``antex_file_a`` and ``antex_file_b`` (ANTEX 1.4, each antenna's
L1 entry, ``antex_type_a`` / ``antex_type_b``) the batch's measurement model gains the
antennas' differential phase-centre offset and variation along the body-frame line of sight
(:func:`.models.predict_single_diff`; ``diff_phase`` cannot apply it, it does not know the
attitude). Without them (the default) the model is the geometric term alone and the pattern
is part of ``phase_model_sigma_m``.

Arcs with a ``status_reason``, a non-finite value or a non-positive sigma are dropped. A batch
with fewer than ``min_satellites`` PRNs or ``min_arcs`` arcs is published not converged with
the reason, and the stage goes on. Only converged batches produce the 20 Hz histories.

Start-up: the batch's compiled kernels (numba's import and disk cache, ~0.7 CPU s once per
process) load in a thread (:func:`.batch.warm_up`) started by :meth:`AttitudeStage.start` or
else by the first arc, while the first window fills (:class:`.warm_up.WarmUp`); the first
batch waits for what is left of it. The outputs do not depend on it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spin_att_nodes.attitude import dynamics, models
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude.batch import BatchData, BatchSolution, EstimatorSettings, solve_batch, warm_up
from spin_att_nodes.gnss.antex import AntexError, SingleDiffPhaseCentre, read_entry
from spin_att_nodes.io.convert import gps_s_to_ns, ns_to_gps_s
from spin_att_nodes.io.typestore import header, msg_type, stamp_ns
from spin_att_nodes.pipeline.stage import Output
from spin_att_nodes.pipeline.stream import BatchStream, Sample
from spin_att_nodes.pipeline.warm_up import WarmUp

DIFF_PHASE = "spin_att_msgs/msg/DiffPhase"
ATTITUDE_BATCH = "spin_att_msgs/msg/AttitudeBatch"
QUATERNION_STAMPED = "geometry_msgs/msg/QuaternionStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"

ARC_REDUCTIONS = {"mean": models.correlated_mean, "best_sample": models.best_sample, "gls": models.reduce_arc}
"""How an arc's samples become its one measurement (``arc_reduction``)."""


@dataclass(frozen=True)
class AntennaCalibrationConfig:
    """The antennas' ANTEX calibrations, parameters of every stage that predicts the single
    difference at a body-frame line of sight (``attitude``, ``attitude_smoother``)."""

    antex_file_a: str = field(
        default="", metadata={"description": "ANTEX 1.4 file with antenna A's L1 phase-centre calibration (PCO, PCV); "
                              "empty: uncalibrated (both antennas or neither)"}
    )
    antex_type_a: str = field(
        default="", metadata={"description": "antenna A's entry in antex_file_a (TYPE / SERIAL NO); empty: the file's only entry"}
    )
    antex_file_b: str = field(default="", metadata={"description": "ANTEX 1.4 file with antenna B's L1 calibration"})
    antex_type_b: str = field(default="", metadata={"description": "antenna B's entry in antex_file_b; empty: the file's only entry"})
    antenna_boresight_body: tuple[float, ...] = field(
        default=(0.0, 0.0, 1.0), metadata={"description": "boresight (ANTEX up axis) of both antennas in body; their "
                                           "north axis is body x projected normal to it (gnss/antex.py)"}
    )

    def antex_checks(self) -> list[tuple[str, bool, str]]:
        """(name, ok, what) of these parameters, for the stage's ``__post_init__``."""
        return [
            ("antex_file_b", bool(self.antex_file_a) == bool(self.antex_file_b),
             "given with antex_file_a (both antennas calibrated, or neither)"),
            ("antenna_boresight_body", len(self.antenna_boresight_body) == 3 and bool(np.linalg.norm(self.antenna_boresight_body) > 0.0),
             "a non-zero 3-vector"),
        ]

    def phase_centre(self) -> SingleDiffPhaseCentre | None:
        """The antennas' calibrations from ``antex_file_a`` / ``antex_file_b`` (None without them).

        Raises:
            ValueError: a file is unreadable or lacks the entry (the message names the parameter).
        """
        if not self.antex_file_a:
            return None
        patterns = []
        for ab in ("a", "b"):
            path, kind = getattr(self, f"antex_file_{ab}"), getattr(self, f"antex_type_{ab}")
            try:
                patterns.append(read_entry(path, kind))
            except AntexError as exc:
                raise ValueError(f"antex_file_{ab}: {exc}") from None
        return SingleDiffPhaseCentre(patterns[0], patterns[1], np.asarray(self.antenna_boresight_body, dtype=float))


@dataclass(frozen=True)
class AttitudeConfig(AntennaCalibrationConfig):
    """Parameters of the ``attitude`` node (SI units in the names). Defaults: the nominal values of mica_realistic (never its drawn truth)."""

    inertia_kg_m2: tuple[float, ...] = field(
        default=(5.2, 5.0, 1.1), metadata={"description": "body inertia J: 3 principal moments or 9 row-major values, kg m^2"}
    )
    spin_period_s: float = field(default=1.0 / 0.3, metadata={"description": "nominal spin period T, s (Eq. 15, starts)"})
    spin_axis_body: tuple[float, ...] = field(default=(0.0, 0.0, 1.0), metadata={"description": "nominal spin direction in body (signed)"})
    batch_length_s: float = field(default=6.0, metadata={"description": "batch window length, s"})
    batch_period_s: float = field(default=4.0, metadata={"description": "spacing of the batch epochs, s"})
    epoch_offset_s: float = field(
        default=-1.0, metadata={"description": "batch epoch t0 after the window start, s (< 0: the middle, batch_length_s / 2)"}
    )
    arc_reduction: str = field(default="mean", metadata={"description": "one measurement per arc: mean | best_sample | gls"})
    sample_correlation_time_s: float = field(
        default=0.004, metadata={"description": "gls: correlation time of the smoothed phase errors within a burst, s"}
    )
    min_satellites: int = field(default=4, metadata={"description": "fewer PRNs in a batch: not solved"})
    min_arcs: int = field(default=12, metadata={"description": "fewer arcs in a batch: not solved"})
    seed: int = field(default=0, metadata={"description": "seed of the random starts (per batch: [seed, batch index])"})
    screen_starts: int = field(default=2048, metadata={"description": "random starts drawn and ranked per round"})
    screen_refine_steps: int = field(default=3, metadata={"description": "Gauss-Newton steps in q0 of every draw before ranking"})
    chunk: int = field(default=8, metadata={"description": "starts iterated together in lock-step"})
    max_restarts: int = field(default=64, metadata={"description": "random starts tried per batch at most"})
    max_iterations: int = field(default=40, metadata={"description": "LM iterations per start at most"})
    start_reject_norm: float = field(default=1.0, metadata={"description": "reject a start whose gamma=0 step |(dq0s, domega0)| exceeds this"})
    chi2_probability: float = field(default=0.999, metadata={"description": "chi-square quantile that accepts a minimum"})
    seed_from_previous: bool = field(default=False, metadata={"description": "also start from the previous batch propagated"})
    max_step_s: float = field(default=dynamics.DEFAULT_MAX_STEP_S, metadata={"description": "RK4 step bound, s"})
    output_rate_hz: float = field(default=20.0, metadata={"description": "rate of the propagated attitude histories, Hz"})
    end_tolerance_s: float = field(
        default=0.5, metadata={"description": "at end of stream, solve a batch whose window ends at most this after the last sample, s"}
    )
    phase_model_sigma_m: float = field(
        default=0.0, metadata={"description": "model error of a single difference (antenna patterns, vehicle multipath), "
                               "white per arc and, as a consider term, constant per satellite over a batch, m (knowledge)"}
    )
    inertia_sigma_fraction: float = field(
        default=0.0, metadata={"description": "consider term: 1-sigma of each principal moment, relative (knowledge)"}
    )
    principal_axis_sigma_deg: float = field(
        default=0.0, metadata={"description": "consider term: 1-sigma of the principal axes per axis, deg (knowledge)"}
    )
    baseline_sigma_m: float = field(
        default=0.0, metadata={"description": "consider term: 1-sigma of each baseline component, m (knowledge: antenna survey "
                               "and horizontal phase-centre offsets of both antennas)"}
    )
    def __post_init__(self) -> None:
        checks = [
            ("inertia_kg_m2", len(self.inertia_kg_m2) in (3, 9), "3 or 9 values"),
            ("spin_period_s", math.isfinite(self.spin_period_s) and self.spin_period_s > 0.0, "finite and > 0"),
            ("spin_axis_body", len(self.spin_axis_body) == 3 and np.linalg.norm(self.spin_axis_body) > 0.0, "a non-zero 3-vector"),
            ("batch_length_s", self.batch_length_s > 0.0, "> 0"),
            ("batch_period_s", self.batch_period_s > 0.0, "> 0"),
            ("epoch_offset_s", self.epoch_offset_s <= self.batch_length_s, "<= batch_length_s (< 0: the window middle)"),
            ("arc_reduction", self.arc_reduction in ARC_REDUCTIONS, f"one of {', '.join(ARC_REDUCTIONS)}"),
            ("sample_correlation_time_s", 0.0 <= self.sample_correlation_time_s <= 1.0, "in [0, 1]"),
            ("min_satellites", self.min_satellites >= 1, ">= 1"),
            ("min_arcs", self.min_arcs >= 8, ">= 8 (7 real unknowns)"),
            ("screen_starts", self.screen_starts >= 1, ">= 1"),
            ("screen_refine_steps", self.screen_refine_steps >= 0, ">= 0"),
            ("chunk", self.chunk >= 1, ">= 1"),
            ("max_restarts", self.max_restarts >= 1, ">= 1"),
            ("max_iterations", self.max_iterations >= 1, ">= 1"),
            ("start_reject_norm", self.start_reject_norm > 0.0, "> 0"),
            ("chi2_probability", 0.0 < self.chi2_probability < 1.0, "in (0, 1)"),
            ("max_step_s", self.max_step_s > 0.0, "> 0"),
            ("output_rate_hz", self.output_rate_hz > 0.0, "> 0"),
            ("end_tolerance_s", self.end_tolerance_s >= 0.0, ">= 0"),
            ("phase_model_sigma_m", self.phase_model_sigma_m >= 0.0, ">= 0"),
            ("inertia_sigma_fraction", 0.0 <= self.inertia_sigma_fraction < 0.5, "in [0, 0.5)"),
            ("principal_axis_sigma_deg", 0.0 <= self.principal_axis_sigma_deg < 10.0, "in [0, 10)"),
            ("baseline_sigma_m", 0.0 <= self.baseline_sigma_m < 0.1, "in [0, 0.1)"),
            *self.antex_checks(),
        ]
        for name, ok, what in checks:
            if not ok:
                raise ValueError(f"{name}: must be {what}, got {getattr(self, name)!r}")
        dynamics.validate_inertia(self.inertia_matrix())
        self.phase_centre()  # an unreadable calibration is an error here, at start-up

    @property
    def epoch_offset(self) -> float:
        """The batch epoch after the window start, s (``epoch_offset_s``, or the middle)."""
        return 0.5 * self.batch_length_s if self.epoch_offset_s < 0.0 else self.epoch_offset_s

    def inertia_matrix(self) -> np.ndarray:
        j = np.asarray(self.inertia_kg_m2, dtype=float)
        return np.diag(j) if j.size == 3 else j.reshape(3, 3)

    def settings(self) -> EstimatorSettings:
        """The estimator settings these parameters describe."""
        return EstimatorSettings(
            inertia_kg_m2=self.inertia_matrix(),
            spin_period_s=self.spin_period_s,
            spin_axis_body=np.asarray(self.spin_axis_body, dtype=float),
            max_step_s=self.max_step_s,
            screen_starts=self.screen_starts,
            screen_refine_steps=self.screen_refine_steps,
            chunk=self.chunk,
            max_restarts=self.max_restarts,
            max_iterations=self.max_iterations,
            start_reject_norm=self.start_reject_norm,
            chi2_probability=self.chi2_probability,
            phase_bias_sigma_m=self.phase_model_sigma_m,
            inertia_sigma_fraction=self.inertia_sigma_fraction,
            principal_axis_sigma_rad=math.radians(self.principal_axis_sigma_deg),
            baseline_sigma_m=self.baseline_sigma_m,
            phase_centre=self.phase_centre(),
        )


@dataclass(frozen=True)
class _Arc:
    prn: int
    arc_id: int
    t_gps_s: np.ndarray
    t_span_gps_s: tuple[float, float]
    z_m: np.ndarray
    sigma_m: np.ndarray
    los_eci: np.ndarray
    baseline_body_m: np.ndarray
    eci_epoch_gps_s: float
    wavelength_m: float


def _usable(msg: Any) -> bool:
    z = np.asarray(msg.single_diff_range_m, dtype=float)
    s = np.asarray(msg.sigma_m, dtype=float)
    return (
        not msg.status_reason
        and z.size > 0
        and z.size == s.size == len(msg.t_rel_s)
        and bool(np.isfinite(z).all() and (s > 0.0).all() and np.isfinite(s).all())
        and bool(np.isfinite(np.asarray(msg.los_eci, dtype=float)).all())
    )


class AttitudeStage:
    """Stage ``attitude`` (see the module docstring)."""

    name = "attitude"
    input_topics = {"/gnss/diff_phase": DIFF_PHASE}
    output_topics = {
        "/attitude/batch": ATTITUDE_BATCH,
        "/attitude/quaternion": QUATERNION_STAMPED,
        "/attitude/angular_velocity": VECTOR3_STAMPED,
    }

    def __init__(self, config: AttitudeConfig | None = None) -> None:
        self.config = config or AttitudeConfig()
        self._settings = self.config.settings()
        self._arcs: list[_Arc] = []
        self._dropped: list[float] = []  # stamps of unusable arcs
        self._t_first: float | None = None
        self._next_batch = 0
        self._previous: tuple[float, BatchSolution] | None = None
        self._stream = BatchStream(self.config.batch_period_s)
        self._warm_up: WarmUp | None = None

    def start(self) -> None:
        """Start loading the batch's compiled kernels (numba, scipy.special: :func:`.batch.warm_up`)
        in a thread, ahead of the stream; once only (the stream's first arc starts it where nobody
        called this). ``spin-att process`` calls this once its worker processes are forked (a fork
        must not meet a thread in the middle of an import). The first batch joins it and raises,
        once, what it raised (that batch would meet the same fault; the stage goes on with the
        next); a stream that ends before its first batch joins it at ``finish()``, so the thread
        does not outlive the stream."""
        if self._warm_up is None:
            settings = self._settings
            self._warm_up = WarmUp(lambda: warm_up(settings), "attitude-warm-up")

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        """Buffer one arc; solve every batch whose window has closed."""
        t_stamp = ns_to_gps_s(stamp_ns(msg))
        if self._t_first is None:
            self._t_first = t_stamp
            self.start()
        if _usable(msg):
            t_rel = np.asarray(msg.t_rel_s, dtype=float)
            t_w, z_w, sigma_w = ARC_REDUCTIONS[self.config.arc_reduction](
                t_rel, np.asarray(msg.single_diff_range_m, dtype=float), np.asarray(msg.sigma_m, dtype=float),
                self.config.sample_correlation_time_s,
            )
            self._arcs.append(
                _Arc(
                    prn=int(msg.prn),
                    arc_id=int(msg.arc_id),
                    t_gps_s=t_stamp + np.array([t_w]),
                    t_span_gps_s=(t_stamp + float(t_rel.min()), t_stamp + float(t_rel.max())),
                    z_m=np.array([z_w]),
                    sigma_m=np.array([sigma_w]),
                    los_eci=np.asarray(msg.los_eci, dtype=float),
                    baseline_body_m=np.asarray(msg.baseline_body_m, dtype=float),
                    eci_epoch_gps_s=float(msg.eci_epoch_gps_s),
                    wavelength_m=float(msg.wavelength_m),
                )
            )
        else:
            self._dropped.append(t_stamp)
        out: list[Output] = []
        while t_stamp >= self._window_start(self._next_batch) + self.config.batch_length_s:
            out.extend(self._solve(self._next_batch))
        return out

    def finish(self) -> list[Output]:
        """Solve the batches still open whose window the stream covered (up to ``end_tolerance_s``)."""
        out: list[Output] = []
        last = max([a.t_span_gps_s[1] for a in self._arcs] + self._dropped, default=-math.inf)
        while self._window_start(self._next_batch) + self.config.batch_length_s <= last + self.config.end_tolerance_s:
            out.extend(self._solve(self._next_batch))
        if self._warm_up is not None:  # started; joined again where a batch waited for it already
            self._warm_up.join()
        return out + self._stream.finish()

    def _window_start(self, k: int) -> float:
        return (self._t_first if self._t_first is not None else math.inf) + k * self.config.batch_period_s

    def _solve(self, k: int) -> list[Output]:
        cfg = self.config
        error = self._warm_up.join() if self._warm_up is not None else None  # a failure is raised once
        if error is not None:
            raise RuntimeError(f"attitude: loading the batch's compiled kernels failed: {error}") from error
        start = self._window_start(k)
        end = start + cfg.batch_length_s
        t0 = start + cfg.epoch_offset
        self._next_batch = k + 1
        arcs = [a for a in self._arcs if a.t_span_gps_s[0] >= start and a.t_span_gps_s[1] <= end]
        dropped = sum(1 for t in self._dropped if start <= t < end)
        # Arcs that start before the next window are never needed again.
        self._arcs = [a for a in self._arcs if a.t_span_gps_s[0] >= self._window_start(k + 1)]
        self._dropped = [t for t in self._dropped if t >= self._window_start(k + 1)]
        prns = sorted({a.prn for a in arcs})
        reason = ""
        if len(prns) < cfg.min_satellites:
            reason = f"{len(prns)} satellites (< {cfg.min_satellites})"
        elif len(arcs) < cfg.min_arcs:
            reason = f"{len(arcs)} usable arcs (< {cfg.min_arcs})"
        if reason and dropped:
            reason += f"; {dropped} unusable arcs dropped"
        epoch = arcs[0].eci_epoch_gps_s if arcs else math.nan
        window_ns = (gps_s_to_ns(start), gps_s_to_ns(end))
        if reason:
            return [self._batch_msg(t0, epoch, None, arcs, len(prns), reason), *self._stream.batch(*window_ns, None)]
        sizes = [a.z_m.size for a in arcs]  # each arc's rows: its samples share its line of sight and baseline
        data = BatchData(
            t_rel_s=np.concatenate([a.t_gps_s for a in arcs]) - t0,
            z_m=np.concatenate([a.z_m for a in arcs]),
            sigma_m=np.hypot(np.concatenate([a.sigma_m for a in arcs]), cfg.phase_model_sigma_m),
            los_eci=np.repeat(np.array([a.los_eci for a in arcs], dtype=np.float64), sizes, axis=0),
            baseline_body_m=np.repeat(np.array([a.baseline_body_m for a in arcs], dtype=np.float64), sizes, axis=0),
            arc_index=np.repeat(np.arange(len(arcs), dtype=np.int64), sizes),
            wavelength_m=arcs[0].wavelength_m,
            prn=np.repeat(np.array([a.prn for a in arcs], dtype=np.int64), sizes),
        )
        extra: tuple[tuple[np.ndarray, np.ndarray], ...] = ()
        if cfg.seed_from_previous and self._previous is not None:
            t_prev, prev = self._previous
            prop = dynamics.propagate(prev.omega0_rad_s, [t0 - t_prev], self._settings.inertia_kg_m2, cfg.max_step_s)
            extra = ((dynamics.attitude(prev.q0, prop)[0], prop.omega_rad_s[0]),)
        sol = solve_batch(
            data, self._settings, np.random.default_rng([cfg.seed, k]), extra_starts=extra,
            extra_models=self.extra_models(start, end, t0, epoch),
        )
        self._previous = (t0, sol) if sol.converged else None
        out = [self._batch_msg(t0, epoch, sol, arcs, len(prns), sol.status_reason)]
        out.extend(self._stream.batch(*window_ns, self._histories(start, t0, sol) if sol.converged else None))
        return out

    def extra_models(self, start: float, end: float, t0: float, eci_epoch_gps_s: float) -> tuple[Any, ...]:
        """Further measurement models of the window ``[start, end]``, with times relative to the
        epoch ``t0`` (GPS s), for the batch (none here; the
        joint stage, :class:`spin_att_nodes.pipeline.mag_hci.JointAttitudeStage`, adds the
        magnetometer and HCI rows)."""
        return ()

    def _batch_msg(self, t0: float, epoch: float, sol: BatchSolution | None, arcs: list[_Arc], n_sats: int, reason: str) -> Output:
        t_ns = gps_s_to_ns(t0)
        if sol is not None:
            order = [sol.reference_arc] + [i for i in range(len(arcs)) if i != sol.reference_arc]
            q0, w0, cov = sol.q0, sol.omega0_rad_s, sol.covariance.reshape(-1)
            ints = sol.integers[order].astype(np.int32)
            extra = {
                "delta_rho0_m": sol.delta_rho0_m, "reference_prn": arcs[sol.reference_arc].prn, "cost": sol.cost,
                "iterations": sol.iterations, "restarts": sol.restarts, "ratio": sol.ratio, "success_rate": sol.success_rate,
                "converged": sol.converged,
            }
        else:
            order = list(range(len(arcs)))
            q0, w0, cov = np.full(4, np.nan), np.full(3, np.nan), np.full(36, np.nan)
            ints = np.zeros(len(arcs), dtype=np.int32)
            extra = {
                "delta_rho0_m": math.nan, "reference_prn": 0, "cost": math.nan, "iterations": 0, "restarts": 0, "ratio": math.nan,
                "success_rate": math.nan, "converged": False,
            }
        msg = msg_type(ATTITUDE_BATCH)(
            header=header(t_ns, "eci"),
            eci_epoch_gps_s=epoch,
            window_start_rel_s=-self.config.epoch_offset,
            window_end_rel_s=self.config.batch_length_s - self.config.epoch_offset,
            q0=msg_type("geometry_msgs/msg/Quaternion")(x=q0[0], y=q0[1], z=q0[2], w=q0[3]),
            omega0_body_rad_s=msg_type("geometry_msgs/msg/Vector3")(x=w0[0], y=w0[1], z=w0[2]),
            covariance=np.asarray(cov, dtype=float),
            arc_prns=np.array([arcs[i].prn for i in order], dtype=np.uint8),
            arc_ids=np.array([arcs[i].arc_id for i in order], dtype=np.uint32),
            integer_ambiguities=ints,
            num_measurements=int(sum(a.z_m.size for a in arcs)),
            num_satellites=n_sats,
            status_reason=reason,
            **extra,
        )
        return Output.stamped("/attitude/batch", ATTITUDE_BATCH, msg)

    def _histories(self, start: float, t0: float, sol: BatchSolution) -> list[Sample]:
        """The solution propagated both ways from t0 over the window, ``output_rate_hz`` from its start
        (:class:`BatchStream` publishes the part of it that this batch owns)."""
        cfg = self.config
        n = math.floor(cfg.batch_length_s * cfg.output_rate_hz + 1e-9)
        t_ns_all = gps_s_to_ns(start) + np.round(np.arange(n) / cfg.output_rate_hz * 1e9).astype(np.int64)
        t_rel = np.asarray((t_ns_all - gps_s_to_ns(t0)) * 1e-9, dtype=np.float64)
        prop = dynamics.propagate_two_sided(sol.omega0_rad_s, t_rel, self._settings.inertia_kg_m2, cfg.max_step_s)
        q = quat.normalize(dynamics.attitude(sol.q0, prop))
        out: list[Sample] = []
        q_cls, v_cls = msg_type("geometry_msgs/msg/Quaternion"), msg_type("geometry_msgs/msg/Vector3")
        for i in range(n):
            t_ns = int(t_ns_all[i])
            qi, wi = q[i], prop.omega_rad_s[i]
            out.append((t_ns, [
                Output.stamped("/attitude/quaternion", QUATERNION_STAMPED, msg_type(QUATERNION_STAMPED)(
                    header=header(t_ns, "eci"), quaternion=q_cls(x=qi[0], y=qi[1], z=qi[2], w=qi[3]))),
                Output.stamped("/attitude/angular_velocity", VECTOR3_STAMPED, msg_type(VECTOR3_STAMPED)(
                    header=header(t_ns, "body"), vector=v_cls(x=wi[0], y=wi[1], z=wi[2]))),
            ]))
        return out
