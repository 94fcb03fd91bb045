"""Square-root RTS smoother against batch least squares over the whole segment."""
from __future__ import annotations

import numpy as np

from spin_att_nodes.gnss.smoother import rts_smooth
from spin_att_nodes.gnss.srif import process_noise_information, srif_step


def test_smoother_matches_batch_least_squares() -> None:
    rng = np.random.default_rng(7)
    n, m, steps = 5, 4, 9
    f = np.eye(n) + 0.05 * rng.normal(size=(n, n))
    a = rng.normal(size=(n, n))
    q = a @ a.T * 0.02 + 0.01 * np.eye(n)
    h = rng.normal(size=(m, n))
    w = np.diag(rng.uniform(0.5, 2.0, m))  # measurement whitening W
    r0 = np.triu(rng.normal(size=(n, n))) + 2.0 * np.eye(n)
    z0 = rng.normal(size=n)
    ys = rng.normal(size=(steps, m))
    r_vv = process_noise_information(q)
    # forward SRIF pass, keeping the smoother rows; measurements at x_0..x_{K-1}
    r_k, z_k = r0, z0
    keep = []
    for y in ys:
        st = srif_step(r_k, z_k, np.linalg.inv(f), r_vv, w @ h, w @ y)
        keep.append(st)
        r_k, z_k = st.r_next, st.z_next
    sm = rts_smooth(
        f,
        np.stack([s.rt_vv for s in keep]),
        np.stack([s.rt_vx for s in keep]),
        np.stack([s.zeta_v for s in keep]),
        r_k,
        z_k,
    )
    # batch least squares in the unknowns x_0..x_K
    nx = (steps + 1) * n
    rows, rhs = [], []

    def block(i: int, mat: np.ndarray) -> np.ndarray:
        out = np.zeros((mat.shape[0], nx))
        out[:, i * n : (i + 1) * n] = mat
        return out

    rows.append(block(0, r0))
    rhs.append(z0)
    for k, y in enumerate(ys):
        rows.append(block(k, w @ h))
        rhs.append(w @ y)
        rows.append(block(k + 1, r_vv) - block(k, r_vv @ f))
        rhs.append(np.zeros(n))
    a_mat = np.vstack(rows)
    b = np.concatenate(rhs)
    x_ls = np.linalg.lstsq(a_mat, b, rcond=None)[0].reshape(steps + 1, n)
    cov_ls = np.linalg.inv(a_mat.T @ a_mat)
    np.testing.assert_allclose(sm.x, x_ls, rtol=0, atol=1e-9)
    for k in range(steps + 1):
        np.testing.assert_allclose(sm.covariance[k], cov_ls[k * n : (k + 1) * n, k * n : (k + 1) * n], rtol=0, atol=1e-9)
