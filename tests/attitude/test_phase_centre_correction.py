"""The antennas' ANTEX calibrations as a term of the batch's measurement model (issue 12).

The truth here is computed independently of the estimator's code: the patch formula of
``sim/pattern.py`` written out by hand on the body-frame line of sight, for two units that
differ as two real ones do. The estimator sees only the ANTEX file of that truth (5 deg grid,
0.01 mm), as a flight team with calibrated antennas would.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from spin_att_nodes.attitude import batch, dynamics, models
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.attitude import smoother as sm
from spin_att_nodes.constants import LAMBDA_L1_M
from spin_att_nodes.gnss.antex import SingleDiffPhaseCentre, read_entry, write_antex
from spin_att_nodes.pipeline.attitude import AttitudeConfig
from spin_att_nodes.pipeline.config import ConfigError, config_from_mapping
from spin_att_nodes.pipeline.smoother import SmootherConfig
from spin_att_nodes.sim.pattern import PatchPattern, pattern_grid

from . import synthetic as syn
from . import synthetic_flight as sf

# Two units of one patch type (PCO N, E, U; mean PCV at the horizon; each unit's own azimuth
# terms): the magnitudes of errors.phase_centre in mica_realistic, a few mm apart near the horizon.
UNITS = {
    "PATCH_A         NONE": (np.array([0.0012, -0.0009, 0.055]), -0.008, np.array([0.003, -0.004, 0.002, 0.0025])),
    "PATCH_B         NONE": (np.array([-0.0008, 0.0011, 0.057]), -0.008, np.array([-0.002, 0.003, -0.0035, 0.001])),
}


def _range_error_by_hand(unit: tuple[np.ndarray, float, np.ndarray], los_body: np.ndarray) -> np.ndarray:
    """``-PCO . e + PCV``, boresight +z: antenna N = body x, E = N x U = -body y, zenith = off-boresight."""
    pco, p_low, c = unit
    e = los_body / np.linalg.norm(los_body, axis=-1, keepdims=True)
    n, east, up = e[..., 0], -e[..., 1], e[..., 2]
    z2 = (np.degrees(np.arccos(up)) / 90.0) ** 2
    az = np.arctan2(east, n)
    pcv = z2 * (p_low + c[0] * np.cos(az) + c[1] * np.sin(az) + c[2] * np.cos(2 * az) + c[3] * np.sin(2 * az))
    return -(pco[0] * n + pco[1] * east + pco[2] * up) + pcv


@pytest.fixture()
def antex_file(tmp_path: Path) -> Path:
    path = tmp_path / "units.atx"
    write_antex(path, [pattern_grid(PatchPattern(*u), name) for name, u in UNITS.items()])
    return path


def _calibrated_batch(rng: np.random.Generator) -> tuple[batch.BatchData, np.ndarray, np.ndarray]:
    """12 bursts of 8 satellites within 75 deg of the boresight, the phases of the true
    antennas (noise-free); returns the data and the true (q0, omega0)."""
    q0, w0 = syn.true_state(rng)
    zen, az = np.radians(rng.uniform(15.0, 75.0, 8)), rng.uniform(0.0, 2 * np.pi, 8)
    los_body0 = np.stack([np.sin(zen) * np.cos(az), np.sin(zen) * np.sin(az), np.cos(zen)], -1)
    los = quat.rotate_body_to_eci(q0, los_body0)
    t = np.repeat(0.5 * np.arange(12) - 2.75, 8)
    los_m = np.tile(los, (12, 1))
    q_t = dynamics.attitude(q0, dynamics.propagate_two_sided(w0, t, syn.INERTIA, 0.01))
    e_body = quat.rotate_eci_to_body(q_t, los_m)
    names = list(UNITS)
    # phi = -(rho_ARP + dr) / lambda per antenna: the single difference loses dr_A - dr_B
    z = (e_body @ syn.BASELINE_BODY_M - (_range_error_by_hand(UNITS[names[0]], e_body)
                                         - _range_error_by_hand(UNITS[names[1]], e_body)) + 0.021)
    ints = rng.integers(-20, 20, t.size)
    data = batch.BatchData(
        t_rel_s=t, z_m=z + LAMBDA_L1_M * ints, sigma_m=np.full(t.size, 0.003), los_eci=los_m,
        baseline_body_m=np.tile(syn.BASELINE_BODY_M, (t.size, 1)), arc_index=np.arange(t.size), wavelength_m=LAMBDA_L1_M,
    )
    return data, q0, w0


def _solve(data: batch.BatchData, q0: np.ndarray, w0: np.ndarray, pc: SingleDiffPhaseCentre | None) -> np.ndarray:
    settings = batch.EstimatorSettings(inertia_kg_m2=syn.INERTIA, spin_period_s=syn.SPIN_PERIOD_S, max_step_s=0.02,
                                       screen_starts=256, max_restarts=8, phase_centre=pc)
    sol = batch.solve_batch(data, settings, np.random.default_rng(5), extra_starts=((q0, w0),))
    return np.concatenate([quat.attitude_error_body_rad(sol.q0, q0), sol.omega0_rad_s - w0])


@pytest.mark.parametrize("seed", [0, 1])
def test_with_the_true_antex_the_pattern_error_vanishes(antex_file: Path, seed: int) -> None:
    data, q0, w0 = _calibrated_batch(np.random.default_rng(seed))
    pc = SingleDiffPhaseCentre(read_entry(antex_file, "PATCH_A         NONE"), read_entry(antex_file, "PATCH_B         NONE"),
                               np.array([0.0, 0.0, 1.0]))
    err_uncal, err_cal = _solve(data, q0, w0, None), _solve(data, q0, w0, pc)
    att_uncal, att_cal = np.linalg.norm(err_uncal[:3]), np.linalg.norm(err_cal[:3])
    assert att_uncal > np.radians(0.2)  # mm of differential pattern on a 0.3 m baseline
    assert att_cal < 0.02 * att_uncal and att_cal < np.radians(0.005)  # what is left: the 5 deg grid, 0.01 mm
    assert np.linalg.norm(err_cal[3:]) < 0.02 * np.linalg.norm(err_uncal[3:])


def test_the_pattern_term_and_its_jacobian(antex_file: Path) -> None:
    rng = np.random.default_rng(3)
    data, q0, w0 = _calibrated_batch(rng)
    a, b = read_entry(antex_file, "PATCH_A         NONE"), read_entry(antex_file, "PATCH_B         NONE")
    prop = dynamics.propagate_two_sided(w0[None], np.unique(data.t_rel_s), syn.INERTIA, 0.01)
    idx = np.searchsorted(np.unique(data.t_rel_s), data.t_rel_s)
    shift = np.zeros(data.t_rel_s.size)

    def predict(q: np.ndarray, pc: SingleDiffPhaseCentre | None) -> tuple[np.ndarray, np.ndarray]:
        return models.predict_single_diff(q[None], prop, idx, shift, data.los_eci, data.baseline_body_m, pc)

    h0, _ = predict(q0, None)
    # one unit on both antennas: the pattern cancels in the single difference
    h_same, _ = predict(q0, SingleDiffPhaseCentre(a, a, np.array([0.0, 0.0, 1.0])))
    np.testing.assert_allclose(h_same, h0, atol=1e-12)
    pc = SingleDiffPhaseCentre(a, b, np.array([0.0, 0.0, 1.0]))
    h, jac = predict(q0, pc)
    assert 1e-3 < np.max(np.abs(h - h0)) < 2e-2
    # attitude columns of the Jacobian against central differences of h (body-frame turns at t0)
    step = 1e-6
    for k in range(3):
        dq = quat.from_rotation_vector(step * np.eye(3)[k])
        hp, _ = predict(quat.multiply(q0, dq), pc)
        hm, _ = predict(quat.multiply(q0, quat.conjugate(dq)), pc)
        np.testing.assert_allclose(jac[0, :, k], (hp - hm)[0] / (2 * step), atol=1e-6)


def test_the_smoother_applies_the_calibrations_as_the_batch(antex_file: Path) -> None:
    """The flight-long smoother on noise-free arcs of the true antennas (the same hand-written
    truth): with the ANTEX calibrations in its settings (the ``attitude_smoother`` section's
    ``antex_file_a``/``_b``, as the batch's) the attitude and rate land on the truth; without
    them the differential pattern turns the solution by a tenth of a degree or more."""
    rng = np.random.default_rng(23)
    fl = sf.make_flight(rng, duration_s=16.0, noise=False, sigma_m=0.003, n_sats=9, coning_rad=0.1)
    q_arc, _ = fl.truth.state(fl.data.t_rel_s)
    e_body = quat.rotate_eci_to_body(q_arc, fl.data.los_eci)
    names = list(UNITS)
    z = fl.data.z_m - (_range_error_by_hand(UNITS[names[0]], e_body) - _range_error_by_hand(UNITS[names[1]], e_body))
    data = replace(fl.data, z_m=z)
    cfg = config_from_mapping(SmootherConfig, {"inertia_kg_m2": list(sf.PRINCIPAL_KG_M2), "dissipation_coefficient_kg_m2_s": 0.0,
                                               "antex_file_a": str(antex_file), "antex_type_a": names[0],
                                               "antex_file_b": str(antex_file), "antex_type_b": names[1]})
    calibrated = cfg.settings()
    assert calibrated.phase_centre is not None
    t = fl.data.t_ref_gps_s + np.arange(1.0, 15.0, 0.05)
    q_t, w_t = fl.truth.state(t - fl.data.t_ref_gps_s)
    errs = []
    for st in (calibrated, replace(calibrated, phase_centre=None)):
        sol = sm.smooth(data, fl.initial, st)
        assert sol.converged
        out = sm.sample(sol, t)
        errs.append((np.linalg.norm(quat.attitude_error_body_rad(out.q, q_t), axis=1).max(),
                     np.linalg.norm(out.omega_rad_s - w_t, axis=1).max()))
    (att_cal, w_cal), (att_uncal, w_uncal) = errs
    assert att_uncal > np.radians(0.1)
    assert att_cal < 0.02 * att_uncal and att_cal < np.radians(0.005)
    assert w_cal < 0.05 * w_uncal
    with pytest.raises(ConfigError, match="antex_file_b: must be given with antex_file_a"):
        config_from_mapping(SmootherConfig, {"antex_file_a": str(antex_file)})


def test_calibration_parameters_load_the_files_and_name_what_is_wrong(antex_file: Path) -> None:
    cfg = config_from_mapping(AttitudeConfig, {"antex_file_a": str(antex_file), "antex_type_a": "PATCH_A         NONE",
                                               "antex_file_b": str(antex_file), "antex_type_b": "PATCH_B         NONE"})
    pc = cfg.settings().phase_centre
    assert pc is not None and pc.a.antenna_type == "PATCH_A         NONE" and pc.b.antenna_type == "PATCH_B         NONE"
    assert AttitudeConfig().settings().phase_centre is None  # the shipped default: uncalibrated
    with pytest.raises(ConfigError, match="antex_file_b: must be given with antex_file_a"):
        config_from_mapping(AttitudeConfig, {"antex_file_a": str(antex_file)})
    with pytest.raises(ConfigError, match=r"antex_file_b: .*no L1 entry 'PATCH_C'"):
        config_from_mapping(AttitudeConfig, {"antex_file_a": str(antex_file), "antex_type_a": "PATCH_A         NONE",
                                             "antex_file_b": str(antex_file), "antex_type_b": "PATCH_C"})
    with pytest.raises(ConfigError, match=r"antex_file_a: .*2 L1 entries, name one"):
        config_from_mapping(AttitudeConfig, {"antex_file_a": str(antex_file), "antex_file_b": str(antex_file)})
    with pytest.raises(ConfigError, match=r"antex_file_a: .*cannot read ANTEX file"):
        config_from_mapping(AttitudeConfig, {"antex_file_a": str(antex_file.with_name("missing.atx")),
                                             "antex_file_b": str(antex_file)})


def test_the_correction_is_what_the_simulator_puts_into_the_single_difference(tmp_path: Path) -> None:
    """The simulator's carrier phases with the antennas' phase centres on, minus the same world
    with them off, are the phase-centre term of each single difference; the estimator's term,
    from the ANTEX file of the simulator's true units, matches it along the body-frame line of
    sight at each burst's centre (the sign and order of the difference included)."""
    from spin_att_nodes.io.convert import gps_s_to_ns
    from spin_att_nodes.sim.geometry import SignalGeometry
    from spin_att_nodes.sim.scenario import load_scenario
    from spin_att_nodes.sim.simulate import build_flight, phase_patterns, select_ephemerides

    ideal = load_scenario("mica_ideal").replace("window", duration_s=3.0)
    on = ideal.replace("errors", phase_centre=load_scenario().errors.phase_centre)
    flight = build_flight(on)
    units = phase_patterns(on, flight.world)
    assert units is not None
    path = tmp_path / "true_units.atx"
    write_antex(path, [pattern_grid(u, f"UNIT_{k}") for k, u in enumerate(units)])  # type: ignore[arg-type]
    pc = SingleDiffPhaseCentre(read_entry(path, "UNIT_0"), read_entry(path, "UNIT_1"), np.array(on.antennas.boresight_body))
    start_ns = gps_s_to_ns(on.start_gps_s)
    geo_on = SignalGeometry(flight, select_ephemerides(on), start_ns, on.burst_starts_rel_s)
    geo_off = SignalGeometry(build_flight(ideal), select_ephemerides(ideal), start_ns, ideal.burst_starts_rel_s)
    piece, node = len(geo_on.bounds) // 2, len(geo_on.node_x) // 2
    t_mid = np.asarray(on.burst_starts_rel_s) + 0.5 * (on.samples_per_burst - 1) / on.front_end.sample_rate_hz
    q_mid, _ = flight.attitude(t_mid - flight.clock.bias_s(t_mid))
    checked, largest = 0, 0.0
    for prn, los_eci in geo_on.los_eci.items():
        def single_diff_m(geo: SignalGeometry, p: int = prn) -> np.ndarray:
            return LAMBDA_L1_M * (geo.phi_cycles[(0, p)] - geo.phi_cycles[(1, p)])[:, piece, node]
        term_sim = single_diff_m(geo_on) - single_diff_m(geo_off)
        e_body = quat.rotate_eci_to_body(q_mid, los_eci)
        visible = np.degrees(np.arccos(e_body[:, 2])) < 85.0
        np.testing.assert_allclose(pc.single_diff_m(e_body)[visible], term_sim[visible], atol=2e-5)
        checked += int(visible.sum())
        largest = max(largest, float(np.max(np.abs(term_sim[visible]), initial=0.0)))
    assert checked > 20 and largest > 5e-3  # mm of differential pattern, matched to 0.02 mm
