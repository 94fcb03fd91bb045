"""Issue 14: the compiled kernels of the attitude batch (:mod:`spin_att_nodes.attitude.kernels`)
compute what the numpy code of before computed.

Reference: ``tests/data/reference/batch_kernels_reference.npz``, the outputs of main at a520820
(``models.fix_arc_integers`` in numpy, LAMBDA's loops in Python) on the inputs of
:mod:`kernel_reference`. LAMBDA is scalar arithmetic in the same order: equal bit for bit. The
integer fix sums ``r w`` in a loop where numpy called BLAS (another summation order), so its
floats agree to 1e-12 relative and its integers exactly.
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.attitude import kernels, lambda_, models
from spin_att_nodes.attitude import quaternion as quat

from .kernel_reference import LAMBDA_M, fix_cases, lambda_cases

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "reference" / "batch_kernels_reference.npz"
FIX_REL_TOL = 1e-12


@pytest.fixture(scope="module")
def store() -> Iterator[dict[str, Any]]:
    with np.load(REFERENCE, allow_pickle=False) as z:
        yield {k: z[k] for k in z.files}


def _close(new: np.ndarray, ref: np.ndarray, scale: float) -> bool:
    return bool(np.all(np.abs(new - ref) <= FIX_REL_TOL * np.maximum(scale, np.abs(ref))))


def test_the_stored_inputs_are_the_seeded_cases(store: dict[str, Any]) -> None:
    for i, case in enumerate(fix_cases()):
        np.testing.assert_array_equal(store[f"fix{i}.residual_m"], case["residual_m"])
    for i, case in enumerate(lambda_cases()):
        np.testing.assert_array_equal(store[f"lambda{i}.q"], case["q"])


def test_integer_fix_equals_the_numpy_code_of_before(store: dict[str, Any]) -> None:
    for i, case in enumerate(fix_cases()):
        fix = models.fix_arc_integers(case["residual_m"], case["weight_m2"], case["arc_index"], case["n_arcs"],
                                      case["reference_arc"], LAMBDA_M)
        np.testing.assert_array_equal(fix.integers, store[f"fix{i}.integers"])
        assert _close(fix.delta_rho0_m, store[f"fix{i}.delta_rho0_m"], LAMBDA_M)
        assert _close(fix.residual_m, store[f"fix{i}.residual_out_m"], LAMBDA_M)
        assert _close(fix.cost, store[f"fix{i}.cost"], 1.0)


def test_integer_fix_comparison_can_fail(store: dict[str, Any]) -> None:
    """Another reference arc changes the integers: the comparison above sees it."""
    case = fix_cases()[0]
    fix = models.fix_arc_integers(case["residual_m"], case["weight_m2"], case["arc_index"], case["n_arcs"],
                                  (case["reference_arc"] + 1) % case["n_arcs"], LAMBDA_M)
    assert not np.array_equal(fix.integers, store["fix0.integers"])


def test_lambda_equals_the_loops_of_before_bit_for_bit(store: dict[str, Any]) -> None:
    for i, case in enumerate(lambda_cases()):
        key = f"lambda{i}"
        low, d = lambda_.ltdl(case["q"])
        np.testing.assert_array_equal(low, store[f"{key}.low"])
        np.testing.assert_array_equal(d, store[f"{key}.d"])
        z = lambda_.reduce(low, d)
        np.testing.assert_array_equal(z, store[f"{key}.z"])
        np.testing.assert_array_equal(low, store[f"{key}.low_reduced"])
        np.testing.assert_array_equal(d, store[f"{key}.d_reduced"])
        cand, sq = lambda_.search(low, d, z.T @ (case["a_hat"] - np.floor(case["a_hat"] + 0.5)), m=3)
        np.testing.assert_array_equal(cand, store[f"{key}.cand"])
        np.testing.assert_array_equal(sq, store[f"{key}.sq"])
        res = lambda_.solve(case["a_hat"], case["q"])
        np.testing.assert_array_equal(res.best, store[f"{key}.best"])
        np.testing.assert_array_equal(res.second, store[f"{key}.second"])
        assert res.ratio == store[f"{key}.ratio"] and res.success_rate == store[f"{key}.success_rate"]


def test_the_reference_decorrelates() -> None:
    """The stored dense cases take the reduction through permutations (Z is not a permutation
    of the identity with Gauss steps only on the diagonal)."""
    case = lambda_cases()[-1]
    low, d = lambda_.ltdl(case["q"])
    z = lambda_.reduce(low, d)
    assert np.count_nonzero(z) > 2 * z.shape[0]


def test_search_that_does_not_finish_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    low, d = lambda_.ltdl(np.diag([0.3, 0.2, 0.1]))
    monkeypatch.setattr(lambda_, "SEARCH_LOOP_MAX", 2)
    with pytest.raises(lambda_.LambdaError, match="did not finish"):
        lambda_.search(low, d, np.array([0.4, 0.3, 0.2]))


def _screen_case(k: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(3)
    m = 50
    q = quat.random_uniform(rng, k)
    los = rng.standard_normal((m, 3))
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    b = np.tile([0.4, 0.1, 0.02], (m, 1)) + 0.01 * rng.standard_normal((m, 3))
    z = rng.normal(0.0, 0.3, m)
    w = 1.0 / rng.uniform(0.003, 0.006, m) ** 2
    return q, los, b, z, w, np.arange(m, dtype=np.int64) // 2


def _numpy_screen_fix(q: np.ndarray, los: np.ndarray, b: np.ndarray, z: np.ndarray, w: np.ndarray,
                      arc: np.ndarray) -> tuple[models.ArcIntegerFix, np.ndarray]:
    """The screening's cost and Jacobian as the numpy code of before wrote them (batch._screen at a520820)."""
    los_b0 = np.matmul(los[None], quat.rotation_matrix(q))
    fix = models.fix_arc_integers(z[None] - np.sum(los_b0 * b[None], axis=2), w, arc, arc.max() + 1, 3, LAMBDA_M)
    return fix, np.cross(b[None], los_b0)


def test_screen_costs_are_the_integer_fix_of_the_geometric_term() -> None:
    q, los, b, z, w, arc = _screen_case(9)
    cost = np.empty(q.shape[0])
    kernels.screen_costs(q, los, b, z, w, arc, arc.max() + 1, 3, LAMBDA_M, cost)
    np.testing.assert_allclose(cost, _numpy_screen_fix(q, los, b, z, w, arc)[0].cost, rtol=1e-12)


def test_screen_refinement_equals_the_numpy_steps_of_before() -> None:
    """``screen_refine`` = the vectorised Gauss-Newton steps of a520820's ``batch._screen`` (kept
    here), to rounding."""
    q, los, b, z, w, arc = _screen_case(40)
    fix, jac = _numpy_screen_fix(q, los, b, z, w, arc)
    q_old = q.copy()
    for _ in range(3):
        jw_t = np.swapaxes(jac * w[None, :, None], 1, 2)
        s = jw_t.sum(axis=2)
        n_mat = np.matmul(jw_t, jac) - s[:, :, None] * s[:, None, :] / w.sum()
        grad = np.matmul(jw_t, fix.residual_m[:, :, None])[:, :, 0]
        n_mat += 1e-9 * np.einsum("kii->k", n_mat)[:, None, None] * np.eye(3)
        step = np.linalg.solve(n_mat, grad[:, :, None])[:, :, 0]
        step *= np.minimum(1.0, 0.3 / np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1e-300))
        q_new = quat.multiply(q_old, quat.from_rotation_vector(step))
        fix_new, jac_new = _numpy_screen_fix(q_new, los, b, z, w, arc)
        better = fix_new.cost < fix.cost
        q_old = np.where(better[:, None], q_new, q_old)
        jac = np.where(better[:, None, None], jac_new, jac)
        fix = models.ArcIntegerFix(*(np.where(better.reshape(-1, *[1] * (x.ndim - 1)), y, x)
                                     for x, y in zip((fix.delta_rho0_m, fix.integers, fix.residual_m, fix.cost),
                                                     (fix_new.delta_rho0_m, fix_new.integers, fix_new.residual_m,
                                                      fix_new.cost), strict=True)))
    cost = np.empty(q.shape[0])
    kernels.screen_refine(q, los, b, z, w, arc, arc.max() + 1, 3, LAMBDA_M, 3, 0.3, cost)
    assert np.count_nonzero(np.abs(q - _screen_case(40)[0]).max(axis=1) > 1e-3) > 20  # most draws moved
    np.testing.assert_allclose(q, q_old, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(cost, fix.cost, rtol=1e-12)


def test_pairwise_sum_is_numpys() -> None:
    rng = np.random.default_rng(8)
    for n in (0, 1, 7, 8, 9, 127, 128, 129, 131, 255, 256, 257, 1000, 4099):
        a = rng.standard_normal(n + 3) * rng.uniform(1.0, 1e6, n + 3)
        assert kernels.pairwise_sum(a, 3, n) == a[3:].sum()


def test_breakpoint_order_sorts() -> None:
    rng = np.random.default_rng(9)
    for n in (1, 2, 5, 131):
        y = np.concatenate([rng.uniform(0.0, 1.0, n), [0.0, 1.0, 0.5, 0.5, np.nextafter(1.0, 0.0)]])
        order = kernels._argsort_unit(y, np.empty(2 * y.size + 1, dtype=np.int64))
        np.testing.assert_array_equal(order, np.argsort(y, kind="stable"))


def test_mod_one_by_floor_is_numpys() -> None:
    """What the kernel's breakpoints rely on: ``v - floor(v)`` equals ``numpy.mod(v, 1.0)`` to the
    bit, also where it rounds to 1."""
    rng = np.random.default_rng(10)
    v = np.concatenate([rng.normal(0.0, 1e3, 10_000), [-1e-20, -0.0, 0.0, -1.0, 3.0, -2.5, 1e15 + 0.5]])
    assert np.array_equal(v - np.floor(v), np.mod(v, 1.0))
