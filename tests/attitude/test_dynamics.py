"""Propagator against the analytic axisymmetric torque-free rotor; sensitivities by differences."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.attitude import dynamics
from spin_att_nodes.attitude import quaternion as quat

J_AXI = np.diag([6.0, 6.0, 0.9])
J_TRI = np.array([[6.0, 0.1, 0.0], [0.1, 6.4, -0.05], [0.0, -0.05, 0.9]])


def _analytic_axisymmetric(q0: np.ndarray, w0: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q(t) = exp(Op t h_eci / 2) (x) q0 (x) exp(Or t z / 2): precession about the inertial
    angular momentum at Op = |H| / J_t, and the body spin about z at Or = w_z (J_t - J_z) / J_t."""
    jt, jz = J_AXI[0, 0], J_AXI[2, 2]
    h_body = J_AXI @ w0
    h_eci = quat.rotate_body_to_eci(q0, h_body / np.linalg.norm(h_body))
    om_p = np.linalg.norm(h_body) / jt
    om_r = w0[2] * (jt - jz) / jt
    q = quat.multiply(
        quat.multiply(quat.from_rotation_vector(om_p * t[:, None] * h_eci), q0),
        quat.from_rotation_vector(om_r * t[:, None] * np.array([0.0, 0.0, 1.0])),
    )
    lam = w0[2] * (jz - jt) / jt
    c, s = np.cos(lam * t), np.sin(lam * t)
    w = np.stack([c * w0[0] - s * w0[1], s * w0[0] + c * w0[1], np.full_like(t, w0[2])], axis=1)
    return q, w


def test_axisymmetric_torque_free_solution() -> None:
    rng = np.random.default_rng(0)
    q0 = quat.random_uniform(rng)
    w0 = np.array([0.04, -0.03, 1.9])
    t = np.sort(rng.uniform(0.0, 6.0, 30))
    prop = dynamics.propagate(w0, t, J_AXI, max_step_s=0.01)
    q_ref, w_ref = _analytic_axisymmetric(q0, w0, t)
    err = quat.attitude_error_body_rad(dynamics.attitude(q0, prop), q_ref)
    assert np.max(np.linalg.norm(err, axis=-1)) < 1e-8
    np.testing.assert_allclose(prop.omega_rad_s, w_ref, atol=1e-10)
    # The default step keeps the attitude error far below the phase noise (< 1e-5 rad).
    coarse = dynamics.propagate(w0, t, J_AXI)
    err = quat.attitude_error_body_rad(dynamics.attitude(q0, coarse), q_ref)
    assert np.max(np.linalg.norm(err, axis=-1)) < 1e-5


def test_constant_rate_about_a_principal_axis() -> None:
    w0 = np.array([0.0, 0.0, 1.7])
    t = np.array([0.5, 1.0, 3.3])
    prop = dynamics.propagate(w0, t, J_TRI * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]]), max_step_s=0.01)
    expected = quat.from_rotation_vector(w0[None] * t[:, None])
    np.testing.assert_allclose(prop.p, expected, atol=1e-10)


def test_invariants_of_an_asymmetric_body() -> None:
    w0 = np.array([0.3, -0.2, 1.8])
    t = np.linspace(0.0, 6.0, 7)
    prop = dynamics.propagate(w0, t, J_TRI, max_step_s=0.01)
    w = prop.omega_rad_s
    energy = np.einsum("ni,ij,nj->n", w, J_TRI, w)
    assert np.ptp(energy) < 1e-9 * energy[0]
    h_eci = quat.rotate_body_to_eci(prop.p, w @ J_TRI.T)
    assert np.max(np.abs(h_eci - h_eci[0])) < 1e-8 * np.linalg.norm(h_eci[0])


def test_phi_qq_is_linear_in_q0() -> None:
    rng = np.random.default_rng(1)
    q0 = quat.random_uniform(rng, 3)
    prop = dynamics.propagate(np.array([[0.1, 0.0, 1.9]] * 3), [0.7, 2.0], J_TRI)
    np.testing.assert_allclose(np.einsum("knij,kj->kni", dynamics.phi_qq(prop), q0), dynamics.attitude(q0, prop), atol=1e-14)


def test_sensitivities_against_central_differences() -> None:
    rng = np.random.default_rng(2)
    q0 = quat.random_uniform(rng)
    w0 = np.array([0.25, -0.15, 1.85])
    t = np.array([0.3, 2.1, 4.7, 6.0])
    step = 0.005
    prop = dynamics.propagate(w0, t, J_TRI, step)
    q_ref = dynamics.attitude(q0, prop)
    eps = 1e-6
    for i in range(3):
        dw = np.zeros(3)
        dw[i] = eps
        plus = dynamics.propagate(w0 + dw, t, J_TRI, step)
        minus = dynamics.propagate(w0 - dw, t, J_TRI, step)
        d_theta = (
            quat.attitude_error_body_rad(dynamics.attitude(q0, plus), q_ref)
            - quat.attitude_error_body_rad(dynamics.attitude(q0, minus), q_ref)
        ) / (2 * eps)
        np.testing.assert_allclose(d_theta, prop.phi_theta_omega[:, :, i], atol=1e-6)
        d_omega = (plus.omega_rad_s - minus.omega_rad_s) / (2 * eps)
        np.testing.assert_allclose(d_omega, prop.phi_omega_omega[:, :, i], atol=1e-6)
        dq = quat.from_rotation_vector(dw)
        d_theta0 = quat.attitude_error_body_rad(dynamics.attitude(quat.multiply(q0, dq), prop), q_ref) / eps
        np.testing.assert_allclose(d_theta0, prop.phi_theta_theta[:, :, i], atol=1e-5)


def test_vectorised_candidates_match_single_runs() -> None:
    w = np.array([[0.1, 0.0, 1.9], [0.0, -0.2, 2.1]])
    t = np.array([5.0, 0.2, 0.2, 3.0])
    both = dynamics.propagate(w, t, J_TRI)
    for k in range(2):
        one = dynamics.propagate(w[k], t, J_TRI)
        np.testing.assert_allclose(both.p[k], one.p, atol=1e-15)
        np.testing.assert_allclose(both.phi_theta_omega[k], one.phi_theta_omega, atol=1e-15)
    assert both.p.shape == (2, 4, 4)


def test_bad_input() -> None:
    with pytest.raises(dynamics.DynamicsError, match="t_s"):
        dynamics.propagate([0.0, 0.0, 1.0], [-0.1], J_TRI)
    with pytest.raises(dynamics.DynamicsError, match="inertia_kg_m2"):
        dynamics.propagate([0.0, 0.0, 1.0], [0.1], np.diag([1.0, -1.0, 1.0]))



def test_dissipation_both_ways_against_the_simulators_integrator() -> None:
    """With a boom dissipation torque (sim.rigid_body's model, DOP853 at 1e-12) the RK4 follows
    the truth forward and backward from the epoch (backward = forward from -omega0 with -c), and
    its Phi_tw, Phi_ww are the central differences of the propagation."""
    from spin_att_nodes.sim.rigid_body import RigidBodyTruth

    j, c = np.array([5.2, 5.0, 1.1]), 0.05
    w0 = np.array([0.1, -0.05, 1.93])
    t = np.linspace(-3.0, 3.0, 61)
    prop = dynamics.propagate_two_sided(w0, t, j, 0.02, c)
    # truth from the state at -3 s (itself from the backward RK4) must come back to w0 at 0
    truth = RigidBodyTruth(0.0, 6.0, prop.p[0], prop.omega_rad_s[0], j, c)
    q_t, w_t = truth.state(t + 3.0)
    q_rel = quat.multiply(quat.conjugate(q_t[30]), q_t)  # body(t) relative to body(0)
    assert np.max(np.abs(quat.attitude_error_body_rad(prop.p, q_rel))) < 1e-7
    assert np.max(np.abs(prop.omega_rad_s - w_t)) < 1e-7
    torque_free = dynamics.propagate_two_sided(w0, t, j, 0.02)
    assert np.max(np.abs(torque_free.omega_rad_s - w_t)) > 1e-3  # the torque matters at this c
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        a, b = (dynamics.propagate_two_sided(w0 + s * e, t, j, 0.02, c) for s in (1.0, -1.0))
        np.testing.assert_allclose(quat.attitude_error_body_rad(a.p, b.p) / (2 * h), prop.phi_theta_omega[:, :, i], atol=1e-6)
        np.testing.assert_allclose((a.omega_rad_s - b.omega_rad_s) / (2 * h), prop.phi_omega_omega[:, :, i], atol=1e-8)
