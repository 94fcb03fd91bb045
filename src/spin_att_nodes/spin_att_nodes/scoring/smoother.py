"""Score the flight-long smoother (``/attitude/smoothed/*``, issue 13) against ``/truth/*``.

The figures have the keys of the batch solutions' (:func:`.mag_hci.score_inputs`), taken over
what the smoother publishes:

* ``attitude_error_deg``, ``stream_attitude_error_deg``: every stream sample
  (``/attitude/smoothed/quaternion``) against the truth at its stamp (body-frame error,
  :func:`..attitude.quaternion.attitude_error_body_rad`); ``rms_axis_deg``: per body axis over
  the stream (``epoch`` and ``stream`` alike: every sample is an epoch of the one solution);
* ``rate_error_deg_s``: every ``/attitude/smoothed/angular_velocity`` sample, with
  ``predicted_rms`` from the stream's own covariance;
* ``nees``: ``e^T P^-1 e / 6`` of (dtheta, domega) at every stream sample, ``P`` the solution's
  covariance propagated to the sample (:func:`..attitude.smoother.sample` of the published
  SmoothedSolution), averaged; ``batches``: the solutions (one for a whole-flight solve, one
  per segment with a lag), ``confidently_wrong`` = stream samples whose attitude error exceeds
  3 sigma of their own covariance;
* ``continuity``: duplicate stamps and the steps between consecutive samples, the largest
  step beyond the true motion in units of that step's sigma (``sqrt`` of the two samples'
  attitude variances summed: an upper bound, correlated neighbours differ less);
* ``inertia``: the inertia ratios and the principal-axis misalignment: estimate, 1-sigma
  and, given the true tensor (a simulated world's, which the bag does not carry:
  :func:`world_truth`), the truth and the error in sigmas;
* ``pattern``: the estimated differential phase pattern against the true one over the part of
  the sky that was seen (the body-frame lines of sight of ``/truth/diff_phase``): given the
  simulated world, its phase centres and vehicle reflectors (:meth:`WorldTruth.differential_pattern_m`),
  else the phase centres alone as ``/truth/diff_phase`` holds them (:func:`true_pattern_samples`;
  the reflections are not in it);
* ``crb`` (:func:`crb_figures`): the smoother's information matrix at the truth
  (:func:`..attitude.smoother.cramer_rao_bound`) sampled at the stream's stamps: the RMS a
  perfect estimator would reach on these data.

Reads truth: scoring only.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spin_att_nodes.attitude import pattern, smoother
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.gnss.antex import SingleDiffPhaseCentre
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import ns_to_gps_s, smoothed_solution_from_msg
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.scoring import attitude as score_attitude

SOLUTION = "/attitude/smoothed/solution"
QUATERNION = "/attitude/smoothed/quaternion"
RATE = "/attitude/smoothed/angular_velocity"
TOPICS = (SOLUTION, QUATERNION, RATE, "/gnss/diff_phase", "/truth/attitude", "/truth/angular_velocity",
          "/truth/diff_phase", "/truth/line_bias")


@dataclass
class SmootherInputs(score_attitude.ScoringInputs):
    """The smoother's outputs (``quaternions``: its stream) and the truth, as typestore messages."""

    solutions: list[Any] = field(default_factory=list)
    rates: list[Any] = field(default_factory=list)

    @property
    def has_truth(self) -> bool:
        return bool(self.truth_attitude and self.truth_rate)


def read_smoother(bag: str | Path) -> SmootherInputs:
    """The smoother topics, the measured single differences and the truth of ``bag``."""
    inp = SmootherInputs()
    slots = {SOLUTION: inp.solutions, QUATERNION: inp.quaternions, RATE: inp.rates, "/gnss/diff_phase": inp.diff_phase,
             "/truth/attitude": inp.truth_attitude, "/truth/angular_velocity": inp.truth_rate,
             "/truth/diff_phase": inp.truth_diff_phase}
    with BagReader(bag) as reader:
        for topic, _, _, msg in reader.messages(list(TOPICS)):
            if topic == "/truth/line_bias":
                inp.line_bias_m = float(msg.data)
            else:
                slots[topic].append(msg)
    return inp


@dataclass(frozen=True)
class Stream:
    """The published stream with each sample's covariance (from the solution that published it)."""

    t_gps_s: np.ndarray
    q: np.ndarray
    omega_rad_s: np.ndarray
    covariance: np.ndarray
    eci_epoch_gps_s: float | None


def stream_of(inp: SmootherInputs) -> Stream:
    """The stream samples (quaternion and rate paired by stamp) and their covariances."""
    rates = {stamp_ns(m): m.vector for m in inp.rates}
    t_ns = np.array([stamp_ns(m) for m in inp.quaternions if stamp_ns(m) in rates], dtype=np.int64)
    q = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w]
                  for m in inp.quaternions if stamp_ns(m) in rates]).reshape(-1, 4)
    w = np.array([[rates[t].x, rates[t].y, rates[t].z] for t in t_ns.tolist()]).reshape(-1, 3)
    cov = np.full((t_ns.size, 6, 6), np.nan)
    epoch = None
    for msg in inp.solutions:
        if not msg.converged:
            continue
        t0 = stamp_ns(msg)
        inside = (t_ns >= t0 + round(msg.stream_start_rel_s * 1e9)) & (t_ns < t0 + round(msg.stream_end_rel_s * 1e9) + 1)
        if inside.any():
            cov[inside] = smoother.sample(smoothed_solution_from_msg(msg), np.array([ns_to_gps_s(int(t)) for t in t_ns[inside]])).covariance
        epoch = float(msg.eci_epoch_gps_s) if epoch is None else epoch
    return Stream(np.array([ns_to_gps_s(int(t)) for t in t_ns]), q, w, cov, epoch)


def _axis_rms_deg(err_rad: np.ndarray) -> list[float]:
    e = np.degrees(np.asarray(err_rad).reshape(-1, 3))
    return [float(np.sqrt(np.mean(e[:, i] ** 2))) if e.size else math.nan for i in range(3)]


def continuity(stream: Stream, truth: score_attitude._TruthAttitude | None) -> dict[str, Any]:
    """Duplicate stamps, the largest step between consecutive samples and, with truth, that step
    beyond the true motion in sigmas (module docstring)."""
    t = stream.t_gps_s
    out: dict[str, Any] = {"samples": int(t.size), "duplicate_stamps": int(t.size - np.unique(t).size),
                           "increasing": bool(np.all(np.diff(t) > 0.0))}
    if t.size < 2:
        return {**out, "max_step_deg": math.nan, "max_excess_step_sigma": math.nan}
    step = quat.attitude_error_body_rad(stream.q[1:], stream.q[:-1])
    out["max_step_deg"] = float(np.degrees(np.max(np.linalg.norm(step, axis=1))))
    if truth is not None:
        q_true = truth.attitude(t, stream.eci_epoch_gps_s)
        true_step = quat.attitude_error_body_rad(q_true[1:], q_true[:-1])
        var = np.trace(stream.covariance[1:, :3, :3], axis1=1, axis2=2) + np.trace(stream.covariance[:-1, :3, :3], axis1=1, axis2=2)
        excess = np.linalg.norm(step - true_step, axis=1) / np.sqrt(var)
        out["max_excess_step_sigma"] = float(np.nanmax(excess))
        out["steps_beyond_true_plus_3_sigma"] = int(np.sum(np.linalg.norm(step, axis=1)
                                                           > np.linalg.norm(true_step, axis=1) + 3.0 * np.sqrt(var)))
    return out


def true_pattern_samples(inp: SmootherInputs, truth: score_attitude._TruthAttitude, eci_epoch_gps_s: float | None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The true differential phase pattern where it was seen: per ``/truth/diff_phase`` arc (mid
    sample) its body-frame line of sight and ``z_true - los^T A^T(q_true) b - line bias - lambda N``
    (the integer N by rounding: the pattern is millimetres, a cycle 19 cm), m."""
    if not inp.truth_diff_phase:
        return np.zeros((0, 3)), np.zeros(0)
    mid = [len(m.t_rel_s) // 2 for m in inp.truth_diff_phase]
    t = np.array([ns_to_gps_s(stamp_ns(m)) + float(m.t_rel_s[i]) for m, i in zip(inp.truth_diff_phase, mid, strict=True)])
    q = truth.attitude(t, eci_epoch_gps_s)
    los = np.array([np.asarray(m.los_eci, dtype=float) for m in inp.truth_diff_phase])
    u_body = quat.rotate_eci_to_body(q, los)
    b = np.array([np.asarray(m.baseline_body_m, dtype=float) for m in inp.truth_diff_phase])
    z = np.array([float(m.single_diff_range_m[i]) for m, i in zip(inp.truth_diff_phase, mid, strict=True)])
    lam = np.array([float(m.wavelength_m) for m in inp.truth_diff_phase])
    d = z - np.sum(u_body * b, axis=1) - (0.0 if math.isnan(inp.line_bias_m) else inp.line_bias_m)
    return u_body, d - lam * np.round(d / lam)


def pattern_figures(sol: smoother.SmootherSolution, u_body: np.ndarray, true_m: np.ndarray,
                    phase_centre: SingleDiffPhaseCentre | None = None) -> dict[str, Any]:
    """The estimated pattern against the true one at the seen directions ``u_body``; with the
    antennas' calibrations the smoother applied (``phase_centre``), the estimate is theirs plus
    the estimated harmonics (what the smoother's model adds to the geometric term).

    Degrees 0 and 1 are taken out of both by least squares over the seen directions (degree 0
    is the line bias, degree 1 a baseline error: neither belongs to the estimated pattern), so
    the comparison is over what the harmonics 2..L can represent and what they cannot.
    """
    if true_m.size == 0 or sol.pattern_degree < 2:
        return {"degree": int(sol.pattern_degree), "true_rms_m": math.nan, "error_rms_m": math.nan, "directions": int(true_m.size)}
    est = pattern.evaluate(sol.pattern_coefficients_m, u_body, sol.pattern_degree)
    if phase_centre is not None:
        est = est + phase_centre.single_diff_m(u_body)
    low = np.column_stack([np.ones(len(u_body)), u_body])
    t, e = (v - low @ np.linalg.lstsq(low, v, rcond=None)[0] for v in (true_m, est))
    return {"degree": int(sol.pattern_degree), "directions": int(true_m.size),
            "true_rms_m": float(np.sqrt(np.mean(t**2))), "estimate_rms_m": float(np.sqrt(np.mean(e**2))),
            "error_rms_m": float(np.sqrt(np.mean((e - t) ** 2)))}


def inertia_figures(sol: smoother.SmootherSolution, true_inertia_body_kg_m2: np.ndarray | None) -> dict[str, Any]:
    """Inertia ratios J_xx/J_zz, J_yy/J_zz and the principal-axis misalignment (rad): estimate,
    1-sigma and, given the true tensor, the truth (:func:`..attitude.smoother.dynamics_params`,
    the smoother's own parametrisation) and the error in sigmas (NaN for a term held at its prior)."""
    i = [sol.global_names.index(n) for n in smoother.DYNAMICS_NAMES]
    values, sigma = sol.global_values[i], np.sqrt(np.diag(sol.global_covariance)[i])
    out: dict[str, Any] = {"names": list(smoother.DYNAMICS_NAMES), "estimate": values.tolist(), "sigma": sigma.tolist()}
    if true_inertia_body_kg_m2 is not None:
        truth = smoother.dynamics_params(sol.nominal_inertia_kg_m2, np.asarray(true_inertia_body_kg_m2, dtype=float))
        out["truth"] = truth.tolist()
        out["error_sigma"] = ((values - truth) / np.where(sigma > 0.0, sigma, np.nan)).tolist()
    return out


@dataclass(frozen=True)
class WorldTruth:
    """What a simulated world's truth holds beyond the bag (``simulate --scenario --seed``)."""

    inertia_body_kg_m2: np.ndarray
    """True tensor in body (products of inertia from the principal-axis misalignment)."""
    scenario: Any
    world: Any

    def differential_pattern_m(self, u_body: np.ndarray) -> np.ndarray:
        """The true differential phase pattern in single-difference metres at body lines of sight
        ``u_body`` (N, 3): what antenna A's phase less antenna B's gets from their phase centres
        (``-(range_error_A - range_error_B)``, :func:`..gnss.antex.range_error_m`) and from the
        vehicle's reflectors (the direct ray's composite phase ``arg(1 + sum a_k exp(j 2 pi
        (1/2 - excess_k / lambda)))``, as :mod:`..sim.ifgen` builds the signal)."""
        from spin_att_nodes.constants import LAMBDA_L1_M
        from spin_att_nodes.gnss.antex import range_error_m
        from spin_att_nodes.sim.reflections import REFLECTION_PHASE_CYCLES, reflect
        from spin_att_nodes.sim.simulate import phase_patterns

        sc, an = self.scenario, self.scenario.antennas
        boresight = np.asarray(an.boresight_body, dtype=float)
        patterns = phase_patterns(sc, self.world)
        mp = sc.errors.vehicle_multipath
        out = np.zeros(len(u_body))
        for a, sign in ((0, 1.0), (1, -1.0)):
            if patterns is not None:
                out -= sign * range_error_m(patterns[a], u_body, boresight)
            gain = np.ones(len(u_body), dtype=complex)
            for refl in (mp.reflectors if mp.enabled else ()):
                ray = reflect(self.world.antenna_positions_body_m[a], u_body, refl, mp.reflection_coefficient, boresight,
                              an.gain_rolloff_db_at_90_deg)
                gain += ray.relative_amplitude * np.exp(2j * np.pi * (REFLECTION_PHASE_CYCLES - ray.excess_path_m / LAMBDA_L1_M))
            out += sign * LAMBDA_L1_M * np.angle(gain) / (2.0 * np.pi)
        return out


def world_truth(scenario: str, seed: int | None) -> WorldTruth:
    """The drawn truth of a simulated world (:func:`..sim.world.draw_world`), which the bag does not carry."""
    from spin_att_nodes.sim.scenario import load_scenario
    from spin_att_nodes.sim.world import draw_world

    sc = load_scenario(scenario)
    if seed is not None:
        sc = sc.replace_seed(seed)
    world = draw_world(sc)
    return WorldTruth(np.asarray(world.inertia_body_kg_m2(), dtype=float), sc, world)


def score(inp: SmootherInputs, world: WorldTruth | None = None, phase_centre: SingleDiffPhaseCentre | None = None
          ) -> dict[str, Any]:
    """The smoother's figures (module docstring; ``phase_centre``: the calibrations the smoother
    applied, for the pattern). Raises ValueError when the bag has no truth."""
    truth = score_attitude._TruthAttitude(inp.truth_attitude, inp.truth_rate, inp.truth_eci_epoch_gps_s)
    stream = stream_of(inp)
    q_true = truth.attitude(stream.t_gps_s, stream.eci_epoch_gps_s)
    e_att = quat.attitude_error_body_rad(stream.q, q_true) if stream.t_gps_s.size else np.zeros((0, 3))
    e_w = stream.omega_rad_s - truth.rate(stream.t_gps_s) if stream.t_gps_s.size else np.zeros((0, 3))
    e = np.concatenate([e_att, e_w], axis=1)
    ok = np.all(np.isfinite(stream.covariance.reshape(-1, 36)), axis=1)
    nees = np.array([float(ei @ np.linalg.solve(p, ei)) / 6.0 for ei, p in zip(e[ok], stream.covariance[ok], strict=True)])
    wrong = sum(int(float(ei[:3] @ np.linalg.solve(p[:3, :3], ei[:3])) > score_attitude.CONFIDENTLY_WRONG_SIGMA**2)
                for ei, p in zip(e[ok], stream.covariance[ok], strict=True))
    converged = [m for m in inp.solutions if m.converged]
    sols = [smoothed_solution_from_msg(m) for m in converged]
    stats = score_attitude._error_stats(e_att)
    u_body, true_pattern = true_pattern_samples(inp, truth, stream.eci_epoch_gps_s)
    if world is not None:
        true_pattern = world.differential_pattern_m(u_body)
    last = sols[-1] if sols else None
    return {
        "attitude_error_deg": stats,
        "stream_attitude_error_deg": stats,
        "rms_axis_deg": {"epoch": _axis_rms_deg(e_att), "stream": _axis_rms_deg(e_att)},
        "rate_error_deg_s": score_attitude._rate_stats(e_w, stream.covariance[ok, 3:, 3:]),
        "nees": {"mean": float(np.mean(nees)) if nees.size else math.nan, "batches": int(nees.size)},
        "batches": {"total": len(inp.solutions), "converged": len(converged), "flagged_converged": len(converged),
                    "confidently_wrong": wrong},
        "convergence_fraction": len(converged) / len(inp.solutions) if inp.solutions else math.nan,
        "predicted": {"attitude_rms_deg": score_attitude._rms_sigma_deg(stream.covariance[ok, :3, :3]),
                      "rate_rms_deg_s": score_attitude._rms_sigma_deg(stream.covariance[ok, 3:, 3:])},
        "continuity": continuity(stream, truth),
        "excluded_arcs": int(sum(m.excluded_arcs for m in converged)),
        "iterations": int(sum(m.iterations for m in converged)),
        "inertia": inertia_figures(last, world.inertia_body_kg_m2 if world else None) if last is not None else {},
        "pattern": pattern_figures(last, u_body, true_pattern, phase_centre) if last is not None else {},
    }


def crb_figures(inp: SmootherInputs, config: Any, world: WorldTruth | None = None) -> dict[str, float]:
    """The smoother's Cramér-Rao bound on this bag's single differences: its information at the
    truth (``cramer_rao_bound``, the true tensor when given, else the nominal one), sampled at
    the stream's stamps: RMS of ``sqrt(trace P)`` of the attitude (deg) and the rate (deg/s).

    ``config`` is the stage's :class:`..pipeline.smoother.SmootherConfig` (arc reduction,
    settings); segments (a lag) are bounded as one solve over the whole flight.
    """
    from spin_att_nodes.pipeline.smoother import reduce_arc, smoother_data

    arcs = [a for a in (reduce_arc(m, config) for m in inp.diff_phase) if a is not None]
    stream = stream_of(inp)
    if not arcs or stream.t_gps_s.size == 0:
        return {"attitude_rms_deg": math.nan, "rate_rms_deg_s": math.nan}
    arcs = [a for a in arcs if a.eci_epoch_gps_s == arcs[0].eci_epoch_gps_s]
    data = smoother_data(arcs)
    truth = score_attitude._TruthAttitude(inp.truth_attitude, inp.truth_rate, inp.truth_eci_epoch_gps_s)
    t = truth.t_q
    bound = smoother.cramer_rao_bound(data, config.settings(), t, truth.attitude(t, data.eci_epoch_gps_s), truth.rate(t),
                                      0.0 if math.isnan(inp.line_bias_m) else inp.line_bias_m,
                                      world.inertia_body_kg_m2 if world else None)
    cov = smoother.sample(bound, stream.t_gps_s).covariance
    return {"attitude_rms_deg": score_attitude._rms_sigma_deg(cov[:, :3, :3]),
            "rate_rms_deg_s": score_attitude._rms_sigma_deg(cov[:, 3:, 3:])}


def smoother_lines(name: str, s: dict[str, Any], crb: dict[str, float] | None = None) -> Sequence[str]:
    """The lines ``score-attitude`` prints for the smoother."""
    def f(v: Any, spec: str = ".4f") -> str:
        return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)

    a, r = s["attitude_error_deg"], s["rate_error_deg_s"]
    lines = [
        f"{name}: attitude rms {f(a['rms_total'])} deg (covariance predicts {f(s['predicted']['attitude_rms_deg'])}"
        + (f", Cramer-Rao bound {f(crb['attitude_rms_deg'])}" if crb else "") + "), "
        f"rate rms {f(r['rms'])} deg/s (predicts {f(r['predicted_rms'])}"
        + (f", Cramer-Rao bound {f(crb['rate_rms_deg_s'])}" if crb else "") + "), "
        f"NEES {f(s['nees']['mean'], '.2f')} over {s['nees']['batches']} samples, "
        f"{s['batches']['converged']}/{s['batches']['total']} solutions converged",
    ]
    c = s["continuity"]
    lines.append(f"{name} stream: {c['samples']} samples, {c['duplicate_stamps']} duplicate stamps, max step "
                 f"{f(c['max_step_deg'])} deg, max step beyond the true motion {f(c.get('max_excess_step_sigma'), '.2f')} sigma")
    ir = s.get("inertia") or {}
    if ir:
        truth = ir.get("truth")
        labels = ("Jxx/Jzz", "Jyy/Jzz", "axis misalignment x deg", "y deg", "z deg")
        scale = (1.0, 1.0, *(3 * (math.degrees(1.0),)))
        lines.append(f"{name} inertia: " + ", ".join(
            f"{k} {ir['estimate'][i] * scale[i]:.4f} +- {ir['sigma'][i] * scale[i]:.4f}"
            + (f" (truth {truth[i] * scale[i]:.4f}, {ir['error_sigma'][i]:+.2f} sigma)" if truth else "")
            for i, k in enumerate(labels)))
    p = s.get("pattern") or {}
    if p.get("degree", 0) >= 2:
        lines.append(f"{name} phase pattern (degrees 2..{p['degree']}): error rms {f(1e3 * p['error_rms_m'], '.3f')} mm, "
                     f"true pattern rms {f(1e3 * p['true_rms_m'], '.3f')} mm over {p['directions']} seen directions")
    lines.append(f"{name} arcs excluded: {s['excluded_arcs']}, iterations {s['iterations']}")
    return lines
