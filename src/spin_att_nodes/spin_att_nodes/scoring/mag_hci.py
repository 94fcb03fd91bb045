"""Score the three attitude solutions side by side against ``/truth/*`` (issue 7).

Solutions: ``gps`` (``/attitude/batch``, ``/attitude/quaternion``), ``mag_hci``
(``/attitude/mag_hci/*``, batch epochs at the window middle) and ``joint``
(``/attitude/joint/*``). Each is scored by :func:`spin_att_nodes.scoring.attitude.score` (errors
at the batch epochs of every batch flagged converged, NEES, convergence, confidently wrong
batches, 20 Hz stream errors), plus the RMS
error about each body axis separately (``rms_axis_deg`` [x, y, z], at the batch epochs and over
the stream), which is what "the joint solution is no worse than GPS on every axis" compares.
A solution absent from the bag is left out. Reads truth: scoring only.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import ns_to_gps_s
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.scoring import attitude as score_attitude

SOLUTIONS = {
    "gps": ("/attitude/batch", "/attitude/quaternion"),
    "mag_hci": ("/attitude/mag_hci/batch", "/attitude/mag_hci/quaternion"),
    "joint": ("/attitude/joint/batch", "/attitude/joint/quaternion"),
}
TRUTH = ("/truth/attitude", "/truth/angular_velocity")
TRUTH_EPOCH = "/truth/diff_phase"
"""Read for its ``eci_epoch_gps_s``: the eci frame of ``/truth/attitude``."""


def read_solutions(bag: str | Path) -> dict[str, score_attitude.ScoringInputs]:
    """The scoring inputs of every solution present in ``bag`` (truth shared)."""
    topics = [t for pair in SOLUTIONS.values() for t in pair] + list(TRUTH) + [TRUTH_EPOCH]
    msgs: dict[str, list[Any]] = {t: [] for t in topics}
    with BagReader(bag) as reader:
        for topic, _, _, msg in reader.messages(topics):
            msgs[topic].append(msg)
    out = {}
    for name, (batch, stream) in SOLUTIONS.items():
        if msgs[batch]:
            out[name] = score_attitude.ScoringInputs(
                batches=msgs[batch], quaternions=msgs[stream],
                truth_attitude=msgs[TRUTH[0]], truth_rate=msgs[TRUTH[1]], truth_diff_phase=msgs[TRUTH_EPOCH],
            )
    return out


def _axis_rms_deg(err_rad: np.ndarray) -> list[float]:
    e = np.degrees(np.asarray(err_rad).reshape(-1, 3))
    return [float(np.sqrt(np.mean(e[:, i] ** 2))) if e.size else math.nan for i in range(3)]


def axis_errors(inp: score_attitude.ScoringInputs) -> dict[str, list[float]]:
    """RMS error about body x, y, z (deg) at the epochs of every batch flagged converged, and
    over the 20 Hz stream."""
    truth = score_attitude._TruthAttitude(inp.truth_attitude, inp.truth_rate, inp.truth_eci_epoch_gps_s)
    epoch_err = []
    for b in inp.batches:
        if not b.converged:
            continue
        q0 = np.array([b.q0.x, b.q0.y, b.q0.z, b.q0.w])
        epoch_err.append(
            quat.attitude_error_body_rad(q0, truth.attitude(np.array([ns_to_gps_s(stamp_ns(b))]), float(b.eci_epoch_gps_s))[0]))
    stream_err = np.zeros((0, 3))
    if inp.quaternions:
        t = np.array([ns_to_gps_s(stamp_ns(m)) for m in inp.quaternions])
        q = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for m in inp.quaternions])
        stream_err = quat.attitude_error_body_rad(q, truth.attitude(t, score_attitude.solution_eci_epoch(inp.batches)))
    return {"epoch": _axis_rms_deg(np.array(epoch_err)), "stream": _axis_rms_deg(stream_err)}


def score_inputs(inp: score_attitude.ScoringInputs) -> dict[str, Any]:
    """One solution's figures: the attitude scorer's plus the per-axis RMS."""
    s = score_attitude.score(inp)
    return {
        "attitude_error_deg": s["attitude_error_deg"],
        "stream_attitude_error_deg": s["stream_attitude_error_deg"],
        "rms_axis_deg": axis_errors(inp),
        "rate_error_deg_s": s["rate_error_deg_s"],
        "nees": s["nees"],
        "batches": s["batches"],
        "convergence_fraction": s["convergence_fraction"],
    }


def score_solutions(bag: str | Path) -> dict[str, dict[str, Any]]:
    """``{solution: score_inputs(...)}`` for every solution in ``bag``.

    Raises:
        ValueError: the bag has no truth.
    """
    return {name: score_inputs(inp) for name, inp in read_solutions(bag).items()}


def table(solutions: dict[str, dict[str, Any]]) -> str:
    """The solutions side by side, one line each (deg; epoch errors of converged batches)."""

    def f(v: Any, spec: str = ".3f") -> str:
        return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)

    lines = [f"{'solution':<9} {'3-axis':>7} {'x':>7} {'y':>7} {'z(spin)':>7} {'stream':>7} {'NEES':>6} {'conv':>7} {'>3sig':>5}"]
    for name, s in solutions.items():
        ax = s["rms_axis_deg"]["epoch"]
        b = s["batches"]
        lines.append(
            f"{name:<9} {f(s['attitude_error_deg']['rms_total']):>7} {f(ax[0]):>7} {f(ax[1]):>7} {f(ax[2]):>7} "
            f"{f(s['stream_attitude_error_deg']['rms_total']):>7} {f(s['nees']['mean'], '.2f'):>6} "
            f"{b['converged']:>3}/{b['total']:<3} {b.get('confidently_wrong', 0):>5}"
        )
    return "\n".join(lines)
