"""The Section IV batch estimator on synthetic batches with known truth."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.attitude import batch, dynamics
from spin_att_nodes.attitude import quaternion as quat

from . import synthetic as syn

SETTINGS = batch.EstimatorSettings(inertia_kg_m2=syn.INERTIA, spin_period_s=syn.SPIN_PERIOD_S, max_step_s=0.02)


def _errors(sol: batch.BatchSolution, q0: np.ndarray, w0: np.ndarray) -> np.ndarray:
    return np.concatenate([quat.attitude_error_body_rad(sol.q0, q0), sol.omega0_rad_s - w0])


@pytest.mark.parametrize("seed", [0, 1])
def test_noise_free_batch_recovers_the_exact_state(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q0, w0 = syn.true_state(rng)
    data, ints = syn.make_batch(rng, q0, w0, n_sats=6, n_bursts=8, noise=False)
    sol = batch.solve_batch(data, SETTINGS, np.random.default_rng(100 + seed))
    assert sol.converged and sol.status_reason == ""
    err = _errors(sol, q0, w0)
    assert np.max(np.abs(err)) < 1e-7
    assert sol.cost < 1e-9
    assert sol.integers.tolist() == (ints - ints[sol.reference_arc]).tolist()
    assert sol.delta_rho0_m == pytest.approx(0.037 + syn.LAMBDA_L1_M * ints[sol.reference_arc], abs=1e-8)
    assert 1 <= sol.restarts <= SETTINGS.max_restarts and sol.iterations >= 1


def test_noise_free_batch_with_the_epoch_mid_window_recovers_the_state_there() -> None:
    rng = np.random.default_rng(3)
    q_start, w_start = syn.true_state(rng)
    data, _ = syn.make_batch(rng, q_start, w_start, n_sats=6, n_bursts=8, noise=False)
    # The truth at the window middle, from the same forward propagation that made the phases.
    t_mid = 0.5 * (data.t_rel_s.min() + data.t_rel_s.max())
    prop = dynamics.propagate(w_start, [t_mid], syn.INERTIA, max_step_s=0.01)
    q_mid, w_mid = dynamics.attitude(q_start, prop)[0], prop.omega_rad_s[0]
    mid = batch.BatchData(data.t_rel_s - t_mid, data.z_m, data.sigma_m, data.los_eci, data.baseline_body_m,
                          data.arc_index, data.wavelength_m)
    assert mid.t_rel_s.min() < 0.0 < mid.t_rel_s.max()
    sol = batch.solve_batch(mid, SETTINGS, np.random.default_rng(7))
    assert sol.converged and sol.cost < 1e-9
    assert np.max(np.abs(_errors(sol, q_mid, w_mid))) < 1e-7


def test_noisy_batch_error_is_consistent_with_its_covariance() -> None:
    nees = []
    for seed in range(3):
        rng = np.random.default_rng(20 + seed)
        q0, w0 = syn.true_state(rng)
        data, ints = syn.make_batch(rng, q0, w0)
        sol = batch.solve_batch(data, SETTINGS, np.random.default_rng(seed))
        assert sol.converged and sol.cost <= sol.chi2_threshold
        assert sol.integers.tolist() == (ints - ints[sol.reference_arc]).tolist()
        assert sol.ratio > 3.0 and 0.99 < sol.success_rate <= 1.0
        err = _errors(sol, q0, w0)
        nees.append(float(err @ np.linalg.solve(sol.covariance, err)))
    # chi-square(6) per batch: each below its 99.99 % point, sum below the 99.9 % point of chi2(18).
    assert max(nees) < 27.9 and sum(nees) < 42.3


def test_seeded_search_is_deterministic_and_extra_start_is_used() -> None:
    rng = np.random.default_rng(5)
    q0, w0 = syn.true_state(rng)
    data, _ = syn.make_batch(rng, q0, w0, n_sats=6, n_bursts=10)
    a = batch.solve_batch(data, SETTINGS, np.random.default_rng(9))
    b = batch.solve_batch(data, SETTINGS, np.random.default_rng(9))
    assert np.array_equal(a.q0, b.q0) and np.array_equal(a.covariance, b.covariance) and a.restarts == b.restarts
    # A start near the truth (e.g. the previous batch propagated) converges at once.
    near = quat.multiply(q0, quat.from_rotation_vector(np.array([0.02, -0.01, 0.03])))
    c = batch.solve_batch(data, SETTINGS, np.random.default_rng(9), extra_starts=((near, w0 + 0.001),))
    assert c.converged and c.restarts == 1
    assert np.linalg.norm(quat.attitude_error_body_rad(c.q0, a.q0)) < 1e-6


def test_restart_budget_exhausted_is_reported() -> None:
    rng = np.random.default_rng(6)
    q0, w0 = syn.true_state(rng)
    data, _ = syn.make_batch(rng, q0, w0, n_sats=5, n_bursts=6)
    # Sigmas 30x optimistic: no minimum is chi-square consistent or repeated-and-plausible.
    bad = batch.BatchData(data.t_rel_s, data.z_m, data.sigma_m / 30.0, data.los_eci, data.baseline_body_m, data.arc_index, data.wavelength_m)
    small = batch.EstimatorSettings(syn.INERTIA, syn.SPIN_PERIOD_S, screen_starts=64, max_restarts=16)
    sol = batch.solve_batch(bad, small, np.random.default_rng(1))
    assert not sol.converged and "in 16 restarts" in sol.status_reason


def test_bad_batch_data() -> None:
    with pytest.raises(batch.BatchError, match="inconsistent shapes"):
        batch.BatchData(np.zeros(3), np.zeros(3), np.ones(2), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3, dtype=np.int64), 0.19)
    with pytest.raises(batch.BatchError, match="non-finite"):
        batch.BatchData(np.zeros(2), np.array([0.0, np.nan]), np.ones(2), np.ones((2, 3)), np.zeros((2, 3)), np.arange(2), 0.19)
    tiny = batch.BatchData(np.zeros(4), np.zeros(4), np.ones(4), np.ones((4, 3)), np.zeros((4, 3)), np.arange(4), 0.19)
    with pytest.raises(batch.BatchError, match="cannot determine"):
        batch.solve_batch(tiny, SETTINGS, np.random.default_rng(0))


def test_repeated_minimum_accepts_moderately_optimistic_sigmas() -> None:
    rng = np.random.default_rng(8)
    q0, w0 = syn.true_state(rng)
    data, ints = syn.make_batch(rng, q0, w0, n_sats=8, n_bursts=12)
    # Sigmas 2x optimistic: the cost is ~4x its chi-square bound, so only the repeated-minimum rule can stop.
    opt = batch.BatchData(data.t_rel_s, data.z_m, data.sigma_m / 2.0, data.los_eci, data.baseline_body_m, data.arc_index, data.wavelength_m)
    sol = batch.solve_batch(opt, SETTINGS, np.random.default_rng(2))
    assert sol.cost > sol.chi2_threshold
    assert sol.converged and sol.status_reason == ""
    assert sol.integers.tolist() == (ints - ints[sol.reference_arc]).tolist()
    assert np.linalg.norm(quat.attitude_error_body_rad(sol.q0, q0)) < np.radians(1.0)
