"""The other sensors of the sub-payload: secondary GPS receiver, magnetometer, horizon crossing indicator.

All return numpy arrays on window time ``t_s`` (seconds since the window start, GPS time).

* Secondary receiver: the true centre-of-mass ECEF state plus white Gaussian noise of the
  configured sigmas; its covariance is exactly that noise (diagonal). Its clock is its own
  (``secondary_receiver.clock_*``, linear), not the RF front-end clock.
* Magnetometer: IGRF (:mod:`spin_att_nodes.earth.magfield`) at the centre of mass, rotated into
  body with the true attitude, plus a constant body-frame bias drawn once from
  ``N(0, bias_sigma^2)`` and white noise ``N(0, noise_sigma^2)``. Covariance reported per axis:
  ``noise_sigma^2 + bias_sigma^2`` (the user does not know the bias).
* HCI: one event per crossing of the Earth limb (:mod:`spin_att_nodes.earth.horizon`, with the
  configured horizon altitude) by the body-fixed boresight; located on a 1 ms grid and refined
  by bisection to 1e-9 s, then perturbed by ``N(0, timing_sigma^2)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.earth.horizon import limb_function_rad, sign_changes
from spin_att_nodes.earth.magfield import field_eci_t
from spin_att_nodes.sim.geometry import Flight
from spin_att_nodes.sim.scenario import Hci, Magnetometer, SecondaryReceiver

Array = NDArray[np.float64]
HCI_GRID_S = 1e-3
MAG_NODE_STEP_S = 1.0


def sample_times(duration_s: float, rate_hz: float, include_end: bool = False) -> Array:
    """``k / rate`` for ``k = 0, 1, ...`` up to (optionally including) ``duration_s``."""
    n = int(np.floor(duration_s * rate_hz + 1e-9)) + (1 if include_end else 0)
    return np.arange(n) / rate_hz


@dataclass(frozen=True)
class ReceiverStates:
    t_s: Array
    position_ecef_m: Array
    velocity_ecef_m_s: Array
    clock_bias_s: Array
    clock_drift_s_s: Array
    position_covariance_m2: Array
    velocity_covariance_m2_s2: Array


def receiver_states(flight: Flight, cfg: SecondaryReceiver, duration_s: float, rng: np.random.Generator) -> ReceiverStates:
    """Secondary-receiver navigation solutions at ``cfg.rate_hz`` from the window start to its end."""
    t = sample_times(duration_s, cfg.rate_hz, include_end=True)
    pos, vel = flight.com_ecef(t)
    pos = pos + cfg.position_sigma_m * rng.standard_normal(pos.shape)
    vel = vel + cfg.velocity_sigma_m_s * rng.standard_normal(vel.shape)
    return ReceiverStates(
        t, pos, vel, cfg.clock_bias_s + cfg.clock_drift_s_s * t, np.full(t.shape, cfg.clock_drift_s_s),
        cfg.position_sigma_m**2 * np.eye(3), cfg.velocity_sigma_m_s**2 * np.eye(3),
    )


@dataclass(frozen=True)
class MagSamples:
    t_s: Array
    field_body_t: Array
    true_field_body_t: Array
    bias_body_t: Array
    covariance_t2: Array


def true_field_eci_t(flight: Flight, t_s: Array, start_gps_s: float) -> Array:
    """IGRF at the centre of mass in eci, tesla, spline-interpolated from 1 s nodes."""
    t_end = float(np.max(t_s)) if len(t_s) else 0.0
    nodes = np.arange(-1.0, t_end + 2.0, MAG_NODE_STEP_S)
    r_ecef = flight.com_ecef(nodes)[0]
    # absolute GPS times for the IGRF date; their float rounding (< 1e-6 s) is irrelevant here
    b_eci = field_eci_t(r_ecef, start_gps_s + nodes, start_gps_s)
    return CubicSpline(nodes, b_eci)(t_s)


def magnetometer(flight: Flight, cfg: Magnetometer, duration_s: float, start_gps_s: float,
                 rng: np.random.Generator) -> MagSamples:
    """Body-frame magnetometer samples at ``cfg.rate_hz``."""
    t = sample_times(duration_s, cfg.rate_hz)
    q, _ = flight.attitude(t)
    b_true = quat.rotate_eci_to_body(q, true_field_eci_t(flight, t, start_gps_s))
    bias = cfg.bias_sigma_t * rng.standard_normal(3)
    noisy = b_true + bias + cfg.noise_sigma_t * rng.standard_normal(b_true.shape)
    cov = (cfg.noise_sigma_t**2 + cfg.bias_sigma_t**2) * np.eye(3)
    return MagSamples(t, noisy, b_true, bias, cov)


@dataclass(frozen=True)
class HciCrossings:
    t_s: Array
    """Measured (noisy) crossing times."""
    true_t_s: Array
    space_to_earth: NDArray[np.bool_]


def hci_crossings(flight: Flight, cfg: Hci, duration_s: float, rng: np.random.Generator) -> HciCrossings:
    """Earth-limb crossings of the HCI boresight inside the window."""
    boresight = np.asarray(cfg.boresight_body, dtype=float)
    boresight = boresight / np.linalg.norm(boresight)

    def g(t: Array) -> Array:
        q, _ = flight.attitude(t)
        return limb_function_rad(quat.rotate_body_to_eci(q, boresight), flight.com_eci(t)[0], cfg.horizon_altitude_m)

    t_grid = sample_times(duration_s, 1.0 / HCI_GRID_S)
    g_grid = g(t_grid)
    idx, falling = sign_changes(g_grid)
    lo, hi = t_grid[idx], t_grid[idx + 1]
    g_lo = g_grid[idx]
    for _ in range(22):  # bisection: 1 ms / 2^22 < 1e-9 s
        mid = 0.5 * (lo + hi)
        g_mid = g(mid) if len(mid) else mid
        same = np.signbit(g_mid) == np.signbit(g_lo)
        lo, g_lo = np.where(same, mid, lo), np.where(same, g_mid, g_lo)
        hi = np.where(same, hi, mid)
    true_t = 0.5 * (lo + hi)
    measured = true_t + cfg.timing_sigma_s * rng.standard_normal(true_t.shape)
    return HciCrossings(measured, true_t, falling)
