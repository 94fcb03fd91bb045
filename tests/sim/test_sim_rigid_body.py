"""Truth rotational dynamics: conservation, the analytic axisymmetric rotor, dissipation."""
from __future__ import annotations

import numpy as np

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.sim.rigid_body import RigidBodyTruth, align_quaternion, initial_state

J_ASYM = np.array([5.2, 5.0, 1.1])


def _coning_deg(rb: RigidBodyTruth, q: np.ndarray, w: np.ndarray) -> np.ndarray:
    h = rb.momentum_eci(q, w)
    z = quat.rotate_body_to_eci(q, np.array([0.0, 0.0, 1.0]))
    return np.degrees(np.arccos(np.sum(z * h, axis=1) / np.linalg.norm(h, axis=1)))


def test_torque_free_conserves_energy_and_momentum_over_60_s() -> None:
    q0, w0 = initial_state(J_ASYM, 0.3, np.radians(4.0), [0.1, -0.3, 0.95], 0.7)
    rb = RigidBodyTruth(0.0, 60.0, q0, w0, J_ASYM, 0.0)
    q, w = rb.state(np.linspace(0.0, 60.0, 601))
    energy = rb.energy_j(w)
    h = rb.momentum_eci(q, w)
    assert np.max(np.abs(energy / energy[0] - 1.0)) < 1e-9
    # the inertial momentum vector itself (not only its norm) is constant without torque
    assert np.max(np.linalg.norm(h - h[0], axis=1)) / np.linalg.norm(h[0]) < 1e-9


def test_axisymmetric_rotor_matches_the_analytic_coning_solution() -> None:
    j_t, j_z, omega_z = 4.0, 1.5, 2.0 * np.pi * 0.3
    inertia = np.array([j_t, j_t, j_z])
    theta = np.radians(5.0)
    omega_t = j_z * omega_z * np.tan(theta) / j_t
    q0 = np.array([0.0, 0.0, 0.0, 1.0])  # body = eci at t = 0
    rb = RigidBodyTruth(0.0, 60.0, q0, [omega_t, 0.0, omega_z], inertia, 0.0)
    t = np.linspace(0.0, 60.0, 1201)
    q, w = rb.state(t)
    # body rates: omega_z constant, transverse rate turning at lambda = (J_t - J_z)/J_t omega_z
    lam = (j_t - j_z) / j_t * omega_z
    np.testing.assert_allclose(w[:, 0], omega_t * np.cos(lam * t), atol=1e-10)
    np.testing.assert_allclose(w[:, 1], -omega_t * np.sin(lam * t), atol=1e-10)
    np.testing.assert_allclose(w[:, 2], omega_z, atol=1e-12)
    # inertial: body z cones about the fixed h at the constant half-angle theta, at |h| / J_t
    h0 = inertia * np.array([omega_t, 0.0, omega_z])
    h_hat = h0 / np.linalg.norm(h0)
    z_eci = quat.rotate_body_to_eci(q, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(np.arccos(z_eci @ h_hat), theta, atol=1e-9)
    rate = np.linalg.norm(h0) / j_t
    # z(t) = Rot(h_hat, rate t) z(0)  (Rodrigues)
    z0 = np.array([0.0, 0.0, 1.0])
    c, s = np.cos(rate * t)[:, None], np.sin(rate * t)[:, None]
    z_expected = z0 * c + np.cross(h_hat, z0) * s + h_hat * (h_hat @ z0) * (1.0 - c)
    np.testing.assert_allclose(z_eci, z_expected, atol=1e-8)


def test_dissipation_keeps_momentum_norm_removes_energy_and_grows_coning() -> None:
    q0, w0 = initial_state(J_ASYM, 0.3, np.radians(3.0), [0.0, 0.0, 1.0], 0.0)
    rb = RigidBodyTruth(0.0, 60.0, q0, w0, J_ASYM, 0.01)
    q, w = rb.state(np.linspace(0.0, 60.0, 121))
    energy = rb.energy_j(w)
    h = np.linalg.norm(rb.momentum_eci(q, w), axis=1)
    assert np.max(np.abs(h / h[0] - 1.0)) < 1e-9
    assert np.all(np.diff(energy) < 0.0)
    cone = _coning_deg(rb, q, w)
    assert cone[0] < 3.05 and cone[-1] > 4.0  # grows by more than a degree in a minute


def test_initial_state_and_alignment() -> None:
    h_dir = np.array([0.3, -0.2, 0.9])
    q0, w0 = initial_state(J_ASYM, 0.3, np.radians(3.0), h_dir, 1.1)
    h_eci = quat.rotate_body_to_eci(q0, J_ASYM * w0)
    np.testing.assert_allclose(h_eci / np.linalg.norm(h_eci), h_dir / np.linalg.norm(h_dir), atol=1e-12)
    assert np.isclose(w0[2], 2.0 * np.pi * 0.3)
    for u, v in (([1.0, 0, 0], [0, 1.0, 0]), ([0, 0, 1.0], [0, 0, -1.0]), ([1.0, 2, 3], [1.0, 2, 3])):
        q = align_quaternion(u, v)
        np.testing.assert_allclose(quat.rotate_body_to_eci(q, np.array(u) / np.linalg.norm(u)),
                                   np.array(v) / np.linalg.norm(v), atol=1e-12)
