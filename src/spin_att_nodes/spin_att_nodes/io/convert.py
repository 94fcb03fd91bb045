"""Message <-> numpy conversion at the bag boundary (typestore messages; rclpy ones read alike).

Readers use ``getattr`` only, so a message from rclpy and one from the rosbags typestore give the
same result. Times: int ns at the bag boundary, float GPS seconds inside (docs/architecture.md).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.gnss.ephemeris import Ephemeris
from spin_att_nodes.io.typestore import header, msg_type, stamp_ns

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
