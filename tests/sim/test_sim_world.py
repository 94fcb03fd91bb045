"""The truth drawn from the team's knowledge (sim/world.py), and the estimators' parameters kept apart from it."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from spin_att_nodes.constants import F_L1_HZ
from spin_att_nodes.sim.scenario import ScenarioError, load_scenario
from spin_att_nodes.sim.world import DRAWN, draw_world

PARAMS = Path(__file__).resolve().parents[2] / "src/spin_att_nodes/config/params.yaml"


def _params() -> dict[str, dict]:
    return {node: body["ros__parameters"] for node, body in yaml.safe_load(PARAMS.read_text()).items()}


def _numbers(value: object) -> list[float]:
    if isinstance(value, (bool, str)):
        return []
    if isinstance(value, (int, float)):
        return [float(value)]
    if isinstance(value, (list, tuple)):
        return [x for v in value for x in _numbers(v)]
    return []


def _truth_pairs(sc_name: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, params value, drawn true value) for every estimator parameter with a true counterpart."""
    sc = load_scenario(sc_name)
    w = draw_world(sc)
    p = _params()
    base = w.antenna_positions_body_m[0] - w.antenna_positions_body_m[1]
    pairs = [
        ("diff_phase.baseline_body_m", p["diff_phase"]["baseline_body_m"], base),
        ("tracker.clock_phase_psd_cycles2_s", p["tracker"]["clock_phase_psd_cycles2_s"], w.bias_noise_psd_s2_s * F_L1_HZ**2),
        ("tracker.clock_freq_psd_hz2_s", p["tracker"]["clock_freq_psd_hz2_s"], w.drift_noise_psd_s2_s3 * F_L1_HZ**2),
    ]
    for node in ("attitude", "mag_hci"):
        pairs += [(f"{node}.inertia_kg_m2", p[node]["inertia_kg_m2"], w.inertia_kg_m2),
                  (f"{node}.spin_period_s", p[node]["spin_period_s"], 1.0 / w.spin_rate_hz)]
    for node in ("mag_hci", "attitude_joint"):
        pairs += [(f"{node}.mag_noise_sigma_t", p[node]["mag_noise_sigma_t"], w.mag_noise_sigma_t),
                  (f"{node}.hci_horizon_altitude_m", p[node]["hci_horizon_altitude_m"], w.hci_horizon_altitude_m)]
    return [(n, np.asarray(a, dtype=float), np.asarray(b, dtype=float)) for n, a, b in pairs]


def test_no_parameter_equals_the_drawn_truth_of_the_default_scenario() -> None:
    for name, param, truth in _truth_pairs("mica_realistic"):
        assert not np.any(np.isclose(param, truth, rtol=1e-6, atol=0.0) & (truth != 0.0)), name
    # and no number anywhere in params.yaml is one of the drawn true values
    drawn = np.concatenate([np.ravel(np.asarray(getattr(draw_world(load_scenario()), n), dtype=float)) for n in DRAWN])
    drawn = drawn[drawn != 0.0]
    for node, params in _params().items():
        for key, value in params.items():
            for x in _numbers(value):
                assert not np.any(np.isclose(x, drawn, rtol=1e-9, atol=0.0)), f"{node}.{key} = {x} is a drawn true value"


def test_the_check_fails_in_the_ideal_world_where_truth_is_nominal() -> None:
    equal = [n for n, param, truth in _truth_pairs("mica_ideal") if np.allclose(param, truth, rtol=1e-9)]
    assert "attitude.inertia_kg_m2" in equal and "diff_phase.baseline_body_m" in equal


def test_params_are_the_default_scenarios_nominal_values() -> None:
    sc, p = load_scenario(), _params()
    pos = np.asarray(sc.antennas.positions_body_m)
    np.testing.assert_allclose(p["diff_phase"]["baseline_body_m"], pos[0] - pos[1])
    assert p["attitude"]["inertia_kg_m2"] == list(sc.rigid_body.principal_inertia_kg_m2)
    assert p["attitude"]["spin_period_s"] == pytest.approx(1.0 / sc.rigid_body.spin_rate_hz)
    assert p["mag_hci"]["hci_horizon_altitude_m"] == sc.hci.horizon_altitude_m
    assert p["mag_hci"]["mag_noise_sigma_t"] == sc.magnetometer.noise_sigma_t
    assert p["tracker"]["clock_phase_psd_cycles2_s"] == pytest.approx(sc.receiver_clock.bias_noise_psd_s2_s * F_L1_HZ**2, rel=0.01)


def test_ideal_world_is_the_nominal_world() -> None:
    sc = load_scenario("mica_ideal")
    w = draw_world(sc)
    np.testing.assert_array_equal(w.inertia_kg_m2, sc.rigid_body.principal_inertia_kg_m2)
    np.testing.assert_array_equal(w.principal_axis_misalignment_rad, 0.0)
    np.testing.assert_array_equal(w.antenna_positions_body_m, sc.antennas.positions_body_m)
    np.testing.assert_array_equal(w.mag_calibration_matrix(), np.eye(3))
    assert w.spin_rate_hz == sc.rigid_body.spin_rate_hz and w.mag_time_tag_s == 0.0 and w.h_minus1 == 0.0
    assert w.hci_horizon_altitude_m == sc.hci.horizon_altitude_m and w.hci_timing_bias_s == 0.0


def test_realistic_world_is_drawn_with_the_seed_at_the_knowledge_sigmas() -> None:
    sc = load_scenario()
    a, b, c = draw_world(sc), draw_world(sc), draw_world(sc.replace_seed(sc.seed + 1))
    np.testing.assert_array_equal(a.inertia_kg_m2, b.inertia_kg_m2)
    assert not np.allclose(a.inertia_kg_m2, c.inertia_kg_m2)
    # magnitudes over many seeds match the 1-sigma of the knowledge section
    worlds = [draw_world(sc.replace_seed(s)) for s in range(300)]
    rel = np.array([w.inertia_kg_m2 / np.asarray(sc.rigid_body.principal_inertia_kg_m2) - 1.0 for w in worlds])
    assert np.std(rel) == pytest.approx(sc.knowledge.inertia_sigma_fraction, rel=0.1)
    mis = np.degrees([w.principal_axis_misalignment_rad for w in worlds])
    assert np.std(mis) == pytest.approx(sc.knowledge.principal_axis_misalignment_sigma_deg, rel=0.1)
    pos = np.array([w.antenna_positions_body_m - np.asarray(sc.antennas.positions_body_m) for w in worlds])
    assert np.std(pos) == pytest.approx(sc.knowledge.antenna_position_sigma_m, rel=0.1)
    # the misalignment gives products of inertia of the expected size: J_xz ~ (J_x - J_z) * angle
    j = a.inertia_body_kg_m2()
    assert 0.0 < abs(j[0, 2]) < 4.1 * math.radians(3 * sc.knowledge.principal_axis_misalignment_sigma_deg)
    np.testing.assert_allclose(np.linalg.eigvalsh(j), np.sort(a.inertia_kg_m2), rtol=1e-12)


def test_a_scenario_fixes_drawn_values_and_unknown_names_are_errors() -> None:
    sc = load_scenario()
    fixed = sc.replace("knowledge", fixed={"spin_rate_hz": 0.31, "inertia_kg_m2": [5.0, 5.1, 1.0]})
    w = draw_world(fixed)
    assert w.spin_rate_hz == 0.31
    np.testing.assert_array_equal(w.inertia_kg_m2, [5.0, 5.1, 1.0])
    with pytest.raises(ScenarioError, match=r"knowledge\.fixed\.spin_rate: unknown drawn value"):
        draw_world(sc.replace("knowledge", fixed={"spin_rate": 0.31}))
    with pytest.raises(ScenarioError, match=r"knowledge\.fixed\.inertia_kg_m2: expected shape"):
        draw_world(sc.replace("knowledge", fixed={"inertia_kg_m2": [5.0]}))


def test_every_error_source_of_the_realistic_scenario_is_on_and_states_its_source() -> None:
    errors = load_scenario().errors
    for f in dataclasses.fields(errors):
        block = getattr(errors, f.name)
        assert block.enabled and len(block.source) > 20, f.name
    assert not any(getattr(load_scenario("mica_ideal").errors, f.name).enabled for f in dataclasses.fields(errors))


def test_shipped_params_are_the_realistic_scenarios_knowledge_and_simulate_writes_any_scenarios(tmp_path: Path) -> None:
    from spin_att_nodes.sim.params import estimator_params, write_params_file

    shipped = _params()
    for node, values in estimator_params(load_scenario()).items():
        for key, value in values.items():
            np.testing.assert_allclose(shipped[node][key], value, rtol=0.01, err_msg=f"{node}.{key}")  # rounded in the file
    ideal = write_params_file(load_scenario("mica_ideal"), tmp_path / "ideal.yaml")
    p = {n: b["ros__parameters"] for n, b in yaml.safe_load(ideal.read_text()).items()}
    assert p["attitude"]["phase_model_sigma_m"] == 0.0 and p["mag_hci"]["field_model_sigma_t"] == 0.0
    assert p["attitude"]["min_arcs"] == shipped["attitude"]["min_arcs"]  # everything else as shipped
    from spin_att_nodes.pipeline.registry import stages_from_file
    assert [s.name for s in stages_from_file(ideal)] == [s.name for s in stages_from_file(PARAMS)]
