"""Ballistic sounding-rocket trajectory from a launch site, with Earth rotation and gravity.

The rocket's centre of mass is integrated in the inertial frame that coincides with WGS-84 ECEF
at launch (frame ``L``). Forces per unit mass: point-mass gravity ``-mu r / |r|^3`` and, during
the boost, a constant thrust acceleration along the launch direction (fixed in ``L``, given by
azimuth and elevation in the launch-site ENU frame). The rocket starts at rest on the pad, i.e.
with the Earth-rotation velocity ``omega_E x r`` in ``L``. Drag is not modelled: the simulated
window is far above the atmosphere. Times are seconds after launch (small floats keep
sub-nanosecond resolution); ECEF states follow from ``r_ecef = Rz(-omega_E t) r_L``
(:mod:`spin_att_nodes.gnss.frames`).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from spin_att_nodes.constants import MU_EARTH_M3_S2, OMEGA_EARTH_RAD_S
from spin_att_nodes.gnss.frames import ecef_to_geodetic, eci_to_ecef, enu_rotation, geodetic_to_ecef
from spin_att_nodes.sim.scenario import Launch

Array = NDArray[np.float64]
_OMEGA = np.array([0.0, 0.0, OMEGA_EARTH_RAD_S])


def _gravity(r: Array) -> Array:
    return -MU_EARTH_M3_S2 * r / np.linalg.norm(r) ** 3


class Trajectory:
    """Centre-of-mass trajectory; integrates from launch to impact (or ``max_time_s``)."""

    def __init__(self, launch: Launch, max_time_s: float = 3600.0) -> None:
        lat, lon = np.radians(launch.latitude_deg), np.radians(launch.longitude_deg)
        r0 = geodetic_to_ecef(lat, lon, launch.height_m)
        az, el = np.radians(launch.azimuth_deg), np.radians(launch.elevation_deg)
        dir_enu = np.array([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
        self.thrust_dir_l = enu_rotation(lat, lon).T @ dir_enu
        self.thrust_m_s2 = launch.thrust_acceleration_m_s2
        self.burn_time_s = launch.burn_time_s
        y0 = np.concatenate([r0, np.cross(_OMEGA, r0)])

        def boost(_t: float, y: Array) -> Array:
            return np.concatenate([y[3:], _gravity(y[:3]) + self.thrust_m_s2 * self.thrust_dir_l])

        def coast(_t: float, y: Array) -> Array:
            return np.concatenate([y[3:], _gravity(y[:3])])

        def impact(t: float, y: Array) -> float:
            # altitude above the ellipsoid, evaluated in ECEF
            r_ecef = eci_to_ecef(y[:3], t, 0.0)
            return float(ecef_to_geodetic(r_ecef)[2]) + 1.0

        impact.terminal = True  # type: ignore[attr-defined]
        impact.direction = -1  # type: ignore[attr-defined]
        first = solve_ivp(
            boost, (0.0, self.burn_time_s), y0, method="DOP853", rtol=1e-12, atol=1e-7, dense_output=True
        )
        second = solve_ivp(
            coast, (self.burn_time_s, max_time_s), first.y[:, -1], method="DOP853", rtol=1e-12, atol=1e-7,
            dense_output=True, events=impact,
        )
        if not (first.success and second.success) or first.sol is None or second.sol is None:
            raise RuntimeError(f"trajectory integration failed: {first.message}; {second.message}")
        self._segments = [first.sol, second.sol]
        self.flight_time_s = float(second.t[-1])
        ts = np.linspace(self.burn_time_s, self.flight_time_s, 4001)
        alt = ecef_to_geodetic(self.state_ecef(ts)[0])[2]
        self.apogee_m = float(alt.max())

    def state_launch_frame(self, t_after_launch_s: ArrayLike) -> tuple[Array, Array]:
        """Position (m) and velocity (m/s) in the inertial launch frame ``L``, shape (N, 3)."""
        t = np.atleast_1d(np.asarray(t_after_launch_s, dtype=float))
        if np.any(t < -1e-6) or np.any(t > self.flight_time_s + 1e-6):
            raise ValueError(f"trajectory: time outside the flight (0..{self.flight_time_s:.1f} s after launch)")
        t = np.clip(t, 0.0, self.flight_time_s)
        y = np.where(t <= self.burn_time_s, self._segments[0](np.minimum(t, self.burn_time_s)),
                     self._segments[1](np.maximum(t, self.burn_time_s)))
        return y[:3].T, y[3:].T

    def state_ecef(self, t_after_launch_s: ArrayLike) -> tuple[Array, Array]:
        """ECEF position (m) and velocity (m/s, relative to the rotating Earth)."""
        t = np.atleast_1d(np.asarray(t_after_launch_s, dtype=float))
        r_l, v_l = self.state_launch_frame(t)
        r = eci_to_ecef(r_l, t, 0.0)
        v = eci_to_ecef(v_l, t, 0.0) - np.cross(_OMEGA, r)
        return r, v

    def state_eci(self, t_after_launch_s: ArrayLike, eci_epoch_after_launch_s: float) -> tuple[Array, Array]:
        """Inertial position (m) and velocity (m/s) in the ECI frame that coincides with ECEF
        ``eci_epoch_after_launch_s`` after launch: ``r_eci = Rz(-omega_E t_epoch) r_L``."""
        r_l, v_l = self.state_launch_frame(t_after_launch_s)
        return eci_to_ecef(r_l, eci_epoch_after_launch_s, 0.0), eci_to_ecef(v_l, eci_epoch_after_launch_s, 0.0)
