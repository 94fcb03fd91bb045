"""The magnetometer + HCI reference stage and the joint GPS + magnetometer + HCI stage (issue 7).

``mag_hci`` (:class:`MagHciStage`): the paper's independent attitude reference.

| topic | type | direction | meaning |
|---|---|---|---|
| ``/mag/field`` | sensor_msgs/MagneticField | in | body-frame field, tesla |
| ``/hci/crossings`` | spin_att_msgs/HorizonCrossing | in | Earth-limb crossing times, edge, boresight, timing sigma |
| ``/nav/receiver_state`` | spin_att_msgs/ReceiverState | in | rocket position (IGRF location, Earth angular radius) |
| ``/attitude/mag_hci/batch`` | spin_att_msgs/AttitudeBatch | out | q0, omega0 at the batch epoch, covariance, quality |
| ``/attitude/mag_hci/quaternion`` | geometry_msgs/QuaternionStamped | out | propagated attitude (eci), ``output_rate_hz``, one stream |

Batches are ``batch_length_s`` long every ``batch_period_s`` from the first receiver state (the
first magnetometer sample if there is none); the epoch t0 of a batch is the middle of its
window (``header.stamp``; ``window_start_rel_s = -batch_length_s / 2``), where a torque-free fit
of a slowly changing motion is best. A batch is solved once every input stream has a message
stamped after its window end plus ``position_margin_s`` (or at ``finish()``), so the output does
not depend on how the topics interleave. The random starts of batch k come from
``numpy.random.default_rng([seed, k])``. ``eci`` is the frame of ``eci_epoch_gps_s`` (< 0: the
first receiver state's stamp; the GPS chain takes the first burst's, the same instant on
simulated bags). Every batch carries its epoch, and the report and the scoring tools compare
solutions of different epochs in one frame (:func:`..gnss.frames.eci_epoch_change_quaternion`).

Bad input degrades the batch with a stated ``status_reason`` and never stops the stage: no
receiver state near the window, fewer than ``min_mag_bins`` magnetometer bins (dropouts), fewer
than ``min_crossings`` HCI crossings (missing pulses: the rotation about the field line is then
unobservable), non-finite samples (dropped), spurious pulses (rejected, counted in the reason).

``attitude_joint`` (:class:`JointAttitudeStage`): the GPS batch of
:class:`~spin_att_nodes.pipeline.attitude.AttitudeStage` with the magnetometer and HCI rows of
the same window as extra measurement models (:func:`.batch.solve_batch` ``extra_models``),
published on ``/attitude/joint/batch``, ``/attitude/joint/quaternion`` and
``/attitude/joint/angular_velocity``. Its parameters are the attitude node's plus the
magnetometer / HCI ones below. Phase arcs are held back until the sensor streams have passed
them, so the joint result does not depend on interleaving either; when the sensors are absent
the joint batch is the GPS batch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.attitude import dynamics, mag_hci
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude.batch import EstimatorSettings
from spin_att_nodes.gnss.receiver_path import ReceiverPath
from spin_att_nodes.io.convert import ReceiverState, gps_s_to_ns, ns_to_gps_s, receiver_state_from_msg
from spin_att_nodes.io.typestore import header, msg_type, stamp_ns
from spin_att_nodes.pipeline.attitude import (
    ATTITUDE_BATCH,
    DIFF_PHASE,
    QUATERNION_STAMPED,
    VECTOR3_STAMPED,
    AttitudeConfig,
    AttitudeStage,
)
from spin_att_nodes.pipeline.stage import Output
from spin_att_nodes.pipeline.stream import BatchStream, Sample

MAGNETIC_FIELD = "sensor_msgs/msg/MagneticField"
HORIZON_CROSSING = "spin_att_msgs/msg/HorizonCrossing"
RECEIVER_STATE = "spin_att_msgs/msg/ReceiverState"
SENSOR_TOPICS = {"/mag/field": MAGNETIC_FIELD, "/hci/crossings": HORIZON_CROSSING, "/nav/receiver_state": RECEIVER_STATE}


@dataclass(frozen=True)
class SensorParams:
    """Magnetometer / HCI model parameters shared by ``mag_hci`` and ``attitude_joint``."""

    mag_noise_sigma_t: float = field(default=5e-8, metadata={"description": "magnetometer white noise 1-sigma per axis and sample, T"})
    mag_bias_sigma_t: float = field(default=2e-7, metadata={"description": "prior 1-sigma of the constant body-frame bias per axis, T (0: none)"})
    mag_model_sigma_t: float = field(
        default=5e-8, metadata={"description": "model error per bin, T (unmodelled torques, IGRF vs real field, scale)"}
    )
    mag_bin_s: float = field(default=0.1, metadata={"description": "magnetometer samples are averaged in bins of this length, s"})
    min_mag_bins: int = field(default=10, metadata={"description": "fewer magnetometer bins in a batch: not converged"})
    hci_horizon_altitude_m: float = field(default=40000.0, metadata={"description": "height of the sensed horizon above the ellipsoid, m"})
    hci_min_rate_rad_s: float = field(default=0.05, metadata={"description": "floor of |d nadir angle / dt| in the time residual, rad/s"})
    min_crossings: int = field(default=2, metadata={"description": "fewer HCI crossings in a batch: not converged"})
    outlier_sigma: float = field(default=5.0, metadata={"description": "HCI crossing time residual (sigmas) above which it is rejected"})
    position_margin_s: float = field(default=2.0, metadata={"description": "receiver states this far outside the window join its path, s"})
    eci_epoch_gps_s: float = field(default=-1.0, metadata={"description": "eci epoch, GPS s (< 0: first receiver state; joint: the phases' epoch)"})
    # consider terms of the sensor models (attitude/mag_hci.py): the knowledge section's 1-sigmas, 0 leaves a term out
    field_model_sigma_t: float = field(default=0.0, metadata={"description": "field beyond IGRF, 1-sigma per eci axis over a batch, T"})
    mag_scale_sigma: float = field(default=0.0, metadata={"description": "magnetometer scale factors, 1-sigma, relative"})
    mag_nonorthogonality_sigma_deg: float = field(default=0.0, metadata={"description": "magnetometer non-orthogonality, 1-sigma, deg"})
    mag_misalignment_sigma_deg: float = field(default=0.0, metadata={"description": "magnetometer to body misalignment per axis, 1-sigma, deg"})
    mag_soft_iron_sigma: float = field(default=0.0, metadata={"description": "soft iron per matrix element, 1-sigma, relative"})
    mag_time_tag_sigma_s: float = field(default=0.0, metadata={"description": "magnetometer time tag against GPS time, 1-sigma, s"})
    hci_boresight_sigma_deg: float = field(default=0.0, metadata={"description": "HCI boresight per tilt axis, 1-sigma, deg"})
    hci_horizon_sigma_m: float = field(default=0.0, metadata={"description": "horizon altitude over a batch, 1-sigma, m"})
    hci_horizon_variation_sigma_m: float = field(
        default=0.0, metadata={"description": "horizon altitude's variation with the crossing's azimuth az: 1-sigma of each of "
                               "a, b in a cos(az) + b sin(az), m"}
    )
    hci_timing_bias_sigma_s: float = field(default=0.0, metadata={"description": "HCI timing bias, 1-sigma, s"})

    def check_sensor_params(self) -> None:
        """Raise a one-line ValueError naming the first bad field."""
        checks = [
            ("mag_noise_sigma_t", self.mag_noise_sigma_t > 0.0, "> 0"),
            ("mag_bias_sigma_t", self.mag_bias_sigma_t >= 0.0, ">= 0"),
            ("mag_model_sigma_t", self.mag_model_sigma_t >= 0.0, ">= 0"),
            ("mag_bin_s", self.mag_bin_s > 0.0, "> 0"),
            ("min_mag_bins", self.min_mag_bins >= 1, ">= 1"),
            ("hci_min_rate_rad_s", self.hci_min_rate_rad_s > 0.0, "> 0"),
            ("min_crossings", self.min_crossings >= 0, ">= 0"),
            ("outlier_sigma", self.outlier_sigma > 0.0, "> 0"),
            ("position_margin_s", self.position_margin_s >= 0.0, ">= 0"),
        ] + [(name, getattr(self, name) >= 0.0, ">= 0") for name in SENSOR_CONSIDER_PARAMS]
        for name, ok, what in checks:
            if not (ok and math.isfinite(float(getattr(self, name)))):
                raise ValueError(f"{name}: must be {what}, got {getattr(self, name)!r}")

    def sensor_consider(self) -> mag_hci.ConsiderSigmas:
        """The sensor models' consider terms in the estimator's units (rad)."""
        rad = math.radians
        return mag_hci.ConsiderSigmas(
            field_model_t=self.field_model_sigma_t, mag_scale=self.mag_scale_sigma,
            mag_nonorthogonality_rad=rad(self.mag_nonorthogonality_sigma_deg),
            mag_misalignment_rad=rad(self.mag_misalignment_sigma_deg), mag_soft_iron=self.mag_soft_iron_sigma,
            mag_time_tag_s=self.mag_time_tag_sigma_s, hci_boresight_rad=rad(self.hci_boresight_sigma_deg),
            hci_horizon_altitude_m=self.hci_horizon_sigma_m, hci_horizon_variation_m=self.hci_horizon_variation_sigma_m,
            hci_timing_bias_s=self.hci_timing_bias_sigma_s,
        )


SENSOR_CONSIDER_PARAMS = (
    "field_model_sigma_t", "mag_scale_sigma", "mag_nonorthogonality_sigma_deg", "mag_misalignment_sigma_deg",
    "mag_soft_iron_sigma", "mag_time_tag_sigma_s", "hci_boresight_sigma_deg", "hci_horizon_sigma_m",
    "hci_horizon_variation_sigma_m", "hci_timing_bias_sigma_s",
)
"""The sensor models' consider terms (the knowledge section's 1-sigmas)."""


@dataclass(frozen=True)
class MagHciConfig(SensorParams):
    """Parameters of the ``mag_hci`` node (SI units in the names). Defaults: the nominal values of mica_realistic (never its drawn truth)."""

    inertia_kg_m2: tuple[float, ...] = field(
        default=(5.2, 5.0, 1.1), metadata={"description": "body inertia J: 3 principal moments or 9 row-major values, kg m^2"}
    )
    spin_period_s: float = field(default=1.0 / 0.3, metadata={"description": "nominal spin period, s (starts)"})
    spin_axis_body: tuple[float, ...] = field(default=(0.0, 0.0, 1.0), metadata={"description": "nominal spin direction in body (signed)"})
    batch_length_s: float = field(default=6.0, metadata={"description": "batch window length, s"})
    batch_period_s: float = field(default=4.0, metadata={"description": "spacing of the batch epochs, s"})
    seed: int = field(default=0, metadata={"description": "seed of the random starts (per batch: [seed, batch index])"})
    screen_starts: int = field(default=512, metadata={"description": "random starts drawn and ranked by cost per batch"})
    lm_starts: int = field(default=3, metadata={"description": "best-ranked starts iterated (per stage)"})
    field_rotation_starts: int = field(default=36, metadata={"description": "turns about the field line ranked by cost"})
    max_iterations: int = field(default=40, metadata={"description": "LM iterations per start at most"})
    chi2_probability: float = field(default=0.999, metadata={"description": "chi-square quantile that accepts a minimum"})
    max_step_s: float = field(default=dynamics.DEFAULT_MAX_STEP_S, metadata={"description": "RK4 step bound, s"})
    output_rate_hz: float = field(default=20.0, metadata={"description": "rate of the propagated attitude history, Hz"})
    # consider terms (attitude/consider.py): the knowledge section's 1-sigmas, 0 leaves a term out
    inertia_sigma_fraction: float = field(default=0.0, metadata={"description": "1-sigma of each principal moment, relative"})
    principal_axis_sigma_deg: float = field(default=0.0, metadata={"description": "1-sigma of the principal axes per axis, deg"})

    def __post_init__(self) -> None:
        self.check_sensor_params()
        checks = [
            ("inertia_kg_m2", len(self.inertia_kg_m2) in (3, 9), "3 or 9 values"),
            ("spin_period_s", math.isfinite(self.spin_period_s) and self.spin_period_s > 0.0, "finite and > 0"),
            ("spin_axis_body", len(self.spin_axis_body) == 3 and np.linalg.norm(self.spin_axis_body) > 0.0, "a non-zero 3-vector"),
            ("batch_length_s", self.batch_length_s > 0.0, "> 0"),
            ("batch_period_s", self.batch_period_s > 0.0, "> 0"),
            ("screen_starts", self.screen_starts >= 1, ">= 1"),
            ("lm_starts", 1 <= self.lm_starts <= self.screen_starts, "in 1..screen_starts"),
            ("field_rotation_starts", self.field_rotation_starts >= 1, ">= 1"),
            ("max_iterations", self.max_iterations >= 1, ">= 1"),
            ("chi2_probability", 0.0 < self.chi2_probability < 1.0, "in (0, 1)"),
            ("max_step_s", self.max_step_s > 0.0, "> 0"),
            ("output_rate_hz", self.output_rate_hz > 0.0, "> 0"),
            ("inertia_sigma_fraction", 0.0 <= self.inertia_sigma_fraction < 0.5, "in [0, 0.5)"),
            ("principal_axis_sigma_deg", 0.0 <= self.principal_axis_sigma_deg < 10.0, "in [0, 10)"),
        ]
        for name, ok, what in checks:
            if not ok:
                raise ValueError(f"{name}: must be {what}, got {getattr(self, name)!r}")
        dynamics.validate_inertia(self.inertia_matrix())

    def consider_sigmas(self) -> mag_hci.ConsiderSigmas:
        """The consider terms in the estimator's units (rad)."""
        return replace(self.sensor_consider(), inertia_fraction=self.inertia_sigma_fraction,
                       principal_axis_rad=math.radians(self.principal_axis_sigma_deg))

    def inertia_matrix(self) -> NDArray[np.float64]:
        j = np.asarray(self.inertia_kg_m2, dtype=float)
        return np.diag(j) if j.size == 3 else j.reshape(3, 3)

    def settings(self) -> mag_hci.MagHciSettings:
        """The estimator settings these parameters describe."""
        return mag_hci.MagHciSettings(
            inertia_kg_m2=self.inertia_matrix(), spin_period_s=self.spin_period_s,
            spin_axis_body=np.asarray(self.spin_axis_body, dtype=float), max_step_s=self.max_step_s,
            screen_starts=self.screen_starts, lm_starts=self.lm_starts, field_rotation_starts=self.field_rotation_starts,
            max_iterations=self.max_iterations, chi2_probability=self.chi2_probability,
            outlier_sigma=self.outlier_sigma, min_crossings=self.min_crossings, consider=self.consider_sigmas(),
        )


class SensorBuffer:
    """Buffered magnetometer, HCI and receiver-state messages, and the models of a window."""

    def __init__(self, params: SensorParams) -> None:
        self.params = params
        self.mag_ns: list[int] = []
        self.mag_t: list[tuple[float, float, float]] = []
        self.hci: list[tuple[int, NDArray[np.float64], int, float]] = []  # t_ns, boresight, edge, sigma
        self.states: list[tuple[int, ReceiverState]] = []
        self.last_ns = dict.fromkeys(SENSOR_TOPICS, -1)
        self.first_state_ns: int | None = None
        self.first_mag_ns: int | None = None

    def add(self, topic: str, msg: Any) -> None:
        """Buffer one sensor message (bad values: the message is dropped, the stream advances)."""
        t_ns = stamp_ns(msg)
        self.last_ns[topic] = max(self.last_ns[topic], t_ns)
        if topic == "/mag/field":
            f = msg.magnetic_field
            b = (float(f.x), float(f.y), float(f.z))  # 6000 a minute: no small arrays per message
            if self.first_mag_ns is None:
                self.first_mag_ns = t_ns
            if math.isfinite(b[0]) and math.isfinite(b[1]) and math.isfinite(b[2]):
                self.mag_ns.append(t_ns)
                self.mag_t.append(b)
        elif topic == "/hci/crossings":
            bore = np.asarray(msg.boresight_body, dtype=float)
            sigma = float(msg.timing_sigma_s)
            if np.all(np.isfinite(bore)) and np.linalg.norm(bore) > 0.0 and sigma > 0.0 and int(msg.edge) in (0, 1):
                self.hci.append((t_ns, bore / np.linalg.norm(bore), int(msg.edge), sigma))
        else:
            state = receiver_state_from_msg(msg)
            if self.first_state_ns is None:
                self.first_state_ns = t_ns
            if np.all(np.isfinite(state.position_ecef_m)) and np.all(np.isfinite(state.velocity_ecef_m_s)):
                self.states.append((t_ns, state))

    def passed(self, t_ns: int) -> bool:
        """True when every sensor stream has a message stamped after ``t_ns``."""
        return all(last > t_ns for last in self.last_ns.values())

    def prune(self, t_ns: int) -> None:
        """Forget everything stamped before ``t_ns`` (keeping the position-fit margin)."""
        keep = t_ns - int(self.params.position_margin_s * 1e9)
        i = int(np.searchsorted(np.asarray(self.mag_ns, dtype=np.int64), t_ns)) if self.mag_ns else 0
        self.mag_ns, self.mag_t = self.mag_ns[i:], self.mag_t[i:]
        self.hci = [h for h in self.hci if h[0] >= t_ns]
        self.states = [s for s in self.states if s[0] >= keep]

    def models(
        self, t0_ns: int, t1_ns: int, epoch_ns: int, eci_epoch_gps_s: float
    ) -> tuple[mag_hci.MagModel | None, mag_hci.HciModel | None, list[str]]:
        """The models of the window ``[t0, t1]`` with times relative to ``epoch_ns``, and the
        reasons why a model is missing or thin (empty when both are complete)."""
        p = self.params
        margin = int(p.position_margin_s * 1e9)
        st = [(t, r) for t, r in self.states if t0_ns - margin <= t <= t1_ns + margin]
        reasons: list[str] = []
        if not st:
            return None, None, ["no /nav/receiver_state in or near the window: rocket position unknown"]
        path = ReceiverPath.from_states([s for _, s in st])
        t_ref_gps_s = ns_to_gps_s(epoch_ns)
        mag = None
        sel = [i for i, t in enumerate(self.mag_ns) if t0_ns <= t <= t1_ns]
        if sel:
            t_rel = np.array([(self.mag_ns[i] - epoch_ns) * 1e-9 for i in sel])
            mag = mag_hci.build_mag_model(
                t_rel, np.array([self.mag_t[i] for i in sel]), path, t_ref_gps_s, eci_epoch_gps_s,
                p.mag_noise_sigma_t, p.mag_bias_sigma_t, p.mag_bin_s, p.mag_model_sigma_t,
            )
        n_bins = 0 if mag is None else mag.t_rel_s.size
        if n_bins < p.min_mag_bins:
            reasons.append(f"{n_bins} magnetometer bins (< {p.min_mag_bins}): magnetometer dropout")
            mag = None
        cross = [h for h in self.hci if t0_ns <= h[0] <= t1_ns]
        hci = None
        if cross:
            hci = mag_hci.build_hci_model(
                np.array([(h[0] - epoch_ns) * 1e-9 for h in cross]), np.array([h[1] for h in cross]),
                np.array([h[2] for h in cross], dtype=np.int64), np.array([h[3] for h in cross]),
                path, t_ref_gps_s, eci_epoch_gps_s, p.hci_horizon_altitude_m, p.hci_min_rate_rad_s,
            )
        if len(cross) < p.min_crossings:
            reasons.append(f"{len(cross)} HCI crossing(s) (< {p.min_crossings})")
        return mag, hci, reasons


def _vec(v: NDArray[np.float64]) -> Any:
    return msg_type("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(q: NDArray[np.float64]) -> Any:
    return msg_type("geometry_msgs/msg/Quaternion")(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


class MagHciStage:
    """Stage ``mag_hci`` (see the module docstring)."""

    name = "mag_hci"
    input_topics = dict(SENSOR_TOPICS)
    output_topics = {"/attitude/mag_hci/batch": ATTITUDE_BATCH, "/attitude/mag_hci/quaternion": QUATERNION_STAMPED}

    def __init__(self, config: MagHciConfig | None = None) -> None:
        self.config = config or MagHciConfig()
        self._settings = self.config.settings()
        self._buf = SensorBuffer(self.config)
        self._next = 0
        self._stream = BatchStream(self.config.batch_period_s)

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        """Buffer one sensor message; solve every batch all streams have passed."""
        self._buf.add(topic, msg)
        out: list[Output] = []
        margin = int(self.config.position_margin_s * 1e9)
        while self._start_ns() is not None and self._buf.passed(self._window(self._next)[1] + margin):
            out.extend(self._solve(self._next))
        return out

    def finish(self) -> list[Output]:
        """Solve the remaining batches whose window ends before the last sensor message."""
        out: list[Output] = []
        last = max(self._buf.last_ns.values())
        while self._start_ns() is not None and self._window(self._next)[1] <= last:
            out.extend(self._solve(self._next))
        return out + self._stream.finish()

    def _start_ns(self) -> int | None:
        """Batch alignment: the first receiver state (the only one on_message can see, since a
        batch waits for every stream); at finish() without any, the first magnetometer sample."""
        b = self._buf
        return b.first_state_ns if b.first_state_ns is not None else b.first_mag_ns

    def _window(self, k: int) -> tuple[int, int]:
        start = self._start_ns()
        if start is None:  # callers check _start_ns() first
            raise RuntimeError("mag_hci: no receiver state or magnetometer sample to align the batches to yet")
        t0 = start + round(k * self.config.batch_period_s * 1e9)
        return t0, t0 + round(self.config.batch_length_s * 1e9)

    def _solve(self, k: int) -> list[Output]:
        cfg = self.config
        self._next = k + 1
        t0, t1 = self._window(k)
        epoch_ns = (t0 + t1) // 2
        first = self._buf.first_state_ns
        eci_epoch = cfg.eci_epoch_gps_s if cfg.eci_epoch_gps_s >= 0.0 else (ns_to_gps_s(first) if first is not None else math.nan)
        mag, hci, reasons = self._buf.models(t0, t1, epoch_ns, eci_epoch)
        self._buf.prune(self._window(k + 1)[0])
        sol = None
        if mag is not None:
            try:
                sol = mag_hci.solve_mag_hci(mag, hci, self._settings, np.random.default_rng([cfg.seed, k]))
            except mag_hci.MagHciError as exc:
                reasons.append(str(exc))
        converged = sol is not None and sol.converged
        if sol is not None and not converged:
            reasons.append(sol.status_reason)
            if sol.crossings_rejected:
                reasons.append(f"{sol.crossings_rejected} HCI crossing(s) rejected as outliers")
        reason = "" if converged else "; ".join(dict.fromkeys(r for r in reasons if r))
        out = [self._batch_msg(epoch_ns, eci_epoch, sol, converged, reason, hci)]
        history = self._history(t0, t1, epoch_ns, sol) if converged and sol is not None else None
        return out + self._stream.batch(t0, t1, history)

    def _batch_msg(
        self, epoch_ns: int, eci_epoch: float, sol: mag_hci.MagHciSolution | None, converged: bool, reason: str,
        hci: mag_hci.HciModel | None,
    ) -> Output:
        half = 0.5 * self.config.batch_length_s
        nan4, nan3 = np.full(4, np.nan), np.full(3, np.nan)
        msg = msg_type(ATTITUDE_BATCH)(
            header=header(epoch_ns, "eci"),
            eci_epoch_gps_s=eci_epoch,
            window_start_rel_s=-half,
            window_end_rel_s=half,
            q0=_quat(sol.q0 if sol is not None else nan4),
            omega0_body_rad_s=_vec(sol.omega0_rad_s if sol is not None else nan3),
            covariance=(sol.covariance if sol is not None else np.full((6, 6), np.nan)).reshape(-1).astype(float),
            delta_rho0_m=math.nan,
            arc_prns=np.zeros(0, dtype=np.uint8),
            arc_ids=np.zeros(0, dtype=np.uint32),
            integer_ambiguities=np.zeros(0, dtype=np.int32),
            reference_prn=0,
            cost=sol.cost if sol is not None else math.nan,
            iterations=sol.iterations if sol is not None else 0,
            restarts=sol.restarts if sol is not None else 0,
            ratio=math.nan,
            success_rate=math.nan,
            num_measurements=sol.num_measurements if sol is not None else 0,
            num_satellites=0,
            converged=converged,
            status_reason=reason,
        )
        return Output.stamped("/attitude/mag_hci/batch", ATTITUDE_BATCH, msg)

    def _history(self, t0: int, t1: int, epoch_ns: int, sol: mag_hci.MagHciSolution) -> list[Sample]:
        cfg = self.config
        step_ns = round(1e9 / cfg.output_rate_hz)
        first = -((epoch_ns - t0) // step_ns)
        t_ns = epoch_ns + step_ns * np.arange(first, (t1 - epoch_ns) // step_ns + 1)
        t_rel = np.asarray((t_ns - epoch_ns) * 1e-9, dtype=np.float64)
        prop = dynamics.propagate_two_sided(sol.omega0_rad_s, t_rel, self._settings.inertia_kg_m2, cfg.max_step_s)
        q = quat.normalize(dynamics.attitude(sol.q0, prop))
        cls = msg_type(QUATERNION_STAMPED)
        return [
            (int(t), [Output.stamped("/attitude/mag_hci/quaternion", QUATERNION_STAMPED,
                                     cls(header=header(int(t), "eci"), quaternion=_quat(qi)))])
            for t, qi in zip(t_ns, q, strict=True)
        ]


@dataclass(frozen=True)
class JointAttitudeConfig(AttitudeConfig, SensorParams):
    """Parameters of the ``attitude_joint`` node: the attitude node's plus the sensor models'.

    The batch epoch is the window middle, as for ``mag_hci``, so the magnetometer model error
    per bin is ``mag_hci``'s too (on the default bag: joint mean NEES 1.24; it was 9.5 with the
    window-start epoch, where unmodelled torques bend the torque-free fit most).
    """

    def __post_init__(self) -> None:
        AttitudeConfig.__post_init__(self)
        self.check_sensor_params()

    def settings(self) -> EstimatorSettings:
        """The GPS batch's settings plus the sensor models' consider terms."""
        return replace(AttitudeConfig.settings(self), extra_consider=self.sensor_consider())


JOINT_TOPICS = {
    "/attitude/batch": "/attitude/joint/batch",
    "/attitude/quaternion": "/attitude/joint/quaternion",
    "/attitude/angular_velocity": "/attitude/joint/angular_velocity",
}


class JointAttitudeStage(AttitudeStage):
    """Stage ``attitude_joint``: the GPS batch plus magnetometer and HCI rows (module docstring)."""

    name = "attitude_joint"
    input_topics = {"/gnss/diff_phase": DIFF_PHASE, **SENSOR_TOPICS}
    output_topics = {
        "/attitude/joint/batch": ATTITUDE_BATCH,
        "/attitude/joint/quaternion": QUATERNION_STAMPED,
        "/attitude/joint/angular_velocity": VECTOR3_STAMPED,
    }

    def __init__(self, config: JointAttitudeConfig | None = None) -> None:
        self.joint_config = config or JointAttitudeConfig()
        super().__init__(self.joint_config)
        self._buf = SensorBuffer(self.joint_config)
        self._pending: list[tuple[Any, int]] = []

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        """Sensor messages are buffered; phase arcs go to the GPS batch once the sensors passed them."""
        if topic == "/gnss/diff_phase":
            self._pending.append((msg, log_time_ns))
        else:
            self._buf.add(topic, msg)
        return self._release(final=False)

    def finish(self) -> list[Output]:
        """Release every held arc, then flush the GPS batches."""
        out = self._release(final=True)
        return out + self._rename(super().finish())

    def _release(self, final: bool) -> list[Output]:
        out: list[Output] = []
        margin = int(self.joint_config.position_margin_s * 1e9)
        while self._pending and (final or self._buf.passed(stamp_ns(self._pending[0][0]) + margin)):
            msg, t_ns = self._pending.pop(0)
            out.extend(self._rename(super().on_message("/gnss/diff_phase", msg, t_ns)))
        return out

    @staticmethod
    def _rename(outputs: list[Output]) -> list[Output]:
        return [Output(JOINT_TOPICS[o.topic], o.typename, o.msg, o.log_time_ns) for o in outputs]

    def extra_models(self, start: float, end: float, t0: float, eci_epoch_gps_s: float) -> tuple[mag_hci.MeasurementModel, ...]:
        """The magnetometer and HCI rows of the window ``[start, end]`` (GPS s), relative to the epoch t0."""
        eci_epoch = self.joint_config.eci_epoch_gps_s if self.joint_config.eci_epoch_gps_s >= 0.0 else eci_epoch_gps_s
        mag, hci, _ = self._buf.models(gps_s_to_ns(start), gps_s_to_ns(end), gps_s_to_ns(t0), eci_epoch)
        self._buf.prune(gps_s_to_ns(start + self.config.batch_period_s))
        return tuple(m for m in (mag, hci) if m is not None and m.t_rel_s.size)
