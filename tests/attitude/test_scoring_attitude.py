"""The attitude score on hand-made truth and batches with known errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.typestore import header, msg_type
from spin_att_nodes.scoring.attitude import (
    ScoringInputs,
    crb_sigma_m,
    noisy_diff_phase_from_truth,
    predicted_accuracy,
    score,
)

T0_NS = 1_325_034_000 * 10**9
W_TRUE = np.array([0.0, 0.0, 2.0])


def _q_true(t_s: np.ndarray) -> np.ndarray:
    return quat.from_rotation_vector(W_TRUE[None] * t_s[:, None])


def _truth() -> ScoringInputs:
    t = np.arange(0, 201) * 0.05
    q = _q_true(t)
    qs, ws = [], []
    for ti, qi in zip(t, q, strict=True):
        h = header(T0_NS + round(ti * 1e9), "eci")
        quaternion = msg_type("geometry_msgs/msg/Quaternion")(x=qi[0], y=qi[1], z=qi[2], w=qi[3])
        qs.append(msg_type("geometry_msgs/msg/QuaternionStamped")(header=h, quaternion=quaternion))
        ws.append(msg_type("geometry_msgs/msg/Vector3Stamped")(header=h, vector=msg_type("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=2.0)))
    return ScoringInputs(truth_attitude=qs, truth_rate=ws, line_bias_m=0.0)


def _batch(t_s: float, err_rad: np.ndarray, err_w: np.ndarray, sigma: float, converged: bool = True) -> object:
    q = quat.multiply(_q_true(np.array([t_s]))[0], quat.from_rotation_vector(err_rad))
    w = W_TRUE + err_w
    cov = np.diag([sigma**2] * 3 + [(sigma / 10) ** 2] * 3).reshape(-1)
    return msg_type("spin_att_msgs/msg/AttitudeBatch")(
        header=header(T0_NS + round(t_s * 1e9), "eci"), eci_epoch_gps_s=0.0, window_start_rel_s=0.0, window_end_rel_s=6.0,
        q0=msg_type("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3]),
        omega0_body_rad_s=msg_type("geometry_msgs/msg/Vector3")(x=w[0], y=w[1], z=w[2]),
        covariance=cov, delta_rho0_m=0.0, arc_prns=np.zeros(0, np.uint8), arc_ids=np.zeros(0, np.uint32),
        integer_ambiguities=np.zeros(0, np.int32), reference_prn=0, cost=1.0, iterations=3, restarts=8, ratio=1.0,
        success_rate=1.0, num_measurements=100, num_satellites=8, converged=converged, status_reason="",
    )


def test_known_errors() -> None:
    inp = _truth()
    d = math.radians(0.1)
    inp.batches = [
        _batch(0.013, np.array([d, 0.0, 0.0]), np.array([0.0, 0.0, 1e-3]), sigma=d),
        _batch(4.0, np.array([0.0, 0.0, 2 * d]), np.array([0.0, 2e-3, 0.0]), sigma=d),
        _batch(8.0, np.array([0.1, 0.0, 0.0]), np.zeros(3), sigma=d),  # 5.7 deg: flagged, not converged to truth
        _batch(9.0, np.zeros(3), np.zeros(3), sigma=d, converged=False),
    ]
    fig = score(inp)
    assert fig["batches"] == {"total": 4, "converged": 2, "flagged_converged": 3}
    assert fig["convergence_fraction"] == 0.5
    att = fig["attitude_error_deg"]
    assert att["rms_total"] == pytest.approx(math.sqrt((0.1**2 + 0.2**2) / 2), rel=1e-6)
    assert att["rms_transverse"] == pytest.approx(math.sqrt(0.1**2 / 2), rel=1e-6)
    assert att["rms_spin_axis"] == pytest.approx(math.sqrt(0.2**2 / 2), rel=1e-6)
    assert att["max_total"] == pytest.approx(0.2, rel=1e-6)
    assert fig["rate_error_deg_s"]["rms"] == pytest.approx(math.degrees(math.sqrt((1e-6 + 4e-6) / 2)), rel=1e-6)
    assert fig["rate_error_deg_s"]["rms_spin_axis"] == pytest.approx(math.degrees(math.sqrt(1e-6 / 2)), rel=1e-6)
    assert fig["rate_error_deg_s"]["rms_transverse"] == pytest.approx(math.degrees(math.sqrt(4e-6 / 2)), rel=1e-6)
    # the covariances' prediction: 3 rate sigmas of d / 10 in each converged batch
    assert fig["rate_error_deg_s"]["predicted_rms"] == pytest.approx(math.degrees(math.sqrt(3) * d / 10), rel=1e-6)
    # truth-free: the 3 batches flagged converged, each sqrt(trace P) = sqrt(3) sigma
    pred = predicted_accuracy(inp.batches)
    assert pred["batches"] == 3
    assert pred["attitude_rms_deg"] == pytest.approx(math.degrees(math.sqrt(3) * d), rel=1e-6)
    assert pred["rate_rms_deg_s"] == pytest.approx(math.degrees(math.sqrt(3) * d / 10), rel=1e-6)
    # NEES/6 per batch: (1 + (1e-3 / (d/10))^2)/6 and (4 + (2e-3 / (d/10))^2)/6.
    s_w = d / 10
    expected = ((1 + (1e-3 / s_w) ** 2) / 6 + (4 + (2e-3 / s_w) ** 2) / 6) / 2
    assert fig["nees"]["mean"] == pytest.approx(expected, rel=1e-6)
    assert fig["restarts"]["mean"] == 8.0


def _truth_arc(burst: int, prn: int) -> object:
    t = np.arange(23) * 1e-3
    return msg_type("spin_att_msgs/msg/DiffPhase")(
        header=header(T0_NS + burst * 500_000_000, "eci"), burst_index=burst, prn=prn, antenna_a="A", antenna_b="B",
        baseline_body_m=np.array([0.3, 0.0, 0.0]), arc_id=burst, eci_epoch_gps_s=0.0, wavelength_m=0.19, t_rel_s=t,
        single_diff_range_m=0.1 + 0.5 * t, sigma_m=np.zeros(t.size), los_eci=np.array([0.0, 0.0, 1.0]),
        half_cycle_corrected=False, status_reason="",
    )


def _truth_track(burst: int, antenna: str, prn: int, cn0_dbhz: float, status: int = 0) -> object:
    z = np.zeros(23)
    return msg_type("spin_att_msgs/msg/SatTrack")(
        header=header(T0_NS, antenna), burst_index=burst, antenna_id=antenna, prn=prn, status=status, status_reason="",
        cn0_dbhz=cn0_dbhz, t_rel_s=np.arange(23) * 1e-3, carrier_phase_cycles=z, carrier_phase_sigma_cycles=z,
        doppler_hz=z, doppler_sigma_hz=z, doppler_rate_hz_s=z, doppler_rate_sigma_hz_s=z, code_phase_chips=z,
        code_phase_sigma_chips=z, amplitude=z, amplitude_sigma=z, data_bits=np.zeros(23, np.int8),
    )


def test_crb_sigma_of_a_single_difference() -> None:
    arcs = [_truth_arc(0, 5), _truth_arc(1, 5)]
    tracks = {(0, "A", 5): _truth_track(0, "A", 5, 40.0), (0, "B", 5): _truth_track(0, "B", 5, 43.0),
              (1, "A", 5): _truth_track(1, "A", 5, 40.0), (1, "B", 5): _truth_track(1, "B", 5, 0.0, status=2)}
    sigma = crb_sigma_m(arcs, tracks, loss_db=0.0)
    # 22 ms bursts: var = 1 / (2 C/N0 T) rad^2 per antenna, 1e4 and 10^4.3 Hz
    var = 1 / (2 * 1e4 * 0.022) + 1 / (2 * 10**4.3 * 0.022)
    assert sigma[0] == pytest.approx(0.19 / (2 * math.pi) * math.sqrt(var), rel=1e-9)
    assert math.isnan(sigma[1])  # antenna B does not see the satellite
    assert crb_sigma_m(arcs[:1], tracks, loss_db=3.0)[0] == pytest.approx(sigma[0] * 10 ** (3.0 / 20), rel=1e-9)


def test_noise_fully_correlated_within_an_arc_is_one_draw_per_arc() -> None:
    arcs = [_truth_arc(b, 7) for b in range(400)]
    sigmas = np.where(np.arange(400) % 2 == 0, 0.001, 0.004)
    out = noisy_diff_phase_from_truth(arcs, sigmas, np.random.default_rng(0), correlation_time_s=math.inf)
    err = np.array([np.asarray(o.single_diff_range_m) - np.asarray(a.single_diff_range_m) for o, a in zip(out, arcs, strict=True)])
    err -= 0.19 * np.round(err[:, :1] / 0.19)  # the random integer per arc
    assert np.ptp(err, axis=1).max() < 1e-12  # constant over each arc
    assert [float(o.sigma_m[0]) for o in out[:2]] == [0.001, 0.004]
    assert np.std(err[::2, 0]) == pytest.approx(0.001, rel=0.15)
    assert np.std(err[1::2, 0]) == pytest.approx(0.004, rel=0.15)


def test_score_attitude_cli_from_truth_at_the_crb(capsys: pytest.CaptureFixture[str]) -> None:
    """The perfect-tracker floor on the fixture bag: every batch converges, the covariances
    predict a rate error of the size seen, and the floor is below what the noisier tracker gives."""
    import json
    from pathlib import Path

    from spin_att_nodes.cli import main

    small = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
    assert main(["score-attitude", str(small), "--from-truth-crb", "--json"]) == 0
    fig = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert fig["batches"]["total"] == fig["batches"]["converged"] >= 1
    rate = fig["rate_error_deg_s"]
    assert 0.0 < rate["predicted_rms"] < 0.2
    assert 0.0 < rate["rms"] < 3.0 * rate["predicted_rms"]
    assert main(["score-attitude", str(small), "--from-truth", "0.003", "--json"]) == 0
    noisier = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rate_error_deg_s"]["predicted_rms"]
    assert noisier > rate["predicted_rms"]  # 3 mm per sample is worse than the CRB of 35-45 dB-Hz


def test_truth_is_compared_in_the_solutions_eci_frame() -> None:
    """A batch in eci of epoch 0 against truth in eci of epoch 600 s: rotated, no error; with the
    truth's epoch unknown the frames would differ by OMEGA_E * 600 s = 2.5 deg about the Earth's axis."""
    import dataclasses

    from spin_att_nodes.constants import OMEGA_EARTH_RAD_S
    from spin_att_nodes.gnss.frames import eci_epoch_change_quaternion

    inp = _truth()  # its quaternions are taken to be in eci(600 s)
    t0 = 3.0
    q_true_e0 = quat.multiply(eci_epoch_change_quaternion(600.0, 0.0), _q_true(np.array([t0]))[0])
    b = _batch(t0, np.zeros(3), np.zeros(3), sigma=math.radians(0.1))  # eci_epoch_gps_s = 0
    b.q0 = msg_type("geometry_msgs/msg/Quaternion")(*q_true_e0)
    inp.batches = [b]
    unknown = score(inp, converged_deg=5.0)["attitude_error_deg"]["rms_total"]
    assert unknown == pytest.approx(math.degrees(OMEGA_EARTH_RAD_S * 600.0), rel=1e-3)
    inp.truth_diff_phase = [dataclasses.replace(_truth_arc(0, 5), eci_epoch_gps_s=600.0)]
    assert score(inp)["attitude_error_deg"]["rms_total"] < 1e-6
