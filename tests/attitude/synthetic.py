"""Synthetic attitude batches for the estimator tests: known truth, Eq. (9) measurements."""
from __future__ import annotations

import numpy as np

from spin_att_nodes.attitude import dynamics
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude.batch import BatchData
from spin_att_nodes.constants import LAMBDA_L1_M

INERTIA = np.diag([6.0, 6.3, 0.9])
SPIN_PERIOD_S = 1.0 / 0.3
BASELINE_BODY_M = np.array([0.30, 0.05, 0.02])


def true_state(rng: np.random.Generator, coning_rad: float = 0.08) -> tuple[np.ndarray, np.ndarray]:
    """A random attitude and a nominal spin with coning (transverse rate), body frame."""
    w_spin = 2.0 * np.pi / SPIN_PERIOD_S * (1.0 + 0.02 * rng.standard_normal())
    phase = rng.uniform(0.0, 2.0 * np.pi)
    w_t = w_spin * INERTIA[2, 2] / INERTIA[0, 0] * np.tan(coning_rad)
    return quat.random_uniform(rng), np.array([w_t * np.cos(phase), w_t * np.sin(phase), w_spin])


def make_batch(
    rng: np.random.Generator,
    q0: np.ndarray,
    omega0: np.ndarray,
    n_sats: int = 8,
    n_bursts: int = 12,
    sigma_m: float = 0.003,
    noise: bool = True,
    bias_m: float = 0.037,
) -> tuple[BatchData, np.ndarray]:
    """One sample per (burst, satellite) arc, 0.5 s apart; returns the data and the true integers."""
    los = rng.standard_normal((n_sats, 3))
    los[:, 2] = np.abs(los[:, 2])
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    t_burst = 0.011 + 0.5 * np.arange(n_bursts)
    t = np.repeat(t_burst, n_sats)
    sat = np.tile(np.arange(n_sats), n_bursts)
    los_m = los[sat] + 1e-4 * t[:, None]  # slow LOS drift
    los_m /= np.linalg.norm(los_m, axis=1, keepdims=True)
    prop = dynamics.propagate(omega0, t, INERTIA, max_step_s=0.01)
    q_t = dynamics.attitude(q0, prop)
    geom = np.einsum("mi,mi->m", quat.rotate_eci_to_body(q_t, los_m), np.broadcast_to(BASELINE_BODY_M, los_m.shape))
    ints = rng.integers(-20, 20, t.size)
    sig = np.full(t.size, sigma_m) * rng.uniform(0.7, 1.4, t.size)
    z = geom + bias_m + LAMBDA_L1_M * ints + (sig * rng.standard_normal(t.size) if noise else 0.0)
    data = BatchData(
        t_rel_s=t,
        z_m=z,
        sigma_m=sig,
        los_eci=los_m,
        baseline_body_m=np.tile(BASELINE_BODY_M, (t.size, 1)),
        arc_index=np.arange(t.size),
        wavelength_m=LAMBDA_L1_M,
    )
    return data, ints
