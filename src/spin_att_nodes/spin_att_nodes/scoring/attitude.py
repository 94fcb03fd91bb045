"""Score ``/attitude/*`` against ``/truth/*`` (issue 5's figures). Reads truth: scoring only.

Per batch flagged converged, at its epoch t0 (where its covariance applies):

* attitude error ``dtheta = attitude_error_body_rad(q0, q_true(t0))`` (body frame, z = spin
  axis): ``rms_total``, ``rms_transverse`` (x, y), ``rms_spin_axis`` (z), ``max_total``, deg;
* rate error ``omega0 - omega_true(t0)``: RMS of its norm, of its transverse (x, y) and
  spin-axis (z) parts, deg/s;
* NEES ``e^T P^-1 e / 6`` of e = (dtheta, domega), averaged (1 for an honest covariance);
* ``per_batch``: each batch's total attitude error, rate error norm and NEES.

Every batch the estimator flags converged counts in the accuracy figures and the NEES (none is
left out for being far from the truth); the convergence fraction is over all batches. A batch
whose attitude error exceeds 3 sigma of its own covariance (Mahalanobis distance
``sqrt(dtheta^T P_att^-1 dtheta) > 3``) is *confidently wrong*: counted in
``batches.confidently_wrong``. The
20 Hz histories are scored too (``stream_attitude_error_deg``). Integers: in batches flagged
converged whose ratio passes ``ratio_threshold``, each arc's integer relative to the
reference arc is checked against the truth one: with meas = truth + lambda k + noise
(tracker integers k) and truth = los^T A^T(q_true) b + line_bias + lambda N,
``n_true = (k + N) - (k + N)_ref``.

:func:`noisy_diff_phase_from_truth` turns ``/truth/diff_phase`` into measurements (correlated
noise of a given sigma and a random integer per arc), to test the estimator alone.
:func:`crb_sigma_m` gives each arc the sigma of a receiver at the per-burst Cramér-Rao bound,
for the accuracy floor of the batch with a perfect tracker (``score-attitude --from-truth-crb``).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.gnss.frames import eci_epoch_change_quaternion
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import ns_to_gps_s
from spin_att_nodes.io.typestore import msg_type, stamp_ns

TOPICS = (
    "/attitude/batch",
    "/attitude/quaternion",
    "/gnss/diff_phase",
    "/truth/attitude",
    "/truth/angular_velocity",
    "/truth/diff_phase",
    "/truth/line_bias",
)


TWO_BIT_LOSS_DB = 0.549
"""Correlation SNR loss of a {-3,-1,1,3} quantiser at a 1-sigma threshold, the default front end
(Van Vleck; Kaplan & Hegarty 5.4; tests/sim/test_sim_ifgen.py computes it)."""


@dataclass
class ScoringInputs:
    """Everything the score needs, as typestore messages."""

    batches: list[Any] = field(default_factory=list)
    quaternions: list[Any] = field(default_factory=list)
    diff_phase: list[Any] = field(default_factory=list)
    truth_attitude: list[Any] = field(default_factory=list)
    truth_rate: list[Any] = field(default_factory=list)
    truth_diff_phase: list[Any] = field(default_factory=list)
    line_bias_m: float = math.nan

    @property
    def truth_eci_epoch_gps_s(self) -> float | None:
        """The eci epoch of ``/truth/*`` (carried by ``/truth/diff_phase``), None if unknown."""
        return float(self.truth_diff_phase[0].eci_epoch_gps_s) if self.truth_diff_phase else None


def read_inputs(bag: str | Path) -> ScoringInputs:
    """Collect the scoring topics of ``bag``."""
    inp = ScoringInputs()
    slots = {
        "/attitude/batch": inp.batches,
        "/attitude/quaternion": inp.quaternions,
        "/gnss/diff_phase": inp.diff_phase,
        "/truth/attitude": inp.truth_attitude,
        "/truth/angular_velocity": inp.truth_rate,
        "/truth/diff_phase": inp.truth_diff_phase,
    }
    with BagReader(bag) as reader:
        for topic, _, _, msg in reader.messages(TOPICS):
            if topic == "/truth/line_bias":
                inp.line_bias_m = float(msg.data)
            else:
                slots[topic].append(msg)
    return inp


class _TruthAttitude:
    """Slerp of /truth/attitude and linear interpolation of /truth/angular_velocity.

    The truth attitude is in eci of ``eci_epoch_gps_s``; :meth:`attitude` gives it in eci of any
    other epoch (a solution's ``eci_epoch_gps_s``), so frames of different epochs are never mixed.
    """

    def __init__(self, att: list[Any], rate: list[Any], eci_epoch_gps_s: float | None = None) -> None:
        if not att or not rate:
            raise ValueError("score-attitude: the bag has no /truth/attitude or /truth/angular_velocity")
        self.t_q = np.array([ns_to_gps_s(stamp_ns(m)) for m in att])
        # Consecutive quaternions share a hemisphere so interpolation takes the short way.
        self.q = quat.same_hemisphere(np.array([_q(m.quaternion) for m in att]))
        self.t_w = np.array([ns_to_gps_s(stamp_ns(m)) for m in rate])
        self.w = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in rate])
        self.eci_epoch_gps_s = eci_epoch_gps_s

    def attitude(self, t: np.ndarray, eci_epoch_gps_s: float | None = None) -> np.ndarray:
        """Truth quaternions at ``t``, in eci of ``eci_epoch_gps_s`` (None: the truth's own)."""
        q = quat.slerp_history(self.t_q, self.q, t)
        if eci_epoch_gps_s is None or self.eci_epoch_gps_s is None or eci_epoch_gps_s == self.eci_epoch_gps_s:
            return q
        return quat.multiply(eci_epoch_change_quaternion(self.eci_epoch_gps_s, eci_epoch_gps_s), q)

    def rate(self, t: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, self.t_w, self.w[:, k]) for k in range(3)], axis=1)


def solution_eci_epoch(batches: list[Any]) -> float | None:
    """The eci epoch of a solution's quaternions (its batches'), None without batches."""
    return float(batches[0].eci_epoch_gps_s) if batches else None


def _q(msg_q: Any) -> np.ndarray:
    return np.array([msg_q.x, msg_q.y, msg_q.z, msg_q.w], dtype=float)


def _error_stats(err_rad: np.ndarray) -> dict[str, float]:
    e = np.degrees(err_rad.reshape(-1, 3))
    if e.size == 0:
        return {"rms_total": math.nan, "rms_transverse": math.nan, "rms_spin_axis": math.nan, "max_total": math.nan}
    total = np.linalg.norm(e, axis=1)
    return {
        "rms_total": float(np.sqrt(np.mean(total**2))),
        "rms_transverse": float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))),
        "rms_spin_axis": float(np.sqrt(np.mean(e[:, 2] ** 2))),
        "max_total": float(np.max(total)),
    }


def _rms_sigma_deg(cov: np.ndarray) -> float:
    """RMS over covariances (..., 3, 3) of ``sqrt(trace P)``, rad -> deg."""
    return float(np.degrees(np.sqrt(np.mean(np.trace(cov, axis1=-2, axis2=-1)))))


def _rate_stats(err_rad_s: np.ndarray, cov_rad2_s2: np.ndarray) -> dict[str, float]:
    """RMS rate errors, and ``predicted_rms``: what the batches' own covariances (..., 3, 3) predict."""
    e = np.degrees(err_rad_s.reshape(-1, 3))
    if e.size == 0:
        return {"rms": math.nan, "rms_transverse": math.nan, "rms_spin_axis": math.nan, "predicted_rms": math.nan}
    return {
        "rms": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
        "rms_transverse": float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))),
        "rms_spin_axis": float(np.sqrt(np.mean(e[:, 2] ** 2))),
        "predicted_rms": _rms_sigma_deg(cov_rad2_s2),
    }


def _true_integers(
    batch: Any, meas: dict[tuple[int, int], Any], truth: dict[tuple[int, int], Any], ref: _TruthAttitude,
    line_bias_m: float,
) -> np.ndarray | None:
    """Truth integers of a batch's arcs relative to its reference arc (first), or None if unknown."""
    n = []
    for prn, arc_id in zip(batch.arc_prns, batch.arc_ids, strict=True):
        m, tr = meas.get((int(prn), int(arc_id))), truth.get((int(prn), int(arc_id)))
        if m is None or tr is None:
            return None
        t_m = ns_to_gps_s(stamp_ns(m)) + np.asarray(m.t_rel_s)
        t_tr = ns_to_gps_s(stamp_ns(tr)) + np.asarray(tr.t_rel_s)
        tr_at_m = np.interp(t_m, t_tr, np.asarray(tr.single_diff_range_m))
        k_float = np.mean((np.asarray(m.single_diff_range_m) - tr_at_m) / m.wavelength_m)
        q_t = ref.attitude(t_m[len(t_m) // 2 : len(t_m) // 2 + 1])[0]
        geom = float(np.asarray(tr.los_eci) @ quat.rotation_matrix(q_t) @ np.asarray(tr.baseline_body_m))
        n_float = (tr_at_m[len(t_m) // 2] - line_bias_m - geom) / tr.wavelength_m
        if abs(k_float - round(k_float)) > 0.25 or abs(n_float - round(n_float)) > 0.25:
            n.append(math.nan)  # a half-cycle (or worse) error: no valid integer exists
        else:
            n.append(round(k_float) + round(n_float))
    arr = np.array(n, dtype=float)
    return arr - arr[0]


CONFIDENTLY_WRONG_SIGMA = 3.0


def score(inp: ScoringInputs, ratio_threshold: float = 3.0) -> dict[str, Any]:
    """The issue-5 figures as a nested dict (see the module docstring)."""
    truth = _TruthAttitude(inp.truth_attitude, inp.truth_rate, inp.truth_eci_epoch_gps_s)
    flagged = [b for b in inp.batches if b.converged]
    errs, rates, rate_covs, nees = [], [], [], []
    wrong = 0
    for b in flagged:
        t0 = np.array([ns_to_gps_s(stamp_ns(b))])
        e_att = quat.attitude_error_body_rad(_q(b.q0), truth.attitude(t0, float(b.eci_epoch_gps_s))[0])
        e_w = np.array([b.omega0_body_rad_s.x, b.omega0_body_rad_s.y, b.omega0_body_rad_s.z]) - truth.rate(t0)[0]
        e = np.concatenate([e_att, e_w])
        cov = np.asarray(b.covariance, dtype=float).reshape(6, 6)
        errs.append(e_att)
        rates.append(e_w)
        rate_covs.append(cov[3:, 3:])
        nees.append(float(e @ np.linalg.solve(cov, e)) / 6.0)
        wrong += int(float(e_att @ np.linalg.solve(cov[:3, :3], e_att)) > CONFIDENTLY_WRONG_SIGMA**2)
    stream_err: np.ndarray | list[float] = []
    if inp.quaternions:
        t = np.array([ns_to_gps_s(stamp_ns(m)) for m in inp.quaternions])
        q = np.array([_q(m.quaternion) for m in inp.quaternions])
        stream_err = quat.attitude_error_body_rad(q, truth.attitude(t, solution_eci_epoch(inp.batches)))
    meas = {(int(m.prn), int(m.arc_id)): m for m in inp.diff_phase}
    tru = {(int(m.prn), int(m.arc_id)): m for m in inp.truth_diff_phase}
    checked = good = passing = 0
    for b in flagged:
        if not b.ratio >= ratio_threshold:
            continue
        passing += 1
        n_true = _true_integers(b, meas, tru, truth, inp.line_bias_m)
        if n_true is None:
            continue
        checked += n_true.size - 1
        good += int(np.sum(n_true[1:] == np.asarray(b.integer_ambiguities)[1:]))
    n_total = len(inp.batches)
    return {
        "attitude_error_deg": _error_stats(np.array(errs)),
        "rate_error_deg_s": _rate_stats(np.array(rates), np.array(rate_covs).reshape(-1, 3, 3)),
        "stream_attitude_error_deg": _error_stats(np.asarray(stream_err)),
        "batches": {"total": n_total, "converged": len(flagged), "flagged_converged": len(flagged),
                    "confidently_wrong": wrong},
        "convergence_fraction": (len(flagged) / n_total) if n_total else math.nan,
        "nees": {"mean": float(np.mean(nees)) if nees else math.nan, "batches": len(nees)},
        "ambiguity": {"success_rate": good / checked if checked else math.nan, "arcs_checked": checked, "batches_passing_ratio": passing},
        "restarts": {"mean": float(np.mean([b.restarts for b in flagged])) if flagged else math.nan},
        "iterations": {"mean": float(np.mean([b.iterations for b in flagged])) if flagged else math.nan},
        "per_batch": {  # the batches converged to the truth, in bag order (campaign CDFs and NEES histograms)
            "attitude_error_deg": [float(np.degrees(np.linalg.norm(e))) for e in errs],
            "rate_error_deg_s": [float(np.degrees(np.linalg.norm(w))) for w in rates],
            "nees": nees,
        },
    }


def predicted_accuracy(batches: Iterable[Any]) -> dict[str, float | int]:
    """What the batches flagged converged claim, from their covariances alone (no truth needed):
    RMS over batches of ``sqrt(trace P)`` of the attitude (deg) and of the rate (deg/s)."""
    covs = np.array([np.asarray(b.covariance, dtype=float).reshape(6, 6) for b in batches if b.converged]).reshape(-1, 6, 6)
    if covs.shape[0] == 0:
        return {"attitude_rms_deg": math.nan, "rate_rms_deg_s": math.nan, "batches": 0}
    return {"attitude_rms_deg": _rms_sigma_deg(covs[:, :3, :3]), "rate_rms_deg_s": _rms_sigma_deg(covs[:, 3:, 3:]),
            "batches": int(covs.shape[0])}


def noisy_diff_phase_from_truth(
    truth_msgs: Iterable[Any], sigma_m: float | Sequence[float], rng: np.random.Generator, correlation_time_s: float = 0.004
) -> list[Any]:
    """``/truth/diff_phase`` -> DiffPhase measurements: a random integer per arc plus Gauss-Markov
    noise of marginal sigma ``sigma_m`` (one value, or one per message) and correlation
    ``exp(-|dt| / correlation_time_s)`` (white for 0, one value per arc for ``math.inf``), the
    error model the attitude stage assumes."""
    cls = msg_type("spin_att_msgs/msg/DiffPhase")
    msgs = list(truth_msgs)
    sigmas = np.broadcast_to(np.asarray(sigma_m, dtype=float), (len(msgs),))
    out = []
    for m, sigma in zip(msgs, sigmas, strict=True):
        z = np.asarray(m.single_diff_range_m, dtype=float)
        t = np.asarray(m.t_rel_s, dtype=float)
        k = int(rng.integers(-50, 51))
        white = rng.standard_normal(z.size)
        noise = np.empty(z.size)
        for i in range(z.size):
            rho = math.exp(-(t[i] - t[i - 1]) / correlation_time_s) if i and correlation_time_s > 0.0 else 0.0
            noise[i] = rho * noise[i - 1] + math.sqrt(1.0 - rho * rho) * white[i] if i else white[i]
        noisy = z + m.wavelength_m * k + sigma * noise
        fields = {name: getattr(m, name) for name in m.__dataclass_fields__ if name != "__msgtype__"}
        fields.update(single_diff_range_m=noisy, sigma_m=np.full(z.size, sigma))
        out.append(cls(**fields))
    return out


def crb_sigma_m(
    truth_diff: Iterable[Any], truth_tracks: Mapping[tuple[int, str, int], Any], loss_db: float = TWO_BIT_LOSS_DB
) -> np.ndarray:
    """Per ``/truth/diff_phase`` arc: the sigma of its burst-mean single difference at the
    Cramér-Rao bound, from both antennas' true C/N0 (``/truth/tracks``, keyed by
    (burst_index, antenna_id, prn)), m; NaN where an antenna does not see the satellite.

    Each antenna's mid-burst phase (frequency unknown or not) is bounded by
    ``var = 1 / (2 L C/N0 T)`` rad^2 (``L`` the quantiser loss, ``T`` the burst length, the truth
    track's span), and the antennas' thermal noise is independent:
    ``sigma = lambda / (2 pi) sqrt(var_A + var_B)``.
    """
    loss = 10.0 ** (-loss_db / 10.0)
    out = []
    for m in truth_diff:
        var = 0.0
        for antenna in (m.antenna_a, m.antenna_b):
            tr = truth_tracks.get((int(m.burst_index), str(antenna), int(m.prn)))
            if tr is None or int(tr.status) != 0 or not tr.cn0_dbhz > 0.0 or len(tr.t_rel_s) < 2:
                var = math.nan
                break
            t_burst_s = float(tr.t_rel_s[-1] - tr.t_rel_s[0])
            var += 1.0 / (2.0 * loss * 10.0 ** (float(tr.cn0_dbhz) / 10.0) * t_burst_s)
        out.append(float(m.wavelength_m) / (2.0 * math.pi) * math.sqrt(var))
    return np.array(out)
