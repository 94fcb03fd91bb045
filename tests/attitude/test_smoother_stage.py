"""SmootherStage (pipeline/smoother.py) on the fixture bag's true single differences plus noise,
initialised by the batch stage: one continuous stream, the message round trip, the failure paths
and the lag mode."""
from __future__ import annotations

import copy
import dataclasses
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.attitude import smoother
from spin_att_nodes.io.convert import ns_to_gps_s, smoothed_solution_from_msg
from spin_att_nodes.io.gpstime import gps_to_ros_ns
from spin_att_nodes.io.typestore import deserialize, serialize, stamp_ns
from spin_att_nodes.pipeline.attitude import AttitudeConfig, AttitudeStage
from spin_att_nodes.pipeline.smoother import SmootherConfig, SmootherStage
from spin_att_nodes.pipeline.stage import Output
from spin_att_nodes.scoring import smoother as score_smoother
from spin_att_nodes.scoring.attitude import noisy_diff_phase_from_truth, read_inputs

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
SIGMA_M = 0.002
DIFF_PHASE = "/gnss/diff_phase"
BATCH = "/attitude/batch"


@pytest.fixture(scope="module")
def inputs() -> tuple[list[Any], list[Any], Any]:
    """(noisy single differences, the batch stage's batches, the bag's truth)."""
    truth = read_inputs(SMALL_BAG)
    diff_phase = noisy_diff_phase_from_truth(truth.truth_diff_phase, SIGMA_M, np.random.default_rng(3))
    stage = AttitudeStage(AttitudeConfig(seed=1))
    outs = [o for m in diff_phase for o in stage.on_message(DIFF_PHASE, m, stamp_ns(m))] + stage.finish()
    batches = [o.msg for o in outs if o.topic == BATCH]
    assert sum(b.converged for b in batches) == 2
    return diff_phase, batches, truth


def _run(feed: list[tuple[str, Any]], config: SmootherConfig | None = None) -> tuple[list[Output], SmootherStage]:
    stage = SmootherStage(config)
    outs = [o for topic, m in feed for o in stage.on_message(topic, m, stamp_ns(m))]
    return outs + stage.finish(), stage


def _feed(diff_phase: list[Any], batches: list[Any]) -> list[tuple[str, Any]]:
    """Arcs and batches in the order ``process`` gives them: a batch after the arc that closed its window."""
    feed: list[tuple[str, Any]] = []
    pending = sorted(batches, key=stamp_ns)
    for m in diff_phase:
        while pending and stamp_ns(pending[0]) + 3 * 10**9 <= stamp_ns(m):
            feed.append((BATCH, pending.pop(0)))
        feed.append((DIFF_PHASE, m))
    return feed + [(BATCH, b) for b in pending]


@pytest.fixture(scope="module")
def whole(inputs: tuple[list[Any], list[Any], Any]) -> list[Output]:
    diff_phase, batches, _ = inputs
    return _run(_feed(diff_phase, batches))[0]


def _stream(outs: list[Output], topic: str = "/attitude/smoothed/quaternion") -> list[Any]:
    return [o.msg for o in outs if o.topic == topic]


def test_one_continuous_stream_without_duplicate_stamps(whole: list[Output], inputs: tuple[list[Any], list[Any], Any]
                                                        ) -> None:
    diff_phase, _, truth = inputs
    sols = _stream(whole, "/attitude/smoothed/solution")
    assert len(sols) == 1 and sols[0].converged and sols[0].status_reason == ""
    quats, rates = _stream(whole), _stream(whole, "/attitude/smoothed/angular_velocity")
    t_q = np.array([stamp_ns(m) for m in quats])
    assert [stamp_ns(m) for m in rates] == t_q.tolist()
    # One grid from the first arc's stamp at 20 Hz, from the first to the last measurement.
    first = stamp_ns(diff_phase[0])
    assert np.all(np.diff(t_q) == 50_000_000) and (t_q[0] - first) % 50_000_000 == 0
    last_meas = max(stamp_ns(m) + round(1e9 * float(np.mean(m.t_rel_s))) for m in diff_phase)
    assert t_q[0] >= first and t_q[-1] <= last_meas < t_q[-1] + 50_000_000
    # Stamps are ROS time (UTC), logged at the stamp, as every estimate.
    assert all(o.log_time_ns == gps_to_ros_ns(stamp_ns(o.msg)) for o in whole)
    # No step between consecutive samples beyond the true motion plus 3 sigma.
    inp = score_smoother.SmootherInputs(solutions=sols, quaternions=quats, rates=rates,
                                        truth_attitude=truth.truth_attitude, truth_rate=truth.truth_rate,
                                        truth_diff_phase=truth.truth_diff_phase)
    fig = score_smoother.score(inp)
    c = fig["continuity"]
    assert c["duplicate_stamps"] == 0 and c["increasing"] and c["samples"] == len(quats)
    assert c["steps_beyond_true_plus_3_sigma"] == 0
    # Honest: the stream's errors are within its own covariance (NEES of chi2(6)/6 at 99.99 %).
    assert 0.05 < fig["nees"]["mean"] < 27.9 / 6 and fig["batches"]["confidently_wrong"] == 0
    assert fig["attitude_error_deg"]["rms_total"] < 3.0 * fig["predicted"]["attitude_rms_deg"]


def test_the_message_holds_the_solution(whole: list[Output]) -> None:
    """SmoothedSolution -> CDR -> SmootherSolution gives back the published stream (sample)."""
    out = next(o for o in whole if o.topic == "/attitude/smoothed/solution")
    msg = deserialize(serialize(out.msg, out.typename), out.typename)
    sol = smoothed_solution_from_msg(msg)
    assert sol.converged and sol.knot_t_gps_s.size == len(msg.knot_q) >= 5
    assert sol.global_names[:2] == ("inertia_ratio_x", "inertia_ratio_y")
    assert msg.num_measurements + msg.excluded_arcs == len(msg.arc_ids) > 200
    quats = _stream(whole)
    t = np.array([ns_to_gps_s(stamp_ns(m)) for m in quats])
    q = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for m in quats])
    s = smoother.sample(sol, t)
    np.testing.assert_allclose(np.abs(np.sum(s.q * q, axis=1)), 1.0, rtol=0, atol=1e-9)
    assert np.all(np.isfinite(s.covariance)) and np.all(np.linalg.eigvalsh(s.covariance) > 0.0)


def test_a_bad_message_costs_only_itself(whole: list[Output], inputs: tuple[list[Any], list[Any], Any]) -> None:
    diff_phase, batches, _ = inputs
    bad_arc = copy.deepcopy(diff_phase[40])
    bad_arc.single_diff_range_m = np.full(len(bad_arc.single_diff_range_m), math.nan)
    bad_batch = copy.deepcopy(next(b for b in batches if b.converged))
    bad_batch.q0.x = math.nan
    feed = _feed(diff_phase, batches)
    feed.insert(41, (DIFF_PHASE, bad_arc))
    feed.insert(len(feed) - 1, (BATCH, bad_batch))
    outs, _ = _run(feed)
    assert [(o.topic, serialize(o.msg, o.typename)) for o in outs] == [(o.topic, serialize(o.msg, o.typename)) for o in whole]


def test_empty_input_is_one_clear_line() -> None:
    outs, stage = _run([])
    assert outs == [] and stage.causes == ["attitude_smoother: no usable single differences (0 unusable arcs): "
                                           "no smoothed solution"]


def test_no_converged_batch_is_a_solution_saying_why(inputs: tuple[list[Any], list[Any], Any]) -> None:
    diff_phase, _, _ = inputs
    outs, _ = _run([(DIFF_PHASE, m) for m in diff_phase])
    assert [o.topic for o in outs] == ["/attitude/smoothed/solution"]
    msg = deserialize(serialize(outs[0].msg, outs[0].typename), outs[0].typename)
    assert not msg.converged and msg.status_reason == "no converged /attitude/batch to initialise from"


def test_lag_segments_make_one_stream_whatever_the_interleaving(whole: list[Output],
                                                                inputs: tuple[list[Any], list[Any], Any]) -> None:
    diff_phase, batches, _ = inputs
    config = dataclasses.replace(SmootherConfig(), lag_s=5.0, lag_overlap_s=2.0)
    outs, _ = _run(_feed(diff_phase, batches), config)
    sols = _stream(outs, "/attitude/smoothed/solution")
    assert len(sols) == 2 and all(s.converged for s in sols)
    t_lag = [stamp_ns(m) for m in _stream(outs)]
    assert t_lag == sorted(set(t_lag)) == [stamp_ns(m) for m in _stream(whole)]  # same stamps, each once
    late, _ = _run([(DIFF_PHASE, m) for m in diff_phase] + [(BATCH, b) for b in batches], config)  # batches last
    assert [(o.topic, serialize(o.msg, o.typename)) for o in late] == [(o.topic, serialize(o.msg, o.typename)) for o in outs]


def test_undetermined_state_is_a_solution_saying_why(inputs: tuple[list[Any], list[Any], Any]) -> None:
    """Arcs whose baseline is zero carry no attitude information: the normal equations are not
    positive definite, and the stage publishes a SmoothedSolution that says so in one line
    (no stream, no crash)."""
    diff_phase, batches, _ = inputs
    blind = []
    for m in diff_phase:
        c = copy.deepcopy(m)
        c.baseline_body_m = np.zeros_like(np.asarray(c.baseline_body_m, dtype=float))
        blind.append(c)
    outs, _ = _run(_feed(blind, batches))
    assert [o.topic for o in outs] == ["/attitude/smoothed/solution"]
    msg = deserialize(serialize(outs[0].msg, outs[0].typename), outs[0].typename)
    assert not msg.converged and msg.status_reason.startswith("smoother: the normal equations are not positive definite at ")
    assert "\n" not in msg.status_reason


def test_the_attitude_stages_import_without_scipy_or_numba() -> None:
    """Start-up (issue 14): importing the GPS attitude, mag/HCI and smoother stages (what
    ``spin-att process`` and their graph nodes load before the first message) pulls in neither
    scipy nor numba; scipy.sparse (attitude/solver.py, smoother.py), scipy.special and the compiled
    kernels load on first use. A fresh interpreter, so that no other test's imports count."""
    script = ("import sys\n"
              "import spin_att_nodes.pipeline.attitude, spin_att_nodes.pipeline.mag_hci, spin_att_nodes.pipeline.smoother\n"
              "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'numba'))))")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split() == []
