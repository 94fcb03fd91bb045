"""Magnetometer + HCI models and estimator: Jacobians, two-sided propagation, exact recovery,
bad input (missing and spurious HCI pulses, magnetometer dropout), and the joint GPS batch."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from spin_att_nodes.attitude import dynamics
from spin_att_nodes.attitude import mag_hci as mh
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude.batch import EstimatorSettings, solve_batch
from spin_att_nodes.earth.horizon import limb_function_rad
from spin_att_nodes.sim.rigid_body import RigidBodyTruth

from .synthetic import make_batch

INERTIA = np.diag([5.2, 5.0, 1.1])
SPIN_PERIOD_S = 1.0 / 0.3
# A rocket 300 km over Alaska (eci), its field pointing mostly down, an HCI 15 deg below the spin
# plane and the spin axis 15 deg from the zenith: the boresight's nadir angle sweeps 60..90 deg
# across the Earth's 73 deg angular radius, two limb crossings per spin.
R_ECI_M = 6.66e6 * np.array([0.38, -0.24, 0.893]) / np.linalg.norm([0.38, -0.24, 0.893])
B_ECI_T = 4.9e-5 * (-0.96 * R_ECI_M / np.linalg.norm(R_ECI_M) + 0.28 * np.array([0.0, 0.0, 1.0]))
BORESIGHT = np.array([np.cos(np.radians(15.0)), 0.0, -np.sin(np.radians(15.0))])
HORIZON_M = 40e3
HALF_S = 3.0


def _truth(seed: int) -> tuple[RigidBodyTruth, np.ndarray, np.ndarray]:
    """Torque-free truth from scipy's integrator (not the estimator's RK4), spin axis near zenith."""
    rng = np.random.default_rng(seed)
    up = R_ECI_M / np.linalg.norm(R_ECI_M)
    direction = np.cross(up, rng.standard_normal(3))
    tilt = quat.from_rotation_vector(np.radians(15.0) * direction / np.linalg.norm(direction))
    z_body = quat.rotate_body_to_eci(tilt, up)
    x0 = np.cross(z_body, [1.0, 0.0, 0.0])
    x0 /= np.linalg.norm(x0)
    q_align = quat.normalize(_dcm_to_quat(np.stack([x0, np.cross(z_body, x0), z_body], 1)))
    q0 = quat.multiply(q_align, quat.from_rotation_vector(np.array([0.0, 0.0, rng.uniform(0, 2 * np.pi)])))
    w_spin = 2 * np.pi / SPIN_PERIOD_S * (1 + 0.03 * rng.standard_normal())
    w0 = np.array([0.02 * rng.standard_normal(), 0.02 * rng.standard_normal(), w_spin])
    # RigidBodyTruth(t_from, t_to, q, omega) starts from (q, omega) at t_from
    q_m, w_m = RigidBodyTruth(0.0, -HALF_S, q0, w0, np.diag(INERTIA), 0.0).state(np.array([-HALF_S]))
    return RigidBodyTruth(-HALF_S, HALF_S, q_m[0], w_m[0], np.diag(INERTIA), 0.0), q0, w0


def _dcm_to_quat(r: np.ndarray) -> np.ndarray:
    """Quaternion [x, y, z, w] of the rotation matrix r (body -> eci), Shepperd's method."""
    w = 0.5 * np.sqrt(max(1.0 + np.trace(r), 1e-12))
    return np.array([(r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w), w])


def _limb(body: RigidBodyTruth, t: np.ndarray) -> np.ndarray:
    q, _ = body.state(np.atleast_1d(t))
    u = quat.rotate_body_to_eci(q, BORESIGHT / np.linalg.norm(BORESIGHT))
    return limb_function_rad(u, np.broadcast_to(R_ECI_M, u.shape), HORIZON_M)


def _models(
    body: RigidBodyTruth, bias_t: np.ndarray, noise_t: float = 5e-8, bias_sigma_t: float = 2e-7
) -> tuple[mh.MagModel, mh.HciModel]:
    """Exact magnetometer bins (0.1 s) and exact limb-crossing times of the truth; the sigmas
    only weight the rows."""
    t = np.arange(-HALF_S, HALF_S + 1e-9, 0.1)
    q, _ = body.state(t)
    b = quat.rotate_eci_to_body(q, np.broadcast_to(B_ECI_T, (t.size, 3))) + bias_t
    mag = mh.MagModel(t, b, np.tile(B_ECI_T, (t.size, 1)), np.full(t.size, noise_t), bias_sigma_t)
    grid = np.linspace(-HALF_S, HALF_S, 601)
    g = _limb(body, grid)
    idx = np.flatnonzero(np.signbit(g[:-1]) != np.signbit(g[1:]))
    t_c = np.array([brentq(lambda x: float(_limb(body, x)[0]), grid[i], grid[i + 1], xtol=1e-13) for i in idx])
    edge = np.where(g[idx] > 0, mh.EDGE_SPACE_TO_EARTH, mh.EDGE_EARTH_TO_SPACE)
    hci = mh.HciModel(t_c, np.tile(BORESIGHT / np.linalg.norm(BORESIGHT), (t_c.size, 1)), np.tile(R_ECI_M, (t_c.size, 1)),
                      edge.astype(np.int64), np.full(t_c.size, 1e-3), HORIZON_M)
    return mag, hci


SETTINGS = mh.MagHciSettings(INERTIA, SPIN_PERIOD_S, max_step_s=0.02)


@pytest.mark.parametrize("seed", [1, 2])
def test_noise_free_recovery_of_the_exact_state(seed: int) -> None:
    body, q0, w0 = _truth(seed)
    bias = np.array([3e-8, -9e-8, 1.5e-7])
    mag, hci = _models(body, bias, bias_sigma_t=1e-3)  # a weak prior: no shrinkage of the exact bias
    assert hci.t_rel_s.size >= 3
    sol = mh.solve_mag_hci(mag, hci, SETTINGS, np.random.default_rng(seed))
    assert sol.converged, sol.status_reason
    assert np.linalg.norm(quat.attitude_error_body_rad(sol.q0, q0)) < 1e-6
    np.testing.assert_allclose(sol.omega0_rad_s, w0, atol=1e-6)
    np.testing.assert_allclose(sol.mag_bias_body_t, bias, atol=1e-11)
    assert sol.cost < 1e-6
    assert sol.crossings_rejected == 0


def test_whitened_jacobians_match_finite_differences() -> None:
    body, q0, w0 = _truth(3)
    mag, hci = _models(body, np.zeros(3))
    x_q = quat.multiply(q0, quat.from_rotation_vector(np.array([0.01, -0.02, 0.03])))[None]
    x_w = (w0 + np.array([0.002, -0.001, 0.01]))[None]
    for model in (mag, hci):
        t_u, idx = np.unique(model.t_rel_s, return_inverse=True)

        def res(dx: np.ndarray) -> np.ndarray:
            q = quat.multiply(x_q, quat.from_rotation_vector(dx[:3][None]))
            prop = mh.propagate_two_sided(x_w + dx[3:], t_u, INERTIA, 0.02)  # noqa: B023 (called in this iteration)
            return model.whitened(q, prop, idx)[0][0]  # noqa: B023 (called in this iteration)

        prop0 = mh.propagate_two_sided(x_w, t_u, INERTIA, 0.02)
        _, j = model.whitened(x_q, prop0, idx)
        num = np.stack([-(res(e * 1e-7) - res(-e * 1e-7)) / 2e-7 for e in np.eye(6)], axis=-1)
        if model is hci:
            # Gauss-Newton: the time conversion 1/|g_dot| is held at the linearisation point
            g_dot = hci.limb(x_q, prop0, idx)[2][0]
            num = np.stack([(_g(hci, x_q, x_w, t_u, idx, e * 1e-7) - _g(hci, x_q, x_w, t_u, idx, -e * 1e-7)) / 2e-7
                            for e in np.eye(6)], axis=-1) / (hci.timing_sigma_s * np.abs(g_dot))[:, None]
        assert np.abs(j[0] - num).max() < 1e-5 * np.abs(num).max()


@pytest.mark.parametrize("bias_sigma_t", [0.0, 2e-7])
def test_the_residual_only_path_gives_the_whitened_residual_bit_for_bit(bias_sigma_t: float) -> None:
    """Issue 14: the screening, outlier scores and consider terms use ``residual`` (no Jacobian);
    it must be exactly ``whitened``'s residual, for many candidates sharing one propagation."""
    body, _, w0 = _truth(4)
    mag, hci = _models(body, np.array([3e-8, -9e-8, 1.5e-7]), bias_sigma_t=bias_sigma_t)
    q = quat.random_uniform(np.random.default_rng(4), 64)
    stack = mh._Stack([mag, hci], SETTINGS)
    prop = stack.propagate(w0[None])
    for model, idx in zip((mag, hci), stack.index, strict=True):
        assert np.array_equal(model.residual(q, prop, idx), model.whitened(q, prop, idx)[0])
    assert np.array_equal(stack.residual(q, prop), stack.evaluate(q, prop)[0])


def _g(hci: mh.HciModel, q: np.ndarray, w: np.ndarray, t_u: np.ndarray, idx: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """The limb function g at the perturbed state (for central differences)."""
    prop = mh.propagate_two_sided(w + dx[3:], t_u, INERTIA, 0.02)
    return hci.limb(quat.multiply(q, quat.from_rotation_vector(dx[:3][None])), prop, idx)[0][0]


def test_two_sided_propagation_matches_the_truth_on_both_sides() -> None:
    body, q0, w0 = _truth(4)
    t = np.array([-3.0, -1.3, 0.0, 0.7, 3.0])
    prop = mh.propagate_two_sided(w0[None], t, INERTIA, 0.01)
    q_true, w_true = body.state(t)
    err = quat.attitude_error_body_rad(dynamics.attitude(q0[None], prop)[0], q_true)
    assert np.abs(err).max() < 1e-6
    np.testing.assert_allclose(prop.omega_rad_s[0], w_true, atol=1e-7)
    # sensitivity to omega0 on the backward side, by central differences
    dw = 1e-6
    p_hi = mh.propagate_two_sided((w0 + np.array([0.0, 0.0, dw]))[None], t, INERTIA, 0.01)
    p_lo = mh.propagate_two_sided((w0 - np.array([0.0, 0.0, dw]))[None], t, INERTIA, 0.01)
    dtheta = quat.attitude_error_body_rad(dynamics.attitude(q0[None], p_hi)[0], dynamics.attitude(q0[None], p_lo)[0]) / (2 * dw)
    np.testing.assert_allclose(prop.phi_theta_omega[0, :, :, 2], dtheta, atol=1e-5)


def test_spurious_pulse_is_rejected() -> None:
    body, q0, _ = _truth(1)
    mag, hci = _models(body, np.zeros(3))
    t_bad = 0.5 * (hci.t_rel_s[0] + hci.t_rel_s[1])  # a pulse half-way between two true crossings
    order = np.argsort(np.append(hci.t_rel_s, t_bad))
    noisy = mh.HciModel(np.append(hci.t_rel_s, t_bad)[order], np.vstack([hci.boresight_body, BORESIGHT / np.linalg.norm(BORESIGHT)])[order],
                        np.vstack([hci.position_eci_m, R_ECI_M])[order], np.append(hci.edge, 0)[order],
                        np.append(hci.timing_sigma_s, 1e-3)[order], HORIZON_M)
    sol = mh.solve_mag_hci(mag, noisy, SETTINGS, np.random.default_rng(0))
    assert sol.crossings_rejected == 1
    assert sol.crossings_used == hci.t_rel_s.size
    assert sol.converged, sol.status_reason
    assert np.linalg.norm(quat.attitude_error_body_rad(sol.q0, q0)) < np.radians(0.05)


def test_missing_pulses_degrade_with_a_reason() -> None:
    body, _, _ = _truth(2)
    mag, hci = _models(body, np.zeros(3))
    one = hci.subset(np.arange(hci.t_rel_s.size) == 0)
    sol = mh.solve_mag_hci(mag, one, SETTINGS, np.random.default_rng(0))
    assert not sol.converged
    assert "1 HCI crossing(s) (< 2): the rotation about the field line is unobservable" in sol.status_reason
    assert np.all(np.isnan(sol.covariance))
    sol = mh.solve_mag_hci(mag, None, SETTINGS, np.random.default_rng(0))
    assert not sol.converged and sol.status_reason.startswith("0 HCI crossing(s)")
    with pytest.raises(mh.MagHciError, match="no magnetometer samples and no HCI crossings"):
        mh.solve_mag_hci(None, None, SETTINGS, np.random.default_rng(0))


def test_magnetometer_dropout_keeps_the_solution() -> None:
    body, q0, _ = _truth(1)
    mag, hci = _models(body, np.zeros(3))
    keep = (mag.t_rel_s < -1.0) | (mag.t_rel_s > 1.5)  # 2.5 s of the 6 s missing
    thin = mh.MagModel(mag.t_rel_s[keep], mag.field_body_t[keep], mag.field_eci_t[keep], mag.noise_sigma_t[keep], 2e-7)
    sol = mh.solve_mag_hci(thin, hci, SETTINGS, np.random.default_rng(0))
    assert sol.converged, sol.status_reason
    assert sol.num_measurements == 3 * int(keep.sum()) + 3 + hci.t_rel_s.size
    assert np.linalg.norm(quat.attitude_error_body_rad(sol.q0, q0)) < np.radians(0.05)


def test_bad_model_data_is_a_one_line_error() -> None:
    t = np.arange(3.0)
    with pytest.raises(mh.MagHciError, match="magnetometer data: non-finite field"):
        mh.MagModel(t, np.full((3, 3), np.nan), np.zeros((3, 3)), np.ones(3), 0.0)
    with pytest.raises(mh.MagHciError, match="HCI data: non-finite position or non-positive timing sigma"):
        mh.HciModel(t, np.ones((3, 3)), np.ones((3, 3)), np.zeros(3, dtype=np.int64), np.zeros(3), 0.0)


def test_joint_gps_batch_recovers_the_exact_state_and_tightens_the_covariance() -> None:
    """The GPS batch with the magnetometer + HCI rows as extra models (epoch at the window start)."""
    rng = np.random.default_rng(11)
    body, _, _ = _truth(5)
    q_start, w_start = body.state(np.array([-HALF_S]))
    mag, hci = _models(body, np.array([5e-8, 2e-8, -1e-7]), noise_t=2e-8)
    shift = lambda m, **kw: type(m)(**{**m.__dict__, "t_rel_s": m.t_rel_s + HALF_S, **kw})
    mag0, hci0 = shift(mag), shift(hci)
    settings = EstimatorSettings(INERTIA, SPIN_PERIOD_S, max_step_s=0.02)
    data, _ = _phases(rng, q_start[0], w_start[0])
    gps = solve_batch(data, settings, np.random.default_rng(1))
    joint = solve_batch(data, settings, np.random.default_rng(1), extra_models=(mag0, hci0))
    for sol in (gps, joint):
        assert sol.converged, sol.status_reason
        assert np.linalg.norm(quat.attitude_error_body_rad(sol.q0, q_start[0])) < 1e-5
        np.testing.assert_allclose(sol.omega0_rad_s, w_start[0], atol=1e-5)
    assert np.all(np.diag(joint.covariance) < np.diag(gps.covariance))
    assert joint.chi2_threshold > gps.chi2_threshold  # the extra rows add degrees of freedom


def _phases(rng: np.random.Generator, q0: np.ndarray, w0: np.ndarray):  # type: ignore[no-untyped-def]
    """Noise-free Eq. (9) phases of the shared truth, generated with this test's inertia."""
    from . import synthetic
    saved = synthetic.INERTIA
    synthetic.INERTIA = INERTIA
    try:
        return make_batch(rng, q0, w0, noise=False)
    finally:
        synthetic.INERTIA = saved


def test_horizon_variation_consider_terms_cover_a_horizon_that_varies_with_azimuth() -> None:
    """The truth's horizon is 40 km + a cos(az) at each crossing's azimuth ``az`` (computed here by
    hand): the estimate's error is, to first order, the consider shift of that term at 1-sigma
    ``a``, so it lies in the span of what the term adds to the covariance, at ~1 sigma there."""
    body, q0, w0 = _truth(4)
    a_m = 3500.0
    up = R_ECI_M / np.linalg.norm(R_ECI_M)
    east = np.cross([0.0, 0.0, 1.0], up)
    east /= np.linalg.norm(east)
    north = np.cross(up, east)

    def limb_varying(t: np.ndarray) -> np.ndarray:
        q, _ = body.state(np.atleast_1d(t))
        u = quat.rotate_body_to_eci(q, BORESIGHT / np.linalg.norm(BORESIGHT))
        az = np.arctan2(u @ east, u @ north)
        return limb_function_rad(u, np.broadcast_to(R_ECI_M, u.shape), HORIZON_M + a_m * np.cos(az))

    mag, hci = _models(body, np.zeros(3), noise_t=2e-8)
    grid = np.linspace(-HALF_S, HALF_S, 601)
    g = limb_varying(grid)
    idx = np.flatnonzero(np.signbit(g[:-1]) != np.signbit(g[1:]))
    t_c = np.array([brentq(lambda x: float(limb_varying(x)[0]), grid[i], grid[i + 1], xtol=1e-13) for i in idx])
    assert t_c.size == hci.t_rel_s.size >= 3
    hci = mh.HciModel(t_c, hci.boresight_body, hci.position_eci_m, hci.edge, hci.timing_sigma_s, HORIZON_M)
    sols = {}
    for sigma in (0.0, a_m):
        settings = mh.MagHciSettings(INERTIA, SPIN_PERIOD_S, max_step_s=0.02, consider=mh.ConsiderSigmas(hci_horizon_variation_m=sigma))
        sols[sigma] = mh.solve_mag_hci(mag, hci, settings, np.random.default_rng(2))
        assert sols[sigma].converged, sols[sigma].status_reason
    err = np.concatenate([quat.attitude_error_body_rad(sols[a_m].q0, q0), sols[a_m].omega0_rad_s - w0])
    added = sols[a_m].covariance - sols[0.0].covariance  # dx_cos dx_cos^T + dx_sin dx_sin^T
    span = np.linalg.svd(added)[0][:, :2]
    assert np.linalg.norm(quat.attitude_error_body_rad(sols[a_m].q0, q0)) > 1e-4  # the horizon moved the estimate
    assert np.linalg.norm(err - span @ (span.T @ err)) < 0.1 * np.linalg.norm(err)
    assert 0.7 < float(err @ np.linalg.pinv(added, rcond=1e-9) @ err) < 1.4
