"""``spin-att graph --in-process``: the node graph over bags/mica_small ends by itself, loses nothing
and gives the estimates of ``spin-att process`` to 1e-9.

The default mode (one OS process per node) runs the same nodes over the same DDS; it is exercised
by ``make demo`` rather than here, to keep these tests inside their time budget."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import SMALL_BAG
from spin_att_nodes.io.bag import BagReader, read_custom_data
from spin_att_nodes.io.gpstime import TIME_BASE_KEY
from spin_att_nodes.io.typestore import ros_stamp_ns, stamp_ns
from spin_att_nodes.pipeline.process import read_run_info

pytest.importorskip("rclpy")

ESTIMATES = ("/attitude/batch", "/attitude/quaternion", "/attitude/angular_velocity", "/attitude/smoothed/solution",
             "/attitude/smoothed/quaternion", "/attitude/smoothed/angular_velocity")


def _counts(bag: Path) -> dict[str, int]:
    with BagReader(bag) as reader:
        return {t: n for t, (_, n) in reader.topics.items()}


def _by_topic(bag: Path) -> dict[str, list[tuple[int, Any]]]:
    """The estimates and tracks, sorted by log time (then by identity within one log time)."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with BagReader(bag) as reader:
        for topic, _, t_ns, msg in reader.messages([*ESTIMATES, "/gnss/tracks"]):
            out.setdefault(topic, []).append((t_ns, msg))
    ident = {"/gnss/tracks": lambda m: (m.burst_index, m.antenna_id, m.prn)}
    return {t: sorted(v, key=lambda x: (x[0], stamp_ns(x[1]), *ident.get(t, lambda m: ())(x[1])))
            for t, v in out.items()}


def _raw_by_topic(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """topic -> its (log time, CDR bytes) in the bag's order."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    with BagReader(bag) as reader:
        for topic, _, t_ns, data in reader.raw_messages():
            out.setdefault(topic, []).append((t_ns, bytes(data)))
    return out


def _transforms(bag: Path) -> list[tuple[tuple[str, int, str, int], list[float]]]:
    """Every transform of /tf and /tf_static: ((topic, log time, child frame, stamp), translation + rotation), sorted."""
    out = []
    with BagReader(bag) as reader:
        for topic, _, t_ns, msg in reader.messages(["/tf", "/tf_static"]):
            for t in msg.transforms:
                v, q = t.transform.translation, t.transform.rotation
                out.append(((topic, t_ns, t.child_frame_id, ros_stamp_ns(t)), [v.x, v.y, v.z, q.x, q.y, q.z, q.w]))
    return sorted(out)


def _numbers(msg: Any) -> np.ndarray:
    if hasattr(msg, "knot_q"):  # SmoothedSolution
        return np.r_[[v for q in msg.knot_q for v in (q.x, q.y, q.z, q.w)],
                     [v for w in msg.knot_omega_body_rad_s for v in (w.x, w.y, w.z)], np.asarray(msg.knot_covariance),
                     np.asarray(msg.global_values), np.asarray(msg.global_covariance), np.asarray(msg.line_bias_m),
                     np.asarray(msg.integer_ambiguities, dtype=float), msg.cost, float(msg.converged)]
    if hasattr(msg, "q0"):
        return np.r_[msg.q0.x, msg.q0.y, msg.q0.z, msg.q0.w, msg.omega0_body_rad_s.x, msg.omega0_body_rad_s.y,
                     msg.omega0_body_rad_s.z, np.asarray(msg.covariance), msg.delta_rho0_m, msg.cost,
                     np.asarray(msg.integer_ambiguities, dtype=float), float(msg.converged)]
    if hasattr(msg, "quaternion"):
        return np.r_[msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w]
    return np.r_[msg.vector.x, msg.vector.y, msg.vector.z]


def _run_graph(out: Path, domain_id: int, *extra: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "CI": "true", "SPIN_ATT_DOMAIN_ID": str(domain_id)}
    return subprocess.run([sys.executable, "-m", "spin_att_nodes.cli", "graph", str(SMALL_BAG), str(out), *extra],
                          env=env, capture_output=True, text=True, timeout=280)


def test_in_process_graph_agrees_with_process(processed_small: Path, ideal_params: Path, tmp_path: Path,
                                             domain_id: int) -> None:
    out = tmp_path / "graph"
    run = _run_graph(out, domain_id, "--in-process", "--params", str(ideal_params))
    assert run.returncode == 0, run.stderr[-3000:]
    assert _counts(out) == _counts(processed_small)  # every topic, nothing lost
    offline, graph = _by_topic(processed_small), _by_topic(out)
    for (tg, g), (tp, p) in zip(graph["/gnss/tracks"], offline["/gnss/tracks"], strict=True):
        assert (tg, g.burst_index, g.antenna_id, g.prn, g.status) == (tp, p.burst_index, p.antenna_id, p.prn,
                                                                       p.status)
        np.testing.assert_allclose(g.carrier_phase_cycles, p.carrier_phase_cycles, rtol=0, atol=1e-9)
    for topic in ESTIMATES:
        assert len(graph[topic]) > 0
        assert [t for t, _ in graph[topic]] == [t for t, _ in offline[topic]]
        for (_, g), (_, p) in zip(graph[topic], offline[topic], strict=True):
            np.testing.assert_allclose(_numbers(g), _numbers(p), rtol=0, atol=1e-9)
    tf_graph, tf_offline = _transforms(out), _transforms(processed_small)
    assert [k for k, _ in tf_graph] == [k for k, _ in tf_offline] and len(tf_graph) > 900
    np.testing.assert_allclose(np.array([v for _, v in tf_graph]), np.array([v for _, v in tf_offline]), rtol=0, atol=1e-9)
    assert read_custom_data(out)[TIME_BASE_KEY] == read_custom_data(processed_small)[TIME_BASE_KEY]
    # the input topics, copied by record from the input bag (GraphPlan.copied_topics; /truth/attitude,
    # which frames takes, too): each the input's bytes at its log times
    inputs, recorded = _raw_by_topic(SMALL_BAG), _raw_by_topic(out)
    truth = sorted(t for t in inputs if t.startswith("/truth/"))
    assert len(truth) >= 4 and all(recorded[t] == inputs[t] for t in truth)
    info = read_run_info(out)
    assert info is not None and info["command"] == "graph (in-process)" and info["complete"]
    assert info["counts"] == _counts(out)
    assert ("graph (in-process) replay -> tracker -> diff_phase -> attitude -> mag_hci -> attitude_smoother -> frames "
            "-> record") in run.stdout
