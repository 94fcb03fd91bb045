"""Eq. (9) model: Jacobian by differences; the exact arc-integer ILS against LAMBDA and enumeration."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from spin_att_nodes.attitude import dynamics, lambda_, models
from spin_att_nodes.attitude import quaternion as quat

J = np.diag([6.0, 6.3, 0.9])
LAM = 0.1903


def test_prediction_and_jacobian() -> None:
    rng = np.random.default_rng(4)
    q0 = quat.random_uniform(rng, 2)
    w0 = np.array([[0.05, 0.02, 1.9], [-0.1, 0.0, 2.0]])
    t = np.array([0.0, 1.3, 4.4])
    idx = np.array([0, 1, 1, 2])
    shift = np.array([0.0, 4e-4, -6e-4, 1e-3])  # measurement times a little off their nodes
    los = rng.standard_normal((4, 3))
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    b = np.array([[0.3, 0.05, 0.0]] * 4)
    prop = dynamics.propagate(w0, t, J, 0.005)
    h, jac = models.predict_single_diff(q0, prop, idx, shift, los, b)
    # Direct evaluation of los^T A^T(q) b at the exact measurement times.
    exact = dynamics.propagate(w0, t[idx] + shift, J, 0.005)
    q_t = dynamics.attitude(q0, exact)
    np.testing.assert_allclose(h, np.einsum("mi,kmij,mj->km", los, quat.rotation_matrix(q_t), b), atol=5e-8)
    eps = 1e-6
    for i in range(6):
        dx = np.zeros(6)
        dx[i] = eps
        hp, hm = [
            models.predict_single_diff(
                quat.multiply(q0, quat.from_rotation_vector(s * dx[:3])), dynamics.propagate(w0 + s * dx[3:], t, J, 0.005),
                idx, shift, los, b,
            )[0]
            for s in (1.0, -1.0)
        ]
        np.testing.assert_allclose((hp - hm) / (2 * eps), jac[:, :, i], rtol=1e-5, atol=1e-7)


def _problem(rng: np.random.Generator, n_arcs: int, spread_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    per_arc = rng.integers(1, 4, n_arcs)
    arc = np.repeat(np.arange(n_arcs), per_arc)
    sigma = rng.uniform(0.003, 0.03, arc.size)
    r = 0.05 + LAM * rng.integers(-5, 5, n_arcs)[arc] + rng.uniform(-spread_m, spread_m, arc.size)
    return r, sigma, arc, int(rng.integers(n_arcs))


@pytest.mark.parametrize("spread_m", [0.01, 0.3])
def test_arc_integers_equal_lambda(spread_m: float) -> None:
    rng = np.random.default_rng(11)
    for _ in range(40):
        n_arcs = int(rng.integers(2, 14))
        r, sigma, arc, ref = _problem(rng, n_arcs, spread_m)
        fix = models.fix_arc_integers(r[None], 1.0 / sigma**2, arc, n_arcs, ref, LAM)
        n_hat, q_n, float_cost = models.float_ambiguities(r, sigma, arc, n_arcs, ref, LAM)
        res = lambda_.solve(n_hat, q_n)
        others = [p for p in range(n_arcs) if p != ref]
        assert fix.integers[0, ref] == 0
        assert fix.cost[0] == pytest.approx(float_cost + res.squared_norm_best, rel=1e-8, abs=1e-8)
        if res.squared_norm_second - res.squared_norm_best > 1e-6:
            assert fix.integers[0, others].tolist() == res.best.tolist()


def test_arc_integers_by_enumeration() -> None:
    rng = np.random.default_rng(12)
    for _ in range(10):
        r, sigma, arc, ref = _problem(rng, 4, 0.3)
        w = 1.0 / sigma**2
        grid = np.array(list(itertools.product(range(-16, 17), repeat=3)))
        ints = np.insert(grid, ref, 0, axis=1)  # integers are generated within +-5 of each other
        e = r[None] - LAM * ints[:, arc]
        e = e - ((e @ w) / w.sum())[:, None]
        best = float(np.min(e**2 @ w))
        fix = models.fix_arc_integers(r[None], w, arc, 4, ref, LAM)
        assert fix.cost[0] == pytest.approx(best, rel=1e-9)
        np.testing.assert_allclose(fix.residual_m[0], r - fix.delta_rho0_m[0] - LAM * fix.integers[0][arc], atol=1e-15)


def test_arc_integers_vectorised_over_candidates() -> None:
    rng = np.random.default_rng(13)
    r, sigma, arc, ref = _problem(rng, 9, 0.3)
    rows = np.stack([r, r + 0.07, r[::-1]])
    both = models.fix_arc_integers(rows, 1.0 / sigma**2, arc, 9, ref, LAM)
    for k in range(3):
        one = models.fix_arc_integers(rows[k][None], 1.0 / sigma**2, arc, 9, ref, LAM)
        assert one.cost[0] == pytest.approx(both.cost[k], rel=1e-12)
        assert one.integers[0].tolist() == both.integers[k].tolist()


def test_float_ambiguities_match_least_squares() -> None:
    rng = np.random.default_rng(14)
    r, sigma, arc, ref = _problem(rng, 5, 0.3)
    n_hat, q_n, float_cost = models.float_ambiguities(r, sigma, arc, 5, ref, LAM)
    others = [p for p in range(5) if p != ref]
    a = np.zeros((r.size, 5))
    a[:, 0] = 1.0
    for c, p in enumerate(others):
        a[arc == p, 1 + c] = LAM
    x, res, *_ = np.linalg.lstsq(a / sigma[:, None], r / sigma, rcond=None)
    np.testing.assert_allclose(n_hat, x[1:], rtol=1e-9)
    assert float_cost == pytest.approx(float(res[0]) if res.size else 0.0, rel=1e-8, abs=1e-10)
    cov = np.linalg.inv((a / sigma[:, None]).T @ (a / sigma[:, None]))
    np.testing.assert_allclose(q_n, cov[1:, 1:], rtol=1e-8)


def test_best_sample_takes_the_smallest_sigma() -> None:
    t = np.arange(4) * 1e-3
    assert models.best_sample(t, np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.3, 0.2, 0.1, 0.2])) == (0.002, 3.0, 0.1)


def test_correlated_mean_gives_fully_correlated_errors_their_own_sigma() -> None:
    t = np.array([0.0, 0.001, 0.002, 0.003])
    s = np.array([0.2, 0.1, 0.1, 0.2])  # weights 1/s^2 = 25, 100, 100, 25: w = 0.1, 0.4, 0.4, 0.1
    t_w, z_w, s_w = models.correlated_mean(t, np.array([1.0, 2.0, 3.0, 5.0]), s)
    assert (t_w, z_w, s_w) == pytest.approx((0.0015, 2.6, 0.12))
    # errors e_i = s_i u (fully correlated): the mean's error is s_w u for every u
    u = np.array([-1.3, 0.4, 2.0])
    errors = [models.correlated_mean(t, 7.0 + s * ui, s)[1] - 7.0 for ui in u]
    np.testing.assert_allclose(errors, 0.12 * u, rtol=1e-12)


def test_reduce_arc_independent_samples_is_the_weighted_mean() -> None:
    t = np.arange(5) * 1e-3
    z = np.array([1.0, 2.0, 3.0, 2.0, 1.0])
    s = np.array([1.0, 2.0, 1.0, 2.0, 1.0])
    t_w, z_w, s_w = models.reduce_arc(t, z, s, 0.0)
    w = 1.0 / s**2
    assert z_w == pytest.approx((w @ z) / w.sum())
    assert t_w == pytest.approx((w @ t) / w.sum())
    assert s_w == pytest.approx(1.0 / np.sqrt(w.sum()))


def test_reduce_arc_is_exact_for_a_linear_signal_and_its_sigma_matches_monte_carlo() -> None:
    rng = np.random.default_rng(21)
    t = 5.8e-4 + np.arange(23) * 1e-3
    s = 0.004 * (1.0 + 0.5 * np.abs(t - t.mean()) / np.ptp(t))
    tau = 0.004
    t_w, z_w, s_w = models.reduce_arc(t, 0.3 + 0.57 * t, s, tau)
    assert z_w == pytest.approx(0.3 + 0.57 * t_w, abs=1e-14)
    rho = np.exp(-np.abs(t[:, None] - t[None, :]) / tau)
    chol = np.linalg.cholesky(s[:, None] * s[None, :] * rho)
    est = [models.reduce_arc(t, chol @ rng.standard_normal(23), s, tau)[1] for _ in range(4000)]
    assert np.std(est) == pytest.approx(s_w, rel=0.05)
    assert s_w < s.min()  # the arc holds more information than one sample
