"""Message <-> numpy conversion at the bag boundary (typestore messages; rclpy ones read alike).

Readers use ``getattr`` only, so a message from rclpy and one from the rosbags typestore give the
same result. Times: int ns at the bag boundary, float GPS seconds inside (docs/architecture.md).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.gnss.ephemeris import Ephemeris
from spin_att_nodes.io.typestore import header, msg_type, stamp_ns

if TYPE_CHECKING:  # imported where used: the smoother pulls in scipy.sparse, which the tracker,
    # diff_phase and frames nodes (and process's start-up) would pay for (0.3 s each)
    from spin_att_nodes.attitude.smoother import SmootherSolution

NS_PER_S = 1_000_000_000
GPS_EPHEMERIS = "spin_att_msgs/msg/GpsEphemeris"
RECEIVER_STATE = "spin_att_msgs/msg/ReceiverState"
_INT_FIELDS = {"prn", "week", "iode", "iodc", "health"}


def gps_s_to_ns(t_gps_s: float) -> int:
    """Float GPS seconds to int ns, exact for the float given (seconds and fraction split first)."""
    whole = float(np.floor(t_gps_s))
    return int(whole) * NS_PER_S + round((t_gps_s - whole) * NS_PER_S)


def ns_to_gps_s(t_ns: int) -> float:
    """Int ns to float GPS seconds (nearest float)."""
    whole, frac = divmod(int(t_ns), NS_PER_S)
    return whole + frac / NS_PER_S


def ephemeris_to_msg(eph: Ephemeris) -> Any:
    """A typestore ``spin_att_msgs/msg/GpsEphemeris``, header stamped at toe, frame "ecef"."""
    fields = dataclasses.asdict(eph)
    return msg_type(GPS_EPHEMERIS)(header=header(gps_s_to_ns(eph.toe_gps_s), "ecef"), **fields)


def ephemeris_from_msg(msg: Any) -> Ephemeris:
    """An :class:`Ephemeris` from a GpsEphemeris message (typestore or rclpy).

    Raises:
        EphemerisError: a field is out of range (e.g. PRN 0).
    """
    values: dict[str, Any] = {
        f.name: (int(getattr(msg, f.name)) if f.name in _INT_FIELDS else float(getattr(msg, f.name)))
        for f in dataclasses.fields(Ephemeris)
    }
    return Ephemeris(**values)


@dataclass(frozen=True)
class ReceiverState:
    """Secondary-receiver navigation solution (``spin_att_msgs/msg/ReceiverState``)."""

    t_gps_s: float
    position_ecef_m: NDArray[np.float64]
    """(3,) WGS-84 ECEF position, m."""
    velocity_ecef_m_s: NDArray[np.float64]
    """(3,) ECEF velocity, m/s."""
    clock_bias_s: float
    clock_drift_s_s: float
    position_covariance_m2: NDArray[np.float64]
    """(3, 3) ECEF position covariance, m^2."""
    velocity_covariance_m2_s2: NDArray[np.float64]
    """(3, 3) ECEF velocity covariance, m^2/s^2."""


def _vec(value: ArrayLike, size: int, name: str) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.size != size or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected {size} finite values, got shape {np.shape(value)}")
    return arr


def receiver_state_to_msg(
    t_ns: int,
    pos_ecef_m: ArrayLike,
    vel_ecef_m_s: ArrayLike,
    clock_bias_s: float,
    clock_drift_s_s: float,
    pos_cov_m2: ArrayLike,
    vel_cov: ArrayLike,
) -> Any:
    """A typestore ``spin_att_msgs/msg/ReceiverState`` stamped at ``t_ns``, frame "ecef".

    ``pos_cov_m2`` and ``vel_cov`` (m^2/s^2) are 3x3 (stored row-major).

    Raises:
        ValueError: an input has the wrong size or is not finite (names the argument).
    """
    return msg_type(RECEIVER_STATE)(
        header=header(int(t_ns), "ecef"),
        position_ecef_m=_vec(pos_ecef_m, 3, "pos_ecef_m"),
        velocity_ecef_m_s=_vec(vel_ecef_m_s, 3, "vel_ecef_m_s"),
        clock_bias_s=float(clock_bias_s),
        clock_drift_s_s=float(clock_drift_s_s),
        position_covariance_m2=_vec(pos_cov_m2, 9, "pos_cov_m2"),
        velocity_covariance_m2_s2=_vec(vel_cov, 9, "vel_cov"),
    )


def receiver_state_from_msg(msg: Any) -> ReceiverState:
    """A :class:`ReceiverState` from a ReceiverState message (typestore or rclpy)."""
    return ReceiverState(
        t_gps_s=ns_to_gps_s(stamp_ns(msg)),
        position_ecef_m=np.array(msg.position_ecef_m, dtype=np.float64),
        velocity_ecef_m_s=np.array(msg.velocity_ecef_m_s, dtype=np.float64),
        clock_bias_s=float(msg.clock_bias_s),
        clock_drift_s_s=float(msg.clock_drift_s_s),
        position_covariance_m2=np.array(msg.position_covariance_m2, dtype=np.float64).reshape(3, 3),
        velocity_covariance_m2_s2=np.array(msg.velocity_covariance_m2_s2, dtype=np.float64).reshape(3, 3),
    )


RF_BURST = "spin_att_msgs/msg/RfBurst"
ENCODING_REAL = 0
ENCODING_COMPLEX = 1


def rf_burst_to_msg(
    t_ns: int,
    burst_index: int,
    eci_epoch_gps_s: float,
    sample_rate_hz: float,
    center_frequency_hz: float,
    if_frequency_hz: float,
    bits_per_sample: int,
    antenna_ids: list[str],
    antenna_positions_body_m: ArrayLike,
    samples: ArrayLike,
) -> Any:
    """A typestore ``spin_att_msgs/msg/RfBurst`` stamped at its first sample, frame "body".

    ``samples`` is int8, shape (n_antennas, n) for real samples or (n_antennas, n, 2) holding
    I, Q for complex ones (the encoding follows from the shape). ``antenna_positions_body_m``
    is (n_antennas, 3).

    Raises:
        ValueError: shapes disagree with ``antenna_ids`` or the samples are not int8.
    """
    arr = np.asarray(samples)
    n_ant = len(antenna_ids)
    if arr.dtype != np.int8 or arr.ndim not in (2, 3) or arr.shape[0] != n_ant or (arr.ndim == 3 and arr.shape[2] != 2):
        raise ValueError(f"samples: expected int8 (n_antennas={n_ant}, n[, 2]), got {arr.dtype} {arr.shape}")
    positions = _vec(antenna_positions_body_m, 3 * n_ant, "antenna_positions_body_m")
    return msg_type(RF_BURST)(
        header=header(int(t_ns), "body"),
        burst_index=int(burst_index),
        eci_epoch_gps_s=float(eci_epoch_gps_s),
        sample_rate_hz=float(sample_rate_hz),
        center_frequency_hz=float(center_frequency_hz),
        if_frequency_hz=float(if_frequency_hz),
        encoding=ENCODING_COMPLEX if arr.ndim == 3 else ENCODING_REAL,
        bits_per_sample=int(bits_per_sample),
        antenna_ids=list(antenna_ids),
        antenna_positions_body_m=positions,
        samples_per_antenna=int(arr.shape[1]),
        samples=np.ascontiguousarray(arr).reshape(-1),
    )


def rf_burst_samples(msg: Any) -> NDArray[np.int8]:
    """The samples of an RfBurst message: (n_antennas, n) real or (n_antennas, n, 2) I, Q int8.

    Raises:
        ValueError: the sample count does not match ``samples_per_antenna`` and the antenna
            count, or the encoding is unknown.
    """
    n_ant = len(msg.antenna_ids)
    n = int(msg.samples_per_antenna)
    if int(msg.encoding) not in (ENCODING_REAL, ENCODING_COMPLEX):
        raise ValueError(f"encoding: unknown RfBurst encoding {int(msg.encoding)}")
    per = 2 if int(msg.encoding) == ENCODING_COMPLEX else 1
    data = np.asarray(msg.samples, dtype=np.int8)
    if data.size != n_ant * n * per:
        raise ValueError(
            f"samples: RfBurst {int(msg.burst_index)} holds {data.size} values, expected "
            f"{n_ant} antennas x {n} samples x {per}"
        )
    return data.reshape((n_ant, n, 2) if per == 2 else (n_ant, n))


SMOOTHED_SOLUTION = "spin_att_msgs/msg/SmoothedSolution"


def _f64(values: Any) -> NDArray[np.float64]:
    return np.asarray(values, dtype=float)


def smoothed_solution_to_msg(sol: SmootherSolution, stream_ns: tuple[int, int], num_satellites: int) -> Any:
    """A typestore ``spin_att_msgs/msg/SmoothedSolution`` of a smoother solution (header at its
    first knot, frame "eci"); ``stream_ns`` = [first, end) GPS ns of the stream it publishes."""
    t0_ns = gps_s_to_ns(float(sol.knot_t_gps_s[0]))
    q_cls, v_cls = msg_type("geometry_msgs/msg/Quaternion"), msg_type("geometry_msgs/msg/Vector3")
    arcs = sol.arcs
    used = ~arcs.excluded
    f64, u32 = np.float64, np.uint32
    return msg_type(SMOOTHED_SOLUTION)(
        header=header(t0_ns, "eci"),
        eci_epoch_gps_s=float(sol.eci_epoch_gps_s),
        stream_start_rel_s=(stream_ns[0] - t0_ns) / NS_PER_S,
        stream_end_rel_s=(stream_ns[1] - t0_ns) / NS_PER_S,
        knot_rel_s=np.asarray(sol.knot_t_gps_s - ns_to_gps_s(t0_ns), dtype=f64),
        knot_q=[q_cls(x=q[0], y=q[1], z=q[2], w=q[3]) for q in np.asarray(sol.q, dtype=float)],
        knot_omega_body_rad_s=[v_cls(x=w[0], y=w[1], z=w[2]) for w in np.asarray(sol.omega_rad_s, dtype=float)],
        knot_covariance=np.asarray(sol.covariance, dtype=f64).reshape(-1),
        line_bias_m=np.asarray(sol.line_bias_m, dtype=f64),
        line_bias_sigma_m=np.asarray(sol.line_bias_sigma_m, dtype=f64),
        global_names=list(sol.global_names),
        global_values=np.asarray(sol.global_values, dtype=f64),
        global_covariance=np.asarray(sol.global_covariance, dtype=f64).reshape(-1),
        inertia_kg_m2=np.asarray(sol.inertia_kg_m2, dtype=f64).reshape(9),
        nominal_inertia_kg_m2=np.asarray(sol.nominal_inertia_kg_m2, dtype=f64).reshape(9),
        pattern_degree=int(sol.pattern_degree),
        pattern_coefficients_m=np.asarray(sol.pattern_coefficients_m, dtype=f64),
        dynamics_estimated=list(sol.dynamics_estimated),
        knot_dynamics_cross_covariance=np.asarray(sol.knot_dynamics_cross_covariance, dtype=f64).reshape(-1),
        acceleration_psd_rad2_s3=float(sol.acceleration_psd_rad2_s3),
        dissipation_coefficient_kg_m2_s=float(sol.dissipation_coefficient_kg_m2_s),
        knot_spacing_s=float(sol.knot_spacing_s),
        node_spacing_s=float(sol.node_spacing_s),
        max_step_s=float(sol.max_step_s),
        arc_prns=np.asarray(arcs.prn, dtype=np.uint8),
        arc_ids=np.asarray(arcs.arc_id, dtype=u32),
        integer_ambiguities=np.asarray(arcs.integer, dtype=np.int32),
        arc_ratio=np.asarray(arcs.ratio, dtype=f64),
        arc_success_rate=np.asarray(arcs.success_rate, dtype=f64),
        arc_excluded=np.asarray(arcs.excluded, dtype=bool),
        arc_residual_m=np.asarray(arcs.residual_m, dtype=f64),
        min_ratio=float(np.min(arcs.ratio[used])) if used.any() else float("nan"),
        success_rate=float(np.prod(arcs.success_rate[used])) if used.any() else float("nan"),
        excluded_arcs=int(sol.excluded_arcs),
        num_measurements=int(used.sum()),
        num_satellites=int(num_satellites),
        cost=float(sol.cost),
        dof=max(int(sol.dof), 0),
        chi2_threshold=float(sol.chi2_threshold),
        iterations=int(sol.iterations),
        converged=bool(sol.converged),
        status_reason=str(sol.status_reason),
    )


def smoothed_solution_from_msg(msg: Any) -> SmootherSolution:
    """The :class:`SmootherSolution` a SmoothedSolution message holds (what
    :func:`spin_att_nodes.attitude.smoother.sample` needs to give the stream's covariance)."""
    from spin_att_nodes.attitude.smoother import ArcQuality, SmootherSolution

    t0 = ns_to_gps_s(stamp_ns(msg))
    n, g = len(msg.knot_rel_s), len(msg.global_names)
    names_d = tuple(str(s) for s in msg.dynamics_estimated)
    return SmootherSolution(
        t_ref_gps_s=t0,
        eci_epoch_gps_s=float(msg.eci_epoch_gps_s),
        knot_t_gps_s=t0 + _f64(msg.knot_rel_s),
        q=np.array([[q.x, q.y, q.z, q.w] for q in msg.knot_q], dtype=float).reshape(n, 4),
        omega_rad_s=np.array([[w.x, w.y, w.z] for w in msg.knot_omega_body_rad_s], dtype=float).reshape(n, 3),
        covariance=_f64(msg.knot_covariance).reshape(n, 6, 6),
        line_bias_m=_f64(msg.line_bias_m),
        line_bias_sigma_m=_f64(msg.line_bias_sigma_m),
        global_names=tuple(str(s) for s in msg.global_names),
        global_values=_f64(msg.global_values),
        global_covariance=_f64(msg.global_covariance).reshape(g, g),
        inertia_kg_m2=_f64(msg.inertia_kg_m2).reshape(3, 3),
        pattern_degree=int(msg.pattern_degree),
        pattern_coefficients_m=_f64(msg.pattern_coefficients_m),
        arcs=ArcQuality(
            arc_id=np.asarray(msg.arc_ids, dtype=np.int64), prn=np.asarray(msg.arc_prns, dtype=np.int64),
            integer=np.asarray(msg.integer_ambiguities, dtype=np.int64), residual_m=_f64(msg.arc_residual_m),
            ratio=_f64(msg.arc_ratio), success_rate=_f64(msg.arc_success_rate),
            excluded=np.asarray(msg.arc_excluded, dtype=bool),
        ),
        excluded_arcs=int(msg.excluded_arcs),
        converged=bool(msg.converged),
        iterations=int(msg.iterations),
        cost=float(msg.cost),
        dof=int(msg.dof),
        chi2_threshold=float(msg.chi2_threshold),
        status_reason=str(msg.status_reason),
        knot_dynamics_cross_covariance=_f64(msg.knot_dynamics_cross_covariance).reshape(n, 6, len(names_d)),
        acceleration_psd_rad2_s3=float(msg.acceleration_psd_rad2_s3),
        dissipation_coefficient_kg_m2_s=float(msg.dissipation_coefficient_kg_m2_s),
        nominal_inertia_kg_m2=_f64(msg.nominal_inertia_kg_m2).reshape(3, 3),
        dynamics_estimated=names_d,
        knot_spacing_s=float(msg.knot_spacing_s),
        node_spacing_s=float(msg.node_spacing_s),
        max_step_s=float(msg.max_step_s),
    )
