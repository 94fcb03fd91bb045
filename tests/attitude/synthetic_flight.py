"""Synthetic flights for the smoother tests: truth from the simulator's own rigid-body integrator
(:mod:`spin_att_nodes.sim.rigid_body`, DOP853, independent of :mod:`.dynamics`), Eq. (9) arcs
with a known line bias, differential pattern and integers."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spin_att_nodes.attitude import pattern
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude.smoother import InitialState, SmootherData
from spin_att_nodes.constants import LAMBDA_L1_M
from spin_att_nodes.sim.rigid_body import MisalignedBody, RigidBodyTruth, initial_state

PRINCIPAL_KG_M2 = np.array([5.2, 5.0, 1.1])
BASELINE_BODY_M = np.array([0.30, 0.0, 0.0])
T_REF_GPS_S = 1.3e9


@dataclass(frozen=True)
class Flight:
    data: SmootherData
    truth: MisalignedBody
    t_truth_s: np.ndarray
    """Truth sample times relative to T_REF_GPS_S."""
    q_truth: np.ndarray
    omega_truth: np.ndarray
    integers: np.ndarray
    initial: list[InitialState]
    inertia_body_kg_m2: np.ndarray
    """The true tensor in body coordinates."""
    line_bias_m: float


def make_flight(
    rng: np.random.Generator,
    duration_s: float = 40.0,
    n_sats: int = 8,
    sigma_m: float = 0.003,
    noise: bool = True,
    principal_kg_m2: np.ndarray = PRINCIPAL_KG_M2,
    misalignment_rad: np.ndarray | None = None,
    dissipation_kg_m2_s: float = 0.0,
    coning_rad: float = 0.06,
    pattern_degree: int = 0,
    pattern_coefficients_m: np.ndarray | None = None,
    line_bias_m: float = 0.0437,
    init_attitude_sigma_rad: float = 0.01,
    init_rate_sigma_rad_s: float = 0.005,
) -> Flight:
    """A flight of ``duration_s`` with bursts every 0.5 s and ``n_sats`` satellites over the
    body's upper hemisphere (85 deg blockage, as the default antennas), initial states every
    4 s perturbed like batches."""
    q0, w0 = initial_state(principal_kg_m2, 0.3, coning_rad, rng.standard_normal(3), rng.uniform(0, 2 * np.pi))
    q_m = quat.from_rotation_vector(np.zeros(3) if misalignment_rad is None else np.asarray(misalignment_rad))
    truth = MisalignedBody(RigidBodyTruth(0.0, duration_s + 1.0, q0, w0, principal_kg_m2, dissipation_kg_m2_s), q_m)
    r_m = quat.rotation_matrix(q_m)
    inertia_body = r_m.T @ np.diag(principal_kg_m2) @ r_m
    los = rng.standard_normal((n_sats, 3))
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    t_burst = 0.011 + 0.5 * np.arange(int(duration_s / 0.5))
    t = np.repeat(t_burst, n_sats) + rng.uniform(-0.005, 0.005, t_burst.size * n_sats)
    sat = np.tile(np.arange(n_sats), t_burst.size)
    q_t, _ = truth.state(t)
    u = quat.rotate_eci_to_body(q_t, los[sat])
    seen = u[:, 2] > np.cos(np.radians(85.0))
    t, sat, q_t, u = t[seen], sat[seen], q_t[seen], u[seen]
    z = u @ BASELINE_BODY_M + line_bias_m
    if pattern_coefficients_m is not None:
        z = z + pattern.evaluate(pattern_coefficients_m, u, pattern_degree)
    ints = rng.integers(-30, 30, t.size)
    sig = sigma_m * rng.uniform(0.7, 1.4, t.size)
    z = z + LAMBDA_L1_M * ints + (sig * rng.standard_normal(t.size) if noise else 0.0)
    data = SmootherData(
        t_ref_gps_s=T_REF_GPS_S, t_rel_s=t, z_m=z, sigma_m=sig, los_eci=los[sat],
        baseline_body_m=np.tile(BASELINE_BODY_M, (t.size, 1)), prn=sat.astype(np.int64) + 1,
        arc_id=np.arange(t.size, dtype=np.int64), wavelength_m=LAMBDA_L1_M, eci_epoch_gps_s=T_REF_GPS_S,
    )
    t_init = np.arange(3.0, duration_s, 4.0)
    q_i, w_i = truth.state(t_init)
    q_i = quat.multiply(q_i, quat.from_rotation_vector(init_attitude_sigma_rad * rng.standard_normal((t_init.size, 3))))
    q_i = q_i * rng.choice([-1.0, 1.0], (t_init.size, 1))  # signs as a batch may give them
    w_i = w_i + init_rate_sigma_rad_s * rng.standard_normal(w_i.shape)
    initial = [InitialState(T_REF_GPS_S + float(ti), qi, wi) for ti, qi, wi in zip(t_init, q_i, w_i, strict=True)]
    t_truth = np.arange(0.0, duration_s + 0.5, 0.05)
    q_tr, w_tr = truth.state(t_truth)
    return Flight(data, truth, t_truth, q_tr, w_tr, ints, initial, inertia_body, line_bias_m)
