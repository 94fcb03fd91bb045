"""attitude/quaternion.py: the project's conventions, checked against SciPy's independent Rotation."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from spin_att_nodes.attitude import quaternion as quat


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def test_rotation_matrix_is_scipys_body_to_parent_matrix(rng: np.random.Generator) -> None:
    q = quat.random_uniform(rng, 50)
    assert np.allclose(quat.rotation_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-14)
    assert np.allclose(quat.dcm_body_eci(q), np.swapaxes(Rotation.from_quat(q).as_matrix(), 1, 2), atol=1e-14)


def test_attitude_matrix_per_element_equals_the_vectorised_form_of_before(rng: np.random.Generator) -> None:
    """Issue 14: ``dcm_body_eci`` written out per element gives a520820's vectorised
    ``(w^2 - |v|^2) I + 2 v v^T - 2 w [v x]`` (kept here) bit for bit, unit or not."""
    for q in (quat.random_uniform(rng, (8 * 132)).reshape(8, 132, 4), 3.0 * rng.standard_normal((5, 4)),
              np.array([0.0, -0.0, 0.6, -0.8])):
        v, w = q[..., :3], q[..., 3]
        before = (2.0 * v[..., :, None]) * v[..., None, :]
        np.einsum("...ii->...i", before)[...] += (w**2 - np.sum(v * v, axis=-1))[..., None]
        before -= (2.0 * w)[..., None, None] * quat.cross_matrix(v)
        got = quat.dcm_body_eci(q)
        assert np.array_equal(got, before) and np.array_equal(np.signbit(got), np.signbit(before))


def test_multiply_composes_like_scipy(rng: np.random.Generator) -> None:
    p, q = quat.random_uniform(rng, 20), quat.random_uniform(rng, 20)
    expected = (Rotation.from_quat(p) * Rotation.from_quat(q)).as_quat()
    got = quat.multiply(p, q)
    assert np.allclose(np.abs(np.sum(got * expected, axis=1)), 1.0, atol=1e-12)


def test_rotation_vector_round_trip_and_scipy(rng: np.random.Generator) -> None:
    theta = rng.uniform(-1.5, 1.5, (30, 3))
    q = quat.from_rotation_vector(theta)
    assert np.allclose(q, Rotation.from_rotvec(theta).as_quat(), atol=1e-14)
    assert np.allclose(quat.to_rotation_vector(q), theta, atol=1e-12)
    assert np.allclose(quat.from_rotation_vector(np.zeros(3)), [0, 0, 0, 1])


def test_attitude_error_is_the_body_frame_perturbation(rng: np.random.Generator) -> None:
    q_true = quat.random_uniform(rng, 10)
    dtheta = rng.normal(0.0, 0.01, (10, 3))
    q_est = quat.multiply(q_true, quat.from_rotation_vector(dtheta))
    assert np.allclose(quat.attitude_error_body_rad(q_est, q_true), dtheta, atol=1e-14)
    assert np.allclose(quat.attitude_error_body_rad(-q_est, q_true), dtheta, atol=1e-14)  # sign-free


def test_eq10_kinematics_is_a_constant_body_rate_rotation() -> None:
    """Integrating Eq. (10) with constant body rate w gives q0 (x) exp(w t / 2)."""
    w = np.array([0.1, -0.2, 1.9])
    q0 = quat.normalize(np.array([0.3, -0.1, 0.5, 0.8]))

    def rhs(_t: float, q: np.ndarray) -> np.ndarray:
        omega = np.zeros((4, 4))
        omega[:3, :3] = -quat.cross_matrix(w)
        omega[:3, 3] = w
        omega[3, :3] = -w
        return 0.5 * omega @ q

    sol = solve_ivp(rhs, (0.0, 3.0), q0, rtol=1e-12, atol=1e-12)
    expected = quat.multiply(q0, quat.from_rotation_vector(w * 3.0))
    assert np.allclose(sol.y[:, -1], expected, atol=1e-9)


def test_rotations_of_vectors_are_inverse_pairs(rng: np.random.Generator) -> None:
    q = quat.random_uniform(rng, 5)
    v = rng.normal(size=(5, 3))
    assert np.allclose(quat.rotate_eci_to_body(q, quat.rotate_body_to_eci(q, v)), v, atol=1e-14)
    assert np.allclose(quat.rotate_body_to_eci(q, v), Rotation.from_quat(q).apply(v), atol=1e-14)


def test_random_uniform_is_uniform_on_so3() -> None:
    q = quat.random_uniform(np.random.default_rng(3), 20000)
    # For a uniform rotation the rotation angle has density (1 - cos a)/pi: mean angle pi/2 + 2/pi.
    angle = np.linalg.norm(quat.to_rotation_vector(q), axis=1)
    assert abs(angle.mean() - (np.pi / 2 + 2 / np.pi)) < 0.02


def test_slerp_history_follows_a_constant_rate_rotation() -> None:
    w = np.array([0.0, 0.3, 1.88])
    t_hist = np.arange(0.0, 5.0, 0.02)
    q_hist = quat.from_rotation_vector(np.outer(t_hist, w))
    q_hist[1::2] *= -1.0  # sign flips must not matter once made continuous
    q_cont = quat.same_hemisphere(q_hist)
    assert np.all(np.sum(q_cont[1:] * q_cont[:-1], axis=1) > 0)
    t = np.array([0.011, 1.2345, 4.97])
    err = quat.attitude_error_body_rad(quat.slerp_history(t_hist, q_cont, t), quat.from_rotation_vector(np.outer(t, w)))
    assert np.max(np.abs(err)) < 1e-12
