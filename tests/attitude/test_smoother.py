"""The flight-long smoother (issue 13) against independently computed truths.

Truths come from the simulator's DOP853 rigid-body integrator (synthetic_flight), the closed-form
axisymmetric rotor (test_dynamics) and dense linear algebra; never from the smoother itself.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from spin_att_nodes.attitude import lambda_, pattern, solver
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude import smoother as sm
from spin_att_nodes.constants import LAMBDA_L1_M

from . import synthetic_flight as sf
from .test_dynamics import J_AXI, _analytic_axisymmetric

# --- pattern --------------------------------------------------------------------------------


def _sphere_quadrature(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre in cos(theta) x uniform in phi: exact for polynomials of degree < 2n."""
    z, wz = np.polynomial.legendre.leggauss(n)
    phi = 2.0 * np.pi * np.arange(2 * n) / (2 * n)
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    s = np.sqrt(1.0 - zz**2)
    u = np.stack([s * np.cos(pp), s * np.sin(pp), zz], -1).reshape(-1, 3)
    w = (wz[:, None] * np.full(phi.size, 1.0 / (2 * n))[None, :]).reshape(-1) / 2.0  # mean over the sphere
    return u, w


def test_real_harmonics_are_4pi_orthonormal() -> None:
    u, w = _sphere_quadrature(12)
    y = pattern.real_harmonics(u, 6)
    assert y.shape[1] == pattern.n_coefficients(6) == 45
    gram = np.einsum("k,ki,kj->ij", w, y, y)
    np.testing.assert_allclose(gram, np.eye(45), atol=1e-12)


def test_degree_two_closed_forms() -> None:
    rng = np.random.default_rng(3)
    u = rng.standard_normal((50, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x, y, z = u.T
    s15 = math.sqrt(15.0)
    expected = np.stack([s15 * x * y, s15 * y * z, math.sqrt(5.0) / 2.0 * (3 * z**2 - 1), s15 * x * z,
                         s15 / 2.0 * (x**2 - y**2)], -1)
    np.testing.assert_allclose(pattern.real_harmonics(u, 2), expected, atol=1e-12)
    assert pattern.harmonic_names(2) == [f"pattern_l2_m{m}" for m in range(-2, 3)]


def test_pattern_rotation_gradient_is_the_central_difference_of_the_pattern() -> None:
    """pattern.pattern_rotation_gradient (analytic, from the Legendre recursion) against central
    differences of pattern.evaluate along small rotations ``u -> u + h u x e_i``, at degree 12
    (the shipped one), the poles included: to 1e-7 of the largest derivative (the differences'
    own error is ~h^2 |Y'''| / 6); Y and Y c are real_harmonics' own."""
    rng = np.random.default_rng(4)
    u = rng.standard_normal((300, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:2] = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    c = rng.standard_normal(pattern.n_coefficients(12))
    y, p, g = pattern.pattern_rotation_gradient(c, u, 12)
    np.testing.assert_array_equal(y, pattern.real_harmonics(u, 12))
    np.testing.assert_allclose(p, y @ c, rtol=1e-14, atol=0)
    h = 1e-5
    for i in range(3):
        t = np.cross(u, np.eye(3)[i])
        fd = (pattern.evaluate(c, u + h * t, 12) - pattern.evaluate(c, u - h * t, 12)) / (2 * h)
        np.testing.assert_allclose(g[:, i], fd, rtol=0, atol=1e-7 * np.abs(fd).max())


def _pattern_gradient_forward_differences(c: np.ndarray, u: np.ndarray, degree: int) -> tuple[np.ndarray, ...]:
    """The smoother's pattern derivative before the analytic one (issue 14): forward differences
    of step FD_STEP along ``u -> u + h u x e_i``."""
    y = pattern.real_harmonics(u, degree)
    p0 = y @ c
    d = np.stack([(pattern.evaluate(c, u + sm.FD_STEP * np.cross(u, e), degree) - p0) / sm.FD_STEP for e in np.eye(3)], 1)
    return y, p0, d


def test_analytic_pattern_gradient_moves_the_solution_by_the_forward_differences_error_only(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The documented tolerance of the analytic pattern gradient (issue 14): the converged
    solution with it and with the forward differences it replaced agree to the differences'
    error, which steers the steps and enters the covariance through the Jacobian: here (seen:
    2.1e-8 rad, 2.4e-10 rad/s, 1.1e-7 of the covariance, 4e-11 of the cost) attitude to 1e-7
    rad, rate to 1e-8 rad/s, the covariance to 1e-6 relative, the cost to 1e-9 (on the 60 s
    default flight: 5.8e-8 rad, 5.9e-8 rad/s, 1.2e-5 of the covariance, 4e-10 of the cost, the
    analytic gradient's cost the lower)."""
    rng = np.random.default_rng(22)
    coefs = 0.002 * rng.standard_normal(pattern.n_coefficients(6))
    fl = sf.make_flight(rng, duration_s=20.0, pattern_degree=6, pattern_coefficients_m=coefs, coning_rad=0.1)
    st = _settings(pattern_degree=6, pattern_sigma_m=0.01, pattern_consider_degree=8)
    new = sm.smooth(fl.data, fl.initial, st)
    monkeypatch.setattr(pattern, "pattern_rotation_gradient", _pattern_gradient_forward_differences)
    old = sm.smooth(fl.data, fl.initial, st)
    assert new.converged and old.converged
    assert np.abs(quat.attitude_error_body_rad(new.q, old.q)).max() < 1e-7
    assert np.abs(new.omega_rad_s - old.omega_rad_s).max() < 1e-8
    assert np.abs(new.covariance - old.covariance).max() < 1e-6 * np.abs(old.covariance).max()
    assert abs(new.cost / old.cost - 1.0) < 1e-9


def test_prior_spectrum_spreads_the_budget_equally_over_the_degrees() -> None:
    """The pattern's prior (pattern.coefficient_sigmas_m): the variances of all harmonics of
    degrees 2..top sum to the budget's square (its RMS over the sky, the harmonics being
    4-pi-orthonormal), each degree holds the same share, and the harmonics of one degree the
    same sigma; a lower estimated degree takes the first coefficients unchanged."""
    rms, top = 0.004, 12
    sig = pattern.coefficient_sigmas_m(rms, top, top)
    assert sig.size == pattern.n_coefficients(top)
    assert float(np.sum(sig**2)) == pytest.approx(rms**2, rel=1e-12)
    per_degree = [float(np.sum(pattern.coefficient_sigmas_m(rms, top, lv, min_degree=lv) ** 2)) for lv in range(2, top + 1)]
    np.testing.assert_allclose(per_degree, rms**2 / (top - 1), rtol=1e-12)
    np.testing.assert_array_equal(pattern.coefficient_sigmas_m(rms, top, 4), sig[: pattern.n_coefficients(4)])
    np.testing.assert_array_equal(pattern.coefficient_sigmas_m(rms, top, top, min_degree=5), sig[pattern.n_coefficients(4):])


# --- solver core ----------------------------------------------------------------------------


def test_sparse_and_dense_linear_algebra_agree() -> None:
    """One LM problem (a nonlinear fit) solved with a dense and a scipy.sparse Jacobian."""
    import scipy.sparse as sp

    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 3.0, 40)
    truth = np.array([1.3, -0.4, 2.1])
    y = truth[0] * np.exp(truth[1] * t) + np.sin(truth[2] * t) + 1e-3 * rng.standard_normal(t.size)

    def lin(x: np.ndarray, sparse: bool) -> solver.Linearization:
        f = x[0] * np.exp(x[1] * t) + np.sin(x[2] * t)
        j = np.stack([np.exp(x[1] * t), x[0] * t * np.exp(x[1] * t), t * np.cos(x[2] * t)], 1) / 1e-3
        return solver.Linearization((y - f) / 1e-3, sp.csr_matrix(j) if sparse else j)

    dense = solver.levenberg_marquardt(lambda x: lin(x, False), lambda x, d: x + d, np.array([1.0, 0.0, 2.0]))
    sparse = solver.levenberg_marquardt(lambda x: lin(x, True), lambda x, d: x + d, np.array([1.0, 0.0, 2.0]))
    assert dense.converged and sparse.converged
    np.testing.assert_allclose(sparse.x, dense.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dense.x, truth, atol=5e-3)
    n_d, _ = solver.normal_equations(dense.linearization)
    n_s, _ = solver.normal_equations(sparse.linearization)
    rhs = np.eye(3)
    np.testing.assert_allclose(solver.solve_normal(n_s, rhs), np.linalg.inv(np.asarray(n_d)), rtol=1e-10)


# --- smoother -------------------------------------------------------------------------------


def _settings(**kw: float) -> sm.SmootherSettings:
    return sm.SmootherSettings(inertia_kg_m2=sf.PRINCIPAL_KG_M2, **kw)  # type: ignore[arg-type]


def _errors(flight: sf.Flight, out: sm.StreamSamples) -> tuple[np.ndarray, np.ndarray]:
    q_t, w_t = flight.truth.state(out.t_gps_s - flight.data.t_ref_gps_s)
    return quat.attitude_error_body_rad(out.q, q_t), out.omega_rad_s - w_t


def test_noise_free_recovery_of_states_inertia_ratios_and_pattern() -> None:
    """Noise-free arcs (weighted as 0.3 mm) of a torque-free body whose transverse moments are
    3 % above the nominal ones and whose antennas add a known degree-2..3 pattern: every
    estimate lands on the truth, far inside its own sigma (the priors' pull, ~(sigma_post /
    sigma_prior)^2 of the offset, and the propagation's approximations are all that is left).

    Of the two ratios the mean transverse one sets the nutation frequency and is what the
    data decide; their difference (the asymmetry J_xx - J_yy) acts at second order in the
    coning and stays near its prior. The principal-axis misalignment is held (known) here: with
    it free, a constant body-frame attitude offset plus a misalignment is another torque-free
    motion, and the degree >= 2 harmonics' degree-1 part over the seen half sky trades against
    it (see test_misalignment_about_the_baseline_is_the_rate_floor)."""
    rng = np.random.default_rng(21)
    principal = sf.PRINCIPAL_KG_M2 * np.array([1.03, 1.03, 1.0])
    coefs = 0.001 * rng.standard_normal(pattern.n_coefficients(3))
    fl = sf.make_flight(rng, duration_s=40.0, noise=False, sigma_m=3e-4, principal_kg_m2=principal, pattern_degree=3,
                        pattern_coefficients_m=coefs, n_sats=9, coning_rad=0.1)
    # a wide prior (the spectrum of degrees 2..3 only, 11-13 mm per coefficient): no pull
    st = _settings(inertia_sigma_fraction=0.03, pattern_degree=3, pattern_sigma_m=0.04, pattern_consider_degree=3)
    sol = sm.smooth(fl.data, fl.initial, st)
    assert sol.converged and sol.excluded_arcs == 0
    # noise-free residuals shrink the a-posteriori variance factor J / dof: use the information's own sigmas
    unit = sol.cost / sol.dof
    rho, cov = sol.inertia_ratios()
    cov = cov / unit
    rho_true = principal[:2] / principal[2]
    mean, sig_mean = rho.mean(), 0.5 * math.sqrt(cov.sum())
    prior_sig_mean = 0.03 * rho_true.mean() * math.sqrt(1.5)  # (var_x + var_y + 2 cov) / 4 of the prior
    assert abs(mean - rho_true.mean()) < 0.05 * sig_mean, (mean, rho_true, sig_mean)
    assert sig_mean < 0.05 * prior_sig_mean  # the data, not the prior, decide it
    assert np.all(np.abs(rho - rho_true) < 3.0 * np.sqrt(np.diag(cov)))
    # The pattern over the part of the sky the arcs saw (the rest is the prior's); its mean
    # there is one with the line bias (degree 0), so the two are compared together.
    q_arc, _ = fl.truth.state(fl.data.t_rel_s)
    u_seen = quat.rotate_eci_to_body(q_arc, fl.data.los_eci)
    p_true = pattern.evaluate(coefs, u_seen, 3) + fl.line_bias_m
    p_est = pattern.evaluate(sol.pattern_coefficients_m, u_seen, sol.pattern_degree) + sol.line_bias_m[0]
    assert np.sqrt(np.mean((p_est - p_true) ** 2)) < 0.01 * np.std(p_true)
    np.testing.assert_array_equal(sol.arcs.integer, fl.integers)
    out = sm.sample(sol, fl.data.t_ref_gps_s + np.arange(0.5, 39.0, 0.05))
    e_att, e_w = _errors(fl, out)
    sig_att = np.sqrt(np.trace(out.covariance[:, :3, :3], axis1=1, axis2=2) / unit)
    assert np.max(np.linalg.norm(e_att, axis=1) / sig_att) < 0.05
    assert np.max(np.linalg.norm(e_att, axis=1)) < 3e-5
    assert np.max(np.linalg.norm(e_w, axis=1)) < 3e-5


def test_axisymmetric_rotor_nutation_in_closed_form() -> None:
    """Arcs from the closed-form axisymmetric torque-free motion (precession about H, body
    nutation at lambda = w_z (J_z - J_t) / J_t): the smoothed stream follows it everywhere,
    between the knots too, and its transverse rate turns at lambda."""
    rng = np.random.default_rng(8)
    q0 = quat.random_uniform(rng)
    w0 = np.array([0.05, -0.02, 1.9])
    t = np.repeat(0.011 + 0.5 * np.arange(60), 8) + rng.uniform(-0.005, 0.005, 480)
    los = rng.standard_normal((8, 3))
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    los_m = np.tile(los, (60, 1))
    q_t, _ = _analytic_axisymmetric(q0, w0, t)
    b = sf.BASELINE_BODY_M
    z = quat.rotate_eci_to_body(q_t, los_m) @ b + 0.02 + LAMBDA_L1_M * rng.integers(-20, 20, t.size)
    data = sm.SmootherData(
        t_ref_gps_s=0.0, t_rel_s=t, z_m=z, sigma_m=np.full(t.size, 0.003), los_eci=los_m,
        baseline_body_m=np.tile(b, (t.size, 1)), prn=np.tile(np.arange(1, 9), 60), arc_id=np.arange(t.size),
        wavelength_m=LAMBDA_L1_M, eci_epoch_gps_s=0.0,
    )
    t_i = np.arange(2.0, 30.0, 4.0)
    q_i, w_i = _analytic_axisymmetric(q0, w0, t_i)
    initial = [sm.InitialState(float(a), quat.multiply(qi, quat.from_rotation_vector(0.01 * rng.standard_normal(3))),
                               wi + 0.003 * rng.standard_normal(3)) for a, qi, wi in zip(t_i, q_i, w_i, strict=True)]
    sol = sm.smooth(data, initial, sm.SmootherSettings(inertia_kg_m2=J_AXI))
    assert sol.converged
    t_s = np.arange(0.2, 29.8, 0.05)
    out = sm.sample(sol, t_s)
    q_ref, w_ref = _analytic_axisymmetric(q0, w0, t_s)
    # within the solver's tolerance (a step of < 0.1 sigma left, sigma ~ 1e-3 rad here) and the
    # propagation's approximations
    assert np.max(np.linalg.norm(quat.attitude_error_body_rad(out.q, q_ref), axis=1)) < 5e-5
    assert np.max(np.linalg.norm(out.omega_rad_s - w_ref, axis=1)) < 5e-5
    lam = w0[2] * (J_AXI[2, 2] - J_AXI[0, 0]) / J_AXI[0, 0]
    turn = np.unwrap(np.angle(out.omega_rad_s[:, 0] + 1j * out.omega_rad_s[:, 1]))
    assert abs(np.polyfit(t_s, turn, 1)[0] - lam) < 1e-5 * abs(lam)


def test_outlier_arcs_are_excluded_and_counted() -> None:
    rng = np.random.default_rng(4)
    fl = sf.make_flight(rng, duration_s=30.0)
    bad = rng.choice(fl.data.n_arcs, 6, replace=False)
    z = fl.data.z_m.copy()
    z[bad] += rng.choice([-1.0, 1.0], 6) * 0.04  # 13 sigma, far from a whole cycle
    sol = sm.smooth(replace(fl.data, z_m=z), fl.initial, _settings())
    assert set(bad) <= set(np.flatnonzero(sol.arcs.excluded))
    assert sol.excluded_arcs == np.count_nonzero(sol.arcs.excluded) <= 6 + 2
    clean = sm.smooth(fl.data, fl.initial, _settings())
    assert clean.excluded_arcs <= 2
    assert sol.converged and clean.converged  # the re-solve without the excluded arcs too
    e_bad = _errors(fl, sm.sample(sol, clean.knot_t_gps_s))[0]
    e_clean = _errors(fl, sm.sample(clean, clean.knot_t_gps_s))[0]
    assert np.sqrt(np.mean(e_bad**2)) < 1.2 * np.sqrt(np.mean(e_clean**2))


def test_arc_quality_is_lambdas_scalar_figures() -> None:
    rng = np.random.default_rng(6)
    fl = sf.make_flight(rng, duration_s=12.0)
    sol = sm.smooth(fl.data, fl.initial, _settings())
    sigma = fl.data.sigma_m
    for i in rng.choice(fl.data.n_arcs, 5, replace=False):
        a_hat = sol.arcs.residual_m[i] / LAMBDA_L1_M + 7.0  # any integer offset
        lam = lambda_.solve(np.array([a_hat]), np.array([[(sigma[i] / LAMBDA_L1_M) ** 2]]))
        assert lam.best[0] == 7
        assert sol.arcs.ratio[i] == pytest.approx(lam.ratio, rel=1e-9)
        assert sol.arcs.success_rate[i] == pytest.approx(lam.success_rate, rel=1e-12)


def test_covariance_blocks_are_the_dense_inverse_information() -> None:
    """The chunked sparse selected inverse equals the dense inverse of the same information."""
    rng = np.random.default_rng(9)
    fl = sf.make_flight(rng, duration_s=16.0)
    st = _settings(inertia_sigma_fraction=0.03, principal_axis_sigma_rad=0.005, pattern_degree=2,
                   pattern_sigma_m=0.004, covariance_chunk_knots=3)
    sol = sm.smooth(fl.data, fl.initial, st)
    prob = sm._Problem(fl.data, st, sm._knot_times(fl.data, st))
    prob.used = ~sol.arcs.excluded
    x = sm._State(sol.q, sol.omega_rad_s, sol.line_bias_m, sm._InertiaFrame.of(st.inertia_kg_m2).params_of(sol.inertia_kg_m2),
                  sol.pattern_coefficients_m, sol.global_values[5:8])
    prob.set_process_noise(x, sol.acceleration_psd_rad2_s3)
    lin = prob.linearize(x)
    jd = lin.jacobian.toarray()
    p_dense = np.linalg.inv(jd.T @ jd) * (sol.cost / sol.dof)  # white weights: J / dof either way
    for k in range(sol.knot_t_gps_s.size):
        blk = p_dense[7 * k : 7 * k + 6, 7 * k : 7 * k + 6]
        # (the information's condition number is ~1e12: stiff defects next to weak globals)
        np.testing.assert_allclose(sol.covariance[k], blk, rtol=1e-4, atol=1e-4 * np.abs(blk).max())
    g0 = 7 * sol.knot_t_gps_s.size
    g_dense = p_dense[g0 : g0 + 5, g0 : g0 + 5]
    np.testing.assert_allclose(sol.global_covariance[:5, :5], g_dense, rtol=1e-4, atol=1e-4 * np.abs(g_dense).max())


def test_cramer_rao_bound_is_the_inverse_information_at_the_truth() -> None:
    """CRB from the smoother equals the inverse of J^T J with J from finite differences of the
    residuals at the truth (not the smoother's analytic Jacobian)."""
    rng = np.random.default_rng(10)
    fl = sf.make_flight(rng, duration_s=10.0, dissipation_kg_m2_s=0.01)
    st = _settings(dissipation_coefficient_kg_m2_s=0.01, inertia_sigma_fraction=0.03)
    crb = sm.cramer_rao_bound(fl.data, st, fl.data.t_ref_gps_s + fl.t_truth_s, fl.q_truth, fl.omega_truth, fl.line_bias_m,
                              inertia_kg_m2=fl.inertia_body_kg_m2)
    prob = sm._Problem(fl.data, st, sm._knot_times(fl.data, st))
    x = sm._State(crb.q, crb.omega_rad_s, crb.line_bias_m, prob.frame.params_of(crb.inertia_kg_m2), crb.pattern_coefficients_m, np.zeros(3))
    prob.set_process_noise(x, crb.acceleration_psd_rad2_s3)
    r0 = prob.linearize(x).residual
    n = prob.n_unknowns
    jac = np.zeros((r0.size, n))
    for c in range(n):
        h = 1e-7 if c % 7 != 6 else 1e-6
        dx = np.zeros(n)
        dx[c] = h
        rp = prob.linearize(prob.retract(x, dx)).residual
        dx[c] = -h
        rm = prob.linearize(prob.retract(x, dx)).residual
        jac[:, c] = -(rp - rm) / (2 * h)
    p = np.linalg.inv(jac.T @ jac)
    for k in range(crb.knot_t_gps_s.size):
        blk = p[7 * k : 7 * k + 6, 7 * k : 7 * k + 6]
        np.testing.assert_allclose(crb.covariance[k], blk, rtol=5e-3, atol=5e-3 * np.abs(blk).max())
    # and the bound at a knot is what sample() reports there
    out = sm.sample(crb, crb.knot_t_gps_s[1:2])
    np.testing.assert_allclose(out.covariance[0], crb.covariance[1], rtol=1e-6, atol=1e-14)


def test_bad_input_is_one_clear_error() -> None:
    rng = np.random.default_rng(1)
    fl = sf.make_flight(rng, duration_s=6.0)
    with pytest.raises(sm.SmootherError, match="initial"):
        sm.smooth(fl.data, [], _settings())
    with pytest.raises(sm.SmootherError, match="shapes"):
        replace(fl.data, z_m=fl.data.z_m[:-1])
    with pytest.raises(sm.SmootherError, match="sigma"):
        replace(fl.data, sigma_m=np.zeros_like(fl.data.sigma_m))
    with pytest.raises(sm.SmootherError, match="knot_spacing_s"):
        _settings(knot_spacing_s=0.0)


def test_misalignment_about_the_baseline_is_the_rate_floor() -> None:
    """With one baseline (body x) a rotation of the body about it is seen only through the
    dynamics, so a principal-axis misalignment about x (prior sigma a) is not observable: the
    bound on the body-frame transverse rate is then ~ omega_z a (the spin axis tilts by a in the
    body frame), far above the bound with the axes known. About y the data inform it."""
    rng = np.random.default_rng(12)
    fl = sf.make_flight(rng, duration_s=30.0)
    a = 0.005
    args = (fl.data.t_ref_gps_s + fl.t_truth_s, fl.q_truth, fl.omega_truth, fl.line_bias_m)
    known = sm.cramer_rao_bound(fl.data, _settings(), *args)
    free = sm.cramer_rao_bound(fl.data, _settings(principal_axis_sigma_rad=a), *args)
    w_z = float(np.mean(fl.omega_truth[:, 2]))
    sig_wy_known = np.sqrt(np.median(known.covariance[:, 4, 4]))
    sig_wy_free = np.sqrt(np.median(free.covariance[:, 4, 4]))
    assert sig_wy_free > 0.8 * w_z * a > 5.0 * sig_wy_known
    i_x, i_y = free.global_names.index("axis_misalignment_x_rad"), free.global_names.index("axis_misalignment_y_rad")
    sig = np.sqrt(np.diag(free.global_covariance))
    assert sig[i_x] > 0.95 * a  # the prior's, nothing learnt
    assert sig[i_y] < 0.8 * a  # the data inform it


def test_consider_covariance_covers_an_injected_pattern_above_the_estimated_degrees() -> None:
    """A differential pattern of degrees 3..6 (one draw of coefficients of 1-sigma ``sigma_p``,
    the share of degrees 3..6 of a spectrum of RMS ``s`` over degrees 2..6, equal per degree:
    4 mm RMS over the sky) on noise-free arcs, while the smoother estimates degree 2 only and
    considers 3..6 at ``sigma_p``: the smoother's (nonlinear) error at every knot is
    ``sum_p (c_p / sigma_p) dx_p`` of its consider shifts to first order, so their outer-product
    sum is the covariance of that error over draws; and the solution's covariance is the
    formal one plus exactly that sum."""
    rng = np.random.default_rng(31)
    top = 6
    n_low, n_all = pattern.n_coefficients(2), pattern.n_coefficients(top)
    s_c = 0.004 * math.sqrt(5.0 / 4.0)
    sig_p = pattern.coefficient_sigmas_m(s_c, top, top, min_degree=3)
    coefs = np.zeros(n_all)
    coefs[n_low:] = sig_p * rng.standard_normal(n_all - n_low)
    fl = sf.make_flight(rng, duration_s=16.0, noise=False, sigma_m=0.003, pattern_degree=top, pattern_coefficients_m=coefs,
                        n_sats=9, coning_rad=0.1)
    base = _settings(pattern_degree=2, pattern_sigma_m=0.004, pattern_consider_degree=top)
    sol = sm.smooth(fl.data, fl.initial, replace(base, pattern_consider_sigma_m=s_c))
    sol_0 = sm.smooth(fl.data, fl.initial, replace(base, pattern_consider_sigma_m=0.0))
    assert sol.converged and sol.excluded_arcs == 0 and sol.cost == pytest.approx(sol_0.cost, rel=1e-9)
    assert sol.cost / sol.dof > 1.0  # so both carry the same factor J / dof (white rule or max(1, .))
    st = replace(base, pattern_consider_sigma_m=s_c)
    prob = sm._Problem(fl.data, st, sm._knot_times(fl.data, st))
    x = sm._State(sol.q, sol.omega_rad_s, sol.line_bias_m, prob.frame.params_of(sol.inertia_kg_m2), sol.pattern_coefficients_m,
                  np.zeros(3))
    prob.set_process_noise(x, sol.acceleration_psd_rad2_s3)
    lin, ev = prob.evaluate(x)
    lu = solver.Arrowhead.factor(solver.normal_equations(lin)[0], prob.col_globals, sm.KNOT_BANDWIDTH)
    dx = sm._consider_shifts(prob, lin, lu, ev)  # (P, n): one per harmonic of degrees 3..6
    assert dx.shape[0] == n_all - n_low
    dx_k = dx[:, : prob.col_globals].reshape(dx.shape[0], prob.n_knots, sm.N_KNOT)[:, :, :6]
    # the covariance is the formal one (same solution, same factor) plus the consider sum
    np.testing.assert_allclose(sol.covariance - sol_0.covariance, np.einsum("pki,pkj->kij", dx_k, dx_k),
                               rtol=1e-6, atol=1e-9 * np.abs(sol.covariance).max())
    # the actual error at the knots (nonlinear solve) against the linear prediction
    q_t, w_t = fl.truth.state(sol.knot_t_gps_s - fl.data.t_ref_gps_s)
    err = np.concatenate([quat.attitude_error_body_rad(sol.q, q_t), sol.omega_rad_s - w_t], 1)
    pred = np.einsum("p,pki->ki", coefs[n_low:] / sig_p, dx_k)
    assert np.sqrt(np.mean(np.sum(err[:, :3] ** 2, 1))) > 1e-4  # the pattern moves the attitude: not a vacuous check
    np.testing.assert_allclose(err, pred, atol=0.05 * np.abs(pred).max())
    # and the consider part dominates what the formal covariance alone would claim
    nees_formal = np.einsum("ki,kij,kj->k", err, np.linalg.inv(sol_0.covariance), err).mean() / 6.0
    nees = np.einsum("ki,kij,kj->k", err, np.linalg.inv(sol.covariance), err).mean() / 6.0
    assert nees < 2.0 < nees_formal, (nees, nees_formal)


def test_variance_factor_deflates_only_white_weights() -> None:
    """Noise-free arcs (J / dof ~ 0): with the tracker's white sigmas alone the covariance is
    scaled by J / dof (the residuals' estimate of the unit variance); with any model-error budget
    (here a negligible 1 nm, same weights) it is never scaled below the formal inverse
    information, as the batch's ``max(1, J / dof)``."""
    rng = np.random.default_rng(33)
    fl = sf.make_flight(rng, duration_s=16.0, noise=False, n_sats=9, coning_rad=0.1)
    st = _settings(inertia_sigma_fraction=0.03, pattern_degree=2, pattern_sigma_m=0.004)
    white = sm.smooth(fl.data, fl.initial, st)
    budget = sm.smooth(fl.data, fl.initial, replace(st, phase_model_sigma_m=1e-9, pattern_consider_sigma_m=0.0))
    unit = white.cost / white.dof
    assert unit < 0.1
    np.testing.assert_allclose(budget.covariance, white.covariance / unit, rtol=1e-3, atol=1e-6 * np.abs(budget.covariance).max())


def test_jacobian_is_the_residuals_derivative_with_dissipation_and_dynamics_globals() -> None:
    """The analytic Jacobian against central differences of the residual, block by block
    (measurements, continuity defects x attitude, rate, dynamics globals), at a start like the
    batches' (the stiff defects of the final process noise), with the dissipation torque and
    every global estimated. The Gauss-Newton steps converge only as far as these agree: with the
    dissipation to first order and trapezoid sensitivities the rate and dynamics blocks were
    1e-3..2e-2 off and the 300 s flight did not converge in 30 iterations."""
    rng = np.random.default_rng(10)
    fl = sf.make_flight(rng, duration_s=12.0, dissipation_kg_m2_s=0.01, coning_rad=0.1)
    st = _settings(dissipation_coefficient_kg_m2_s=0.01, inertia_sigma_fraction=0.03, principal_axis_sigma_rad=0.005,
                   pattern_degree=2, pattern_sigma_m=0.004, baseline_sigma_m=0.002)
    prob = sm._Problem(fl.data, st, sm._knot_times(fl.data, st))
    x = sm._initial_state(prob, fl.initial)
    prob.set_process_noise(x, 1e-12)
    lin = prob.linearize(x)
    ja = lin.jacobian.toarray()
    n = prob.n_unknowns
    jn = np.zeros_like(ja)
    for c in range(n):
        h = 1e-7 if c < prob.col_globals and c % 7 != 6 else 1e-6
        dx = np.zeros(n)
        dx[c] = h
        rp = prob.linearize(prob.retract(x, dx)).residual
        dx[c] = -h
        jn[:, c] = -(rp - prob.linearize(prob.retract(x, dx)).residual) / (2 * h)
    m, nk = int(prob.used.sum()), prob.n_knots
    rows = {"measurements": slice(0, m), "defects": slice(m, m + 6 * (nk - 1))}
    cols = {"attitude": [7 * k + i for k in range(nk) for i in range(3)],
            "rate": [7 * k + 3 + i for k in range(nk) for i in range(3)],
            "dynamics": list(range(prob.col_globals, prob.col_globals + prob.dyn_est.size))}
    for rn, rs in rows.items():
        for cn, cs in cols.items():
            a, b = ja[rs][:, cs], jn[rs][:, cs]
            assert np.abs(a - b).max() < 3e-4 * np.abs(b).max(), (rn, cn, np.abs(a - b).max() / np.abs(b).max())


def test_block_assembled_normal_equations_are_j_transpose_j() -> None:
    """The smoother sums its normal equations block by block (Arrowhead.assemble), never from
    the sparse J: they equal the dense J^T J and J^T r of the same rows, with every global
    estimated, an excluded arc and the dissipation on."""
    rng = np.random.default_rng(10)
    fl = sf.make_flight(rng, duration_s=12.0, dissipation_kg_m2_s=0.01, coning_rad=0.1)
    st = _settings(dissipation_coefficient_kg_m2_s=0.01, inertia_sigma_fraction=0.03, principal_axis_sigma_rad=0.005,
                   pattern_degree=2, pattern_sigma_m=0.004, baseline_sigma_m=0.002)
    prob = sm._Problem(fl.data, st, sm._knot_times(fl.data, st))
    prob.used[3] = False
    x = sm._initial_state(prob, fl.initial)
    prob.set_process_noise(x, 1e-9)
    lin = prob.linearize(x)
    assert lin.normal is not None
    j = lin.jacobian.toarray()
    n_mat, grad = lin.normal
    np.testing.assert_allclose(n_mat.toarray(), j.T @ j, rtol=0, atol=1e-13 * np.abs(j.T @ j).max())
    np.testing.assert_allclose(grad, j.T @ lin.residual, rtol=0, atol=1e-13 * np.abs(j.T @ lin.residual).max())


def test_undetermined_attitude_is_one_clear_error_never_a_linalg_crash() -> None:
    """An information matrix that is not positive definite (or numerically singular) is one
    SmootherError naming the unknown, never numpy's LinAlgError: a zero baseline leaves the
    attitude unobserved. Seed 32's flight (one satellite in view, where a LinAlgError was once
    seen) either solves with a positive-definite covariance or says why."""
    rng = np.random.default_rng(1)
    fl = sf.make_flight(rng, duration_s=12.0)
    blind = replace(fl.data, baseline_body_m=np.zeros_like(fl.data.baseline_body_m))
    with pytest.raises(sm.SmootherError, match=r"^smoother: the normal equations are not positive definite at knot \d+ "):
        sm.smooth(blind, fl.initial, _settings())
    truth = (fl.data.t_ref_gps_s + fl.t_truth_s, fl.q_truth, fl.omega_truth, fl.line_bias_m)
    with pytest.raises(sm.SmootherError, match="not positive definite"):
        sm.cramer_rao_bound(blind, _settings(), *truth)
    rng = np.random.default_rng(32)
    one = sf.make_flight(rng, duration_s=30.0)
    assert np.unique(one.data.prn).size == 1
    try:
        sol = sm.smooth(one.data, one.initial, _settings())
    except sm.SmootherError as exc:
        assert str(exc).startswith("smoother: ") and "\n" not in str(exc)
    else:
        assert np.all(np.linalg.eigvalsh(sol.covariance) > 0.0)


def test_arrowhead_names_the_pivot_that_fails() -> None:
    """Arrowhead.factor: an indefinite or rank-deficient N is a NotPositiveDefiniteError at the
    first unknown whose pivot fails (band or border), a positive-definite one solves as dense."""
    rng = np.random.default_rng(2)
    a = rng.standard_normal((40, 12))
    n_mat = a.T @ a
    lu = solver.Arrowhead.factor(n_mat, 9, 8)
    np.testing.assert_allclose(lu.solve(np.eye(12)), np.linalg.inv(n_mat), rtol=1e-9, atol=1e-12)
    bad = n_mat.copy()
    bad[4, :], bad[:, 4] = 0.0, 0.0  # unknown 4 (in the band) has no information
    with pytest.raises(solver.NotPositiveDefiniteError, match="unknown 4 ") as exc:
        solver.Arrowhead.factor(bad, 9, 8)
    assert exc.value.unknown == 4
    dup = n_mat.copy()
    dup[:, 11], dup[11, :] = dup[:, 10], dup[10, :]  # border unknowns 10 and 11 the same column of J
    dup[11, 11] = dup[10, 10]
    with pytest.raises(solver.NotPositiveDefiniteError, match="Schur complement"):
        solver.Arrowhead.factor(dup, 9, 8)
