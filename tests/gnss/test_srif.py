"""SRIF step (Eqs. 6-7) against an independent covariance-form Kalman filter."""
from __future__ import annotations

import numpy as np

from spin_att_nodes.gnss.srif import process_noise_information, srif_covariance, srif_estimate, srif_step


def _system(rng: np.random.Generator, n: int = 5, m: int = 4):
    f = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    a = rng.normal(size=(n, n))
    q = a @ a.T * 0.01 + 0.01 * np.eye(n)
    h = rng.normal(size=(m, n))
    b = rng.normal(size=(m, m))
    r_meas = b @ b.T + 0.5 * np.eye(m)
    return f, q, h, r_meas


def test_srif_matches_covariance_kalman_filter() -> None:
    rng = np.random.default_rng(4)
    n, m, steps = 5, 4, 12
    f, q, h, r_meas = _system(rng, n, m)
    x0 = rng.normal(size=n)
    p0 = np.diag(rng.uniform(0.5, 3.0, n))
    ys = rng.normal(size=(steps, m))
    # covariance form: update x_k with y_k, then predict x_{k+1}
    x, p = x0.copy(), p0.copy()
    kf_x, kf_p, kf_chi2 = [], [], []
    for y in ys:
        s = h @ p @ h.T + r_meas
        nu = y - h @ x
        k = p @ h.T @ np.linalg.inv(s)
        kf_chi2.append(nu @ np.linalg.solve(s, nu))
        x = x + k @ nu
        p = (np.eye(n) - k @ h) @ p @ (np.eye(n) - k @ h).T + k @ r_meas @ k.T  # Joseph form
        x = f @ x
        p = f @ p @ f.T + q
        kf_x.append(x)
        kf_p.append(p)
    # square-root information form
    w = np.linalg.inv(np.linalg.cholesky(r_meas))
    r_k = np.linalg.inv(np.linalg.cholesky(p0))
    z_k = r_k @ x0
    f_inv = np.linalg.inv(f)
    r_vv = process_noise_information(q)
    for i, y in enumerate(ys):
        x_prior = srif_estimate(r_k, z_k)
        step = srif_step(r_k, z_k, f_inv, r_vv, w @ h, w @ y)
        r_k, z_k = step.r_next, step.z_next
        np.testing.assert_allclose(srif_estimate(r_k, z_k), kf_x[i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(srif_covariance(r_k), kf_p[i], rtol=0, atol=1e-9)
        # ||zeta_r||^2 is the normalised innovation squared of the step
        assert abs(step.residual_sq - kf_chi2[i]) < 1e-9 * max(1.0, kf_chi2[i]), x_prior


def test_srif_step_batched_equals_loop() -> None:
    rng = np.random.default_rng(5)
    f, q, h, r_meas = _system(rng)
    w = np.linalg.inv(np.linalg.cholesky(r_meas))
    r_vv = process_noise_information(q)
    r0 = np.triu(rng.normal(size=(3, 5, 5))) + 3 * np.eye(5)
    z0 = rng.normal(size=(3, 5))
    ys = rng.normal(size=(3, 4))
    batched = srif_step(r0, z0, np.linalg.inv(f), r_vv, w @ h, ys @ w.T)
    for i in range(3):
        one = srif_step(r0[i], z0[i], np.linalg.inv(f), r_vv, w @ h, w @ ys[i])
        np.testing.assert_allclose(srif_covariance(batched.r_next[i]), srif_covariance(one.r_next), atol=1e-12)
        np.testing.assert_allclose(batched.residual_sq[i], one.residual_sq, atol=1e-12)
