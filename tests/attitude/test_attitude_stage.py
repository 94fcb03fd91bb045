"""AttitudeStage on the fixture bag's true single differences plus noise, scored against truth."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.typestore import serialize, stamp_ns
from spin_att_nodes.pipeline.attitude import AttitudeConfig, AttitudeStage
from spin_att_nodes.scoring.attitude import noisy_diff_phase_from_truth, read_inputs, score

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
SIGMA_M = 0.002


@pytest.fixture(scope="module")
def small_inputs() -> Any:
    return read_inputs(SMALL_BAG)


def _run(diff_phase: list[Any], config: AttitudeConfig | None = None) -> list[Any]:
    stage = AttitudeStage(config)
    outs = []
    for m in diff_phase:
        outs += stage.on_message("/gnss/diff_phase", m, m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
    return outs + stage.finish()


def test_batches_converge_to_the_truth(small_inputs: Any) -> None:
    small_inputs.diff_phase = noisy_diff_phase_from_truth(small_inputs.truth_diff_phase, SIGMA_M, np.random.default_rng(3))
    outs = _run(small_inputs.diff_phase)
    batches = [o.msg for o in outs if o.topic == "/attitude/batch"]
    # 10 s of bursts: epochs 0 s and 4 s have complete windows; 8 s is not solved (partial).
    assert [b.header.stamp.sec - batches[0].header.stamp.sec for b in batches] == [0, 4]
    assert all(b.converged and b.status_reason == "" for b in batches)
    assert all(b.num_satellites >= 4 and b.arc_prns[0] == b.reference_prn and b.integer_ambiguities[0] == 0 for b in batches)
    quats = [o for o in outs if o.topic == "/attitude/quaternion"]
    rates = [o for o in outs if o.topic == "/attitude/angular_velocity"]
    # The epoch is the window middle; one 20 Hz stream over both windows [t0 - 3 s, t0 + 3 s), each
    # stamp once (pipeline/stream.py): the first batch up to 1 s past its epoch (where the second
    # batch's window middle is nearer), the second from there to its window end: 10 s = 200 stamps.
    assert len(quats) == len(rates) == 200
    assert all((b.window_start_rel_s, b.window_end_rel_s) == (-3.0, 3.0) for b in batches)
    t_q = np.array([stamp_ns(o.msg) for o in quats])
    t0 = stamp_ns(batches[0])
    np.testing.assert_array_equal(t_q, t0 - 3 * 10**9 + 50_000_000 * np.arange(200))
    assert [stamp_ns(o.msg) for o in rates] == list(t_q)
    assert all(o.log_time_ns == o.msg.header.stamp.sec * 10**9 + o.msg.header.stamp.nanosec for o in outs)
    small_inputs.batches = batches
    small_inputs.quaternions = [o.msg for o in quats]
    fig = score(small_inputs)
    assert fig["convergence_fraction"] == 1.0
    assert fig["ambiguity"]["success_rate"] == 1.0 and fig["ambiguity"]["arcs_checked"] > 200
    # Errors consistent with the reported covariance: each batch's NEES (chi2(6)/6) below 99.99 %.
    assert fig["nees"]["mean"] < 27.9 / 6
    assert fig["attitude_error_deg"]["max_total"] < 1.0


def test_epoch_offset_moves_the_epoch_not_the_solution(small_inputs: Any) -> None:
    dp = noisy_diff_phase_from_truth(small_inputs.truth_diff_phase[:132], SIGMA_M, np.random.default_rng(8))
    mid, start = _run(dp), _run(dp, AttitudeConfig(epoch_offset_s=0.0))
    (b_mid,), (b_start,) = ([o.msg for o in outs if o.topic == "/attitude/batch"] for outs in (mid, start))
    assert b_mid.converged and b_start.converged
    assert stamp_ns(b_mid) - stamp_ns(b_start) == 3 * 10**9
    assert (b_start.window_start_rel_s, b_start.window_end_rel_s) == (0.0, 6.0)
    # One minimum, two parametrisations: the 20 Hz histories agree (same stamps; the attitude to
    # the RK4 error of 0.1 s steps, dynamics.DEFAULT_MAX_STEP_S, and the LM stopping tolerance).
    q_mid, q_start = ([o.msg for o in outs if o.topic == "/attitude/quaternion"] for outs in (mid, start))
    assert [stamp_ns(m) for m in q_mid] == [stamp_ns(m) for m in q_start]
    qa = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for m in q_mid])
    qb = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for m in q_start])
    assert np.max(np.linalg.norm(quat.attitude_error_body_rad(qa, qb), axis=1)) < 2e-5
    # Mid-window, the attitude sigma is smaller: the rate error no longer grows it over 3 s.
    p_mid, p_start = (np.asarray(b.covariance).reshape(6, 6) for b in (b_mid, b_start))
    assert np.trace(p_mid[:3, :3]) < 0.6 * np.trace(p_start[:3, :3])


def test_seeded_stage_is_deterministic(small_inputs: Any) -> None:
    dp = noisy_diff_phase_from_truth(small_inputs.truth_diff_phase[:110], SIGMA_M, np.random.default_rng(4))
    a, b = _run(dp), _run(dp)
    assert [serialize(o.msg, o.typename) for o in a] == [serialize(o.msg, o.typename) for o in b]


def test_too_few_satellites_gives_a_non_converged_batch_and_goes_on(small_inputs: Any) -> None:
    dp = noisy_diff_phase_from_truth(small_inputs.truth_diff_phase, SIGMA_M, np.random.default_rng(5))
    prns = sorted({m.prn for m in dp})[:3]
    def t_ns(m: Any) -> int:
        return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec

    few = [m for m in dp if m.prn in prns or t_ns(m) >= t_ns(dp[0]) + 6 * 10**9]  # 3 PRNs in the first 6 s
    batches = [o.msg for o in _run(few) if o.topic == "/attitude/batch"]
    assert not batches[0].converged and "3 satellites (< 4)" in batches[0].status_reason
    assert np.all(np.isnan(batches[0].covariance))
    assert batches[1].converged


def test_unusable_arcs_are_dropped(small_inputs: Any) -> None:
    dp = noisy_diff_phase_from_truth(small_inputs.truth_diff_phase[:132], SIGMA_M, np.random.default_rng(6))
    for m in dp[:125]:
        m.sigma_m = np.zeros_like(m.sigma_m)
    batches = [o.msg for o in _run(dp, AttitudeConfig(end_tolerance_s=1.0)) if o.topic == "/attitude/batch"]
    assert not batches[0].converged and "usable arcs" in batches[0].status_reason and "125 unusable" in batches[0].status_reason


def test_config_errors() -> None:
    with pytest.raises(ValueError, match="sample_correlation_time_s"):
        AttitudeConfig(sample_correlation_time_s=-1.0)
    with pytest.raises(ValueError, match="arc_reduction: must be one of mean, best_sample, gls"):
        AttitudeConfig(arc_reduction="median")
    with pytest.raises(ValueError, match="epoch_offset_s: must be <= batch_length_s"):
        AttitudeConfig(epoch_offset_s=6.5)
    with pytest.raises(ValueError, match="min_arcs"):
        AttitudeConfig(min_arcs=3)
    with pytest.raises(ValueError, match="inertia_kg_m2"):
        AttitudeConfig(inertia_kg_m2=(1.0, 2.0))


def test_bag_round_trip_of_the_scoring_inputs(small_inputs: Any) -> None:
    with BagReader(SMALL_BAG) as reader:
        n_truth = reader.topics["/truth/diff_phase"][1]
    assert len(small_inputs.truth_diff_phase) == n_truth
    assert small_inputs.line_bias_m == pytest.approx(0.0437)
