"""The rocket's path from the secondary receiver's navigation solutions: the one interpolator of
the receiver position (and velocity, acceleration) that the tracker (aiding), diff_phase (lines of
sight, Eq. 9's ``los_eci``) and mag/HCI (IGRF location, Earth limb) share.

The navigation solutions (``/nav/receiver_state``, about 1 Hz) carry position and velocity; the
velocity is the accurate part (0.05 m/s against 3 m of position noise in the default scenario).
Between two solutions ``k`` and ``k + 1`` the acceleration is taken constant,
``a_k = (v_{k+1} - v_k) / (t_{k+1} - t_k)``, so the velocity is linear and the position is the
earlier solution dead-reckoned with it::

    r(t) = r_k + v_k (t - t_k) + a_k (t - t_k)^2 / 2,    v(t) = v_k + a_k (t - t_k)

(before the first and after the last solution the first or last interval's acceleration goes on;
a single solution gives constant velocity). This was the tracker's aiding model; diff_phase
interpolated positions linearly (which ignores the velocities: up to ``a dt^2 / 8`` ~ 1.3 m off
at 10 m/s^2 over 1 s) and mag/HCI fitted a cubic to each batch's positions. Every one of those
differs from the others by the position noise (metres), which moves a line of sight to a GPS
satellite 20 000 km away by < 1e-6 rad, the IGRF field by < 0.1 nT and the Earth's angular
radius seen from 300 km by about 4e-7 rad per metre (``tan(rho) / r``): far below what any consumer
resolves. Measured on the default 60 s flight against the three former interpolators: the lines
of sight moved by up to 3e-7, the GPS batch's and the smoother's attitude figures by < 1e-6 deg,
mag/HCI's by up to 6e-4 deg (its errors are 1.4 deg RMS); ``/gnss/tracks`` is unchanged bit for bit.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


class NavigationSolution(Protocol):
    """What a navigation solution must carry (``io.convert.ReceiverState`` does)."""

    @property
    def t_gps_s(self) -> float: ...

    @property
    def position_ecef_m(self) -> Array: ...

    @property
    def velocity_ecef_m_s(self) -> Array: ...


@dataclass(frozen=True)
class ReceiverPath:
    """Navigation solutions in time order and the piecewise-constant-acceleration path through
    them (see the module docstring)."""

    t_gps_s: Array
    """(N,) solution times, GPS s, increasing, N >= 1."""
    position_ecef_m: Array
    """(N, 3) WGS-84 ECEF positions, m."""
    velocity_ecef_m_s: Array
    """(N, 3) ECEF velocities, m/s."""

    @classmethod
    def from_states(cls, states: Sequence[NavigationSolution]) -> ReceiverPath:
        """The path through ``states`` (sorted here by time).

        Raises:
            ValueError: no state.
        """
        if not states:
            raise ValueError("receiver_path: no navigation solution (/nav/receiver_state) to interpolate")
        ordered = sorted(states, key=lambda s: s.t_gps_s)
        return cls(
            np.array([s.t_gps_s for s in ordered], dtype=float),
            np.array([s.position_ecef_m for s in ordered], dtype=float).reshape(-1, 3),
            np.array([s.velocity_ecef_m_s for s in ordered], dtype=float).reshape(-1, 3),
        )

    def state_ecef(self, t_gps_s: ArrayLike) -> tuple[Array, Array, Array]:
        """Position (m), velocity (m/s) and acceleration (m/s^2) in ECEF at ``t_gps_s``, each of
        shape ``t_gps_s.shape + (3,)``."""
        t = np.asarray(t_gps_s, dtype=float)
        n = self.t_gps_s.size
        if n == 1:
            dt = (t - self.t_gps_s[0])[..., None]
            vel = np.broadcast_to(self.velocity_ecef_m_s[0], (*dt.shape[:-1], 3)).copy()
            return self.position_ecef_m[0] + self.velocity_ecef_m_s[0] * dt, vel, np.zeros_like(vel)
        i = np.clip(np.searchsorted(self.t_gps_s, t), 1, n - 1)
        t0, r0, v0 = self.t_gps_s[i - 1], self.position_ecef_m[i - 1], self.velocity_ecef_m_s[i - 1]
        acc = (self.velocity_ecef_m_s[i] - v0) / (self.t_gps_s[i] - t0)[..., None]
        dt = (t - t0)[..., None]
        return r0 + v0 * dt + 0.5 * acc * dt**2, v0 + acc * dt, acc

    def position_ecef_m_at(self, t_gps_s: ArrayLike) -> Array:
        """ECEF position (m) at ``t_gps_s``, shape ``t_gps_s.shape + (3,)``."""
        return self.state_ecef(t_gps_s)[0]
