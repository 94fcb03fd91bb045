"""The other sensors of the sub-payload: secondary GPS receiver, magnetometer, horizon crossing indicator.

All return numpy arrays on window time ``t_s`` (seconds since the window start, GPS time).

* Secondary receiver: the true centre-of-mass ECEF state plus white Gaussian noise of the
  configured sigmas; its covariance is exactly that noise (diagonal). Its clock is its own
  (``secondary_receiver.clock_*``, linear), not the RF front-end clock.
* Magnetometer: IGRF (:mod:`spin_att_nodes.earth.magfield`) plus, with ``errors.external_field``,
  the field beyond IGRF (:func:`spin_att_nodes.sim.world.extra_field_ecef_t`), at the centre of
  mass, rotated into body with the true attitude at the stamp minus the time-tag offset, through
  the sensor's calibration (:func:`spin_att_nodes.sim.world.apply_mag_calibration`: scale,
  non-orthogonality, misalignment, soft and hard iron, all of the drawn world), plus white noise
  of the world's ``mag_noise_sigma_t``. Covariance reported per axis: the nominal
  ``noise_sigma^2 + bias_sigma^2`` (the user does not know the bias).
* HCI: one event per crossing of the Earth limb (:mod:`spin_att_nodes.earth.horizon`, with the
  world's horizon altitude, varying with the tangent point under ``errors.hci``) by the world's
  (misaligned) boresight; located on a 1 ms grid and refined by bisection to 1e-9 s, then
  shifted by the world's timing bias and perturbed by ``N(0, timing_sigma^2)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.earth.horizon import limb_function_rad, sign_changes
from spin_att_nodes.earth.magfield import field_eci_t
from spin_att_nodes.gnss.frames import ecef_to_eci
from spin_att_nodes.sim.geometry import Flight
from spin_att_nodes.sim.scenario import Magnetometer, SecondaryReceiver
from spin_att_nodes.sim.world import apply_mag_calibration, extra_field_ecef_t, horizon_altitude_m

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
    """The true field at the centre of mass in eci (IGRF, plus the field beyond it when
    ``errors.external_field`` is on), tesla, spline-interpolated from 1 s nodes."""
    t_end = float(np.max(t_s)) if len(t_s) else 0.0
    nodes = np.arange(-1.0, t_end + 2.0, MAG_NODE_STEP_S)
    r_ecef = flight.com_ecef(nodes)[0]
    # absolute GPS times for the IGRF date; their float rounding (< 1e-6 s) is irrelevant here
    b_eci = field_eci_t(r_ecef, start_gps_s + nodes, start_gps_s)
    if flight.scenario.errors.external_field.enabled:
        b_eci = b_eci + ecef_to_eci(extra_field_ecef_t(r_ecef, flight.world), start_gps_s + nodes, start_gps_s)
    return CubicSpline(nodes, b_eci)(t_s)


def magnetometer(flight: Flight, cfg: Magnetometer, duration_s: float, start_gps_s: float,
                 rng: np.random.Generator) -> MagSamples:
    """Body-frame magnetometer samples at ``cfg.rate_hz``."""
    world = flight.world
    t = sample_times(duration_s, cfg.rate_hz)
    t_field = t - world.mag_time_tag_s
    q, _ = flight.attitude(t_field)
    b_true = quat.rotate_eci_to_body(q, true_field_eci_t(flight, t_field, start_gps_s))
    rng.standard_normal(3)  # the hard iron's draw: the world's (sim/world.py), from this same stream
    noisy = apply_mag_calibration(b_true, world) + world.mag_noise_sigma_t * rng.standard_normal(b_true.shape)
    cov = (cfg.noise_sigma_t**2 + cfg.bias_sigma_t**2) * np.eye(3)
    return MagSamples(t, noisy, b_true, world.mag_hard_iron_t, cov)


@dataclass(frozen=True)
class HciCrossings:
    t_s: Array
    """Measured (noisy) crossing times."""
    true_t_s: Array
    space_to_earth: NDArray[np.bool_]


def hci_crossings(flight: Flight, duration_s: float, rng: np.random.Generator) -> HciCrossings:
    """Earth-limb crossings of the HCI boresight inside the window."""
    world, errors = flight.world, flight.scenario.errors.hci
    boresight = world.hci_boresight_body  # a unit vector
    variation_m = errors.horizon_variation_m if errors.enabled else 0.0

    def g(t: Array) -> Array:
        q, _ = flight.attitude(t)
        bore_eci, r_eci = quat.rotate_body_to_eci(q, boresight), flight.com_eci(t)[0]
        return limb_function_rad(bore_eci, r_eci, horizon_altitude_m(bore_eci, r_eci, world, variation_m))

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
    measured = true_t + world.hci_timing_bias_s + world.hci_timing_sigma_s * rng.standard_normal(true_t.shape)
    return HciCrossings(measured, true_t, falling)
