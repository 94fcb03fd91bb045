"""LAMBDA against RTKLIB's published vectors and exhaustive enumeration."""
from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm

from spin_att_nodes.attitude import lambda_

VECTORS = Path(__file__).resolve().parents[1] / "data" / "reference" / "rtklib_t_lambda_vectors.json"


@pytest.mark.parametrize("case", json.loads(VECTORS.read_text())["tests"], ids=lambda c: c["name"])
def test_rtklib_vectors(case: dict) -> None:
    res = lambda_.solve(case["a"], case["Q"])
    assert res.best.tolist() == case["F_best"]
    assert res.second.tolist() == case["F_second"]
    assert res.squared_norm_best == pytest.approx(case["s"][0], abs=1e-4)
    assert res.squared_norm_second == pytest.approx(case["s"][1], abs=1e-4)
    assert res.ratio == pytest.approx(case["s"][1] / case["s"][0], rel=1e-6)


def _brute_force(a: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Two best integer vectors by enumerating the box that bounds the ellipsoid through them."""
    q_inv = np.linalg.inv(q)
    base = np.floor(a + 0.5)
    trial = [base] + [base + s * e for e in np.eye(a.size) for s in (-1, 1)]
    costs = sorted(float((a - z) @ q_inv @ (a - z)) for z in trial)
    bound = costs[1]  # two distinct vectors lie inside: the two best do too
    half = np.ceil(np.sqrt(bound * np.diag(q)))
    axes = [np.arange(np.floor(a[i] - half[i]), np.ceil(a[i] + half[i]) + 1) for i in range(a.size)]
    grid = np.array(list(itertools.product(*axes)))
    diff = a[None] - grid
    cost = np.einsum("ki,ij,kj->k", diff, q_inv, diff)
    order = np.argsort(cost)
    return grid[order[0]], grid[order[1]], float(cost[order[0]]), float(cost[order[1]])


def _random_cov(rng: np.random.Generator, n: int, cond: float) -> np.ndarray:
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = np.geomspace(1.0, 1.0 / cond, n) * rng.uniform(0.05, 0.5)
    return (u * eig) @ u.T


@pytest.mark.parametrize("cond", [3.0, 1e3, 1e4])
def test_matches_brute_force(cond: float) -> None:
    """Random small problems, well and badly conditioned: the ILS optimum must be identical."""
    rng = np.random.default_rng(int(cond))
    checked = 0
    for _ in range(25):
        n = int(rng.integers(2, 5 if cond < 1e4 else 4))
        q = _random_cov(rng, n, cond)
        a = rng.uniform(-50.0, 50.0, n)
        best, _second, s1, s2 = _brute_force(a, q)
        res = lambda_.solve(a, q)
        assert res.squared_norm_best == pytest.approx(s1, rel=1e-9, abs=1e-9)
        assert res.squared_norm_second == pytest.approx(s2, rel=1e-9, abs=1e-9)
        if s2 - s1 > 1e-9 * (1.0 + s1):  # a unique optimum: the vectors must agree too
            assert res.best.tolist() == best.tolist()
            checked += 1
    assert checked >= 20


def test_factorisation_and_decorrelation_are_exact() -> None:
    rng = np.random.default_rng(7)
    q = _random_cov(rng, 6, 1e4)
    low, d = lambda_.ltdl(q)
    assert np.allclose(np.triu(low, 1), 0.0) and np.allclose(np.diag(low), 1.0)
    np.testing.assert_allclose(low.T @ np.diag(d) @ low, q, rtol=1e-10, atol=1e-14)
    z = lambda_.reduce(low, d)
    assert np.array_equal(z, np.rint(z)) and abs(round(np.linalg.det(z))) == 1
    np.testing.assert_allclose(low.T @ np.diag(d) @ low, z.T @ q @ z, rtol=1e-8, atol=1e-12)
    assert np.max(np.abs(np.tril(low, -1))) <= 0.5 + 1e-12
    # Decorrelation lowers the product of ambiguity variances (same determinant).
    assert np.prod(np.diag(z.T @ q @ z)) < np.prod(np.diag(q))


def test_success_rate_for_a_diagonal_covariance() -> None:
    sig = np.array([0.1, 0.2, 0.3])
    expected = np.prod(2.0 * norm.cdf(1.0 / (2.0 * sig)) - 1.0)
    res = lambda_.solve(np.array([0.1, -0.2, 3.05]), np.diag(sig**2))
    assert res.success_rate == pytest.approx(expected, rel=1e-12)
    assert res.best.tolist() == [0, 0, 3]


def test_success_rate_matches_monte_carlo_for_bootstrapping() -> None:
    rng = np.random.default_rng(3)
    q = _random_cov(rng, 3, 30.0) * 0.4
    res = lambda_.solve(np.zeros(3), q)
    low, d = lambda_.ltdl(q)
    z = lambda_.reduce(low, d)
    # Bootstrapping on the decorrelated ambiguities, sequentially conditioned, from the last.
    chol = np.linalg.cholesky(q)
    qz = z.T @ q @ z
    hits = 0
    n_mc = 8000
    for e in (chol @ rng.standard_normal((3, n_mc))).T:
        zh = z.T @ e
        fixed = np.zeros(3)
        for i in range(2, -1, -1):
            cond = zh[i]
            if i < 2:
                s = slice(i + 1, 3)
                cond = zh[i] - qz[i, s] @ np.linalg.solve(qz[s, s], zh[s] - fixed[s])
            fixed[i] = math.floor(cond + 0.5)
        hits += bool(np.all(fixed == 0))
    assert res.success_rate == pytest.approx(hits / n_mc, abs=0.02)


def test_errors() -> None:
    with pytest.raises(lambda_.LambdaError, match="positive definite"):
        lambda_.solve([0.3, 0.1], [[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(lambda_.LambdaError, match="need a_hat"):
        lambda_.solve([0.3, 0.1], np.eye(3))
