"""What the flight report plots, read once from a processed bag (``/gnss/*``, ``/attitude/*``,
the references ``/truth/*`` and ``/attitude/mag_hci/*`` when present).

A *reference* is an attitude history the GPS solution is compared with: the simulator's truth
when the bag has it, and the magnetometer/HCI solution (issue 7) when the bag has it. Both are
interpolated to the estimate's times the way ``scoring/attitude.py`` interpolates truth
(slerp between samples made to share a hemisphere), and expressed in the estimate's eci frame
(its batches' ``eci_epoch_gps_s``): a reference of another epoch is rotated about the Earth's
axis by ``OMEGA_E`` times the difference, never compared across frames.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.gnss.frames import eci_epoch_change_quaternion
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import ns_to_gps_s
from spin_att_nodes.io.gpstime import ros_to_gps_ns
from spin_att_nodes.io.typestore import stamp_ns

Array = NDArray[np.float64]

TOPICS = {
    "/gnss/diff_phase": "diff_phase",
    "/attitude/batch": "batches",
    "/attitude/quaternion": "quaternions",
    "/attitude/angular_velocity": "rates",
    "/truth/attitude": "truth_attitude",
    "/truth/angular_velocity": "truth_rates",
    "/attitude/mag_hci/quaternion": "mag_hci_quaternions",
    "/attitude/mag_hci/batch": "mag_hci_batches",
    "/truth/diff_phase": "truth_diff_phase",
    "/attitude/smoothed/quaternion": "smoothed_quaternions",
    "/attitude/smoothed/angular_velocity": "smoothed_rates",
}


def _q(m: Any) -> Array:
    return np.array([m.x, m.y, m.z, m.w], dtype=float)


def _v(m: Any) -> Array:
    return np.array([m.x, m.y, m.z], dtype=float)


def _times(msgs: list[Any]) -> Array:
    return np.array([ns_to_gps_s(stamp_ns(m)) for m in msgs], dtype=float)


@dataclass
class Reference:
    """An attitude history (and optionally a body rate history) to compare the estimate with."""

    label: str
    t_s: Array
    q: Array
    t_rate_s: Array | None = None
    rate_rad_s: Array | None = None

    @classmethod
    def from_msgs(
        cls, label: str, att: list[Any], rates: list[Any] | None = None, eci_change: Array | None = None
    ) -> Reference:
        """From QuaternionStamped (and Vector3Stamped) messages; ``eci_change``: the quaternion
        taking their eci frame to the estimate's (:func:`..gnss.frames.eci_epoch_change_quaternion`)."""
        q = np.array([_q(m.quaternion) for m in att])
        q = quat.same_hemisphere(quat.multiply(eci_change, q) if eci_change is not None else q)
        if rates:
            return cls(label, _times(att), q, _times(rates), np.array([_v(m.vector) for m in rates]))
        return cls(label, _times(att), q)

    def covers(self, t_s: Array) -> NDArray[np.bool_]:
        """True where ``t_s`` lies inside the reference's time span."""
        return (t_s >= self.t_s[0]) & (t_s <= self.t_s[-1])

    def attitude(self, t_s: Array) -> Array:
        """Slerp of the reference quaternions at ``t_s`` (clamped to its span)."""
        return quat.slerp_history(self.t_s, self.q, t_s)

    def rate(self, t_s: Array) -> Array | None:
        """Linear interpolation of the body rate at ``t_s`` (None without a rate history)."""
        if self.t_rate_s is None or self.rate_rad_s is None:
            return None
        return np.stack([np.interp(t_s, self.t_rate_s, self.rate_rad_s[:, k]) for k in range(3)], axis=1)


@dataclass
class FlightData:
    """The report's inputs, as typestore messages and arrays (times are GPS seconds)."""

    diff_phase: list[Any] = field(default_factory=list)
    batches: list[Any] = field(default_factory=list)
    quaternions: list[Any] = field(default_factory=list)
    rates: list[Any] = field(default_factory=list)
    truth_attitude: list[Any] = field(default_factory=list)
    truth_rates: list[Any] = field(default_factory=list)
    mag_hci_quaternions: list[Any] = field(default_factory=list)
    mag_hci_batches: list[Any] = field(default_factory=list)
    truth_diff_phase: list[Any] = field(default_factory=list)
    smoothed_quaternions: list[Any] = field(default_factory=list)
    smoothed_rates: list[Any] = field(default_factory=list)
    start_s: float = 0.0

    @classmethod
    def read(cls, bag: str | Path) -> FlightData:
        """Read the plotted topics of ``bag``."""
        data = cls()
        with BagReader(bag) as reader:
            data.start_s = ns_to_gps_s(ros_to_gps_ns(reader.start_ns))  # GPS, like the stamps read
            for topic, _, _, msg in reader.messages(list(TOPICS)):
                getattr(data, TOPICS[topic]).append(msg)
        return data

    def references(self) -> list[Reference]:
        """Truth first (when present), then the mag/HCI solution (when present), in the estimate's eci."""
        refs = []
        if len(self.truth_attitude) >= 2:
            change = self._eci_change(self.truth_diff_phase)
            refs.append(Reference.from_msgs("truth", self.truth_attitude, self.truth_rates, change))
        if len(self.mag_hci_quaternions) >= 2:
            refs.append(Reference.from_msgs("mag/HCI", self.mag_hci_quaternions, None, self._eci_change(self.mag_hci_batches)))
        return refs

    def _eci_change(self, carriers: list[Any]) -> Array | None:
        """From the eci of ``carriers`` (messages with ``eci_epoch_gps_s``) to the estimate's;
        None when either is unknown."""
        if not carriers or not self.batches:
            return None
        return eci_epoch_change_quaternion(float(carriers[0].eci_epoch_gps_s), float(self.batches[0].eci_epoch_gps_s))

    def stream(self) -> tuple[Array, Array]:
        """The 20 Hz attitude estimate: times, quaternions [x, y, z, w]."""
        return _times(self.quaternions), np.array([_q(m.quaternion) for m in self.quaternions]).reshape(-1, 4)

    def smoothed_stream(self) -> tuple[Array, Array]:
        """The flight-long smoother's attitude stream (issue 13): times, quaternions [x, y, z, w]."""
        return (_times(self.smoothed_quaternions),
                np.array([_q(m.quaternion) for m in self.smoothed_quaternions]).reshape(-1, 4))

    def smoothed_rate_stream(self) -> tuple[Array, Array]:
        """The smoother's body-rate stream: times, rad/s."""
        return _times(self.smoothed_rates), np.array([_v(m.vector) for m in self.smoothed_rates]).reshape(-1, 3)

    def rate_stream(self) -> tuple[Array, Array]:
        """The 20 Hz body-rate estimate: times, rad/s."""
        return _times(self.rates), np.array([_v(m.vector) for m in self.rates]).reshape(-1, 3)

    def converged_batches(self) -> list[Any]:
        """The batches flagged converged, in epoch order."""
        return sorted((b for b in self.batches if b.converged), key=stamp_ns)

    def batch_epochs(self) -> tuple[Array, Array, Array, Array]:
        """Converged batches: epochs t0 (s), q0 (n, 4), omega0 (n, 3) rad/s, covariance (n, 6, 6)."""
        bs = self.converged_batches()
        return (_times(bs), np.array([_q(b.q0) for b in bs]).reshape(-1, 4),
                np.array([_v(b.omega0_body_rad_s) for b in bs]).reshape(-1, 3),
                np.array([np.asarray(b.covariance, dtype=float).reshape(6, 6) for b in bs]).reshape(-1, 6, 6))
