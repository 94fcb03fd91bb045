"""The attitude score on hand-made truth and batches with known errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.typestore import header, msg_type
from spin_att_nodes.scoring.attitude import ScoringInputs, score

T0_NS = 1_325_034_000 * 10**9
W_TRUE = np.array([0.0, 0.0, 2.0])


def _q_true(t_s: np.ndarray) -> np.ndarray:
    return quat.from_rotation_vector(W_TRUE[None] * t_s[:, None])


def _truth() -> ScoringInputs:
    t = np.arange(0, 201) * 0.05
    q = _q_true(t)
    qs, ws = [], []
    for ti, qi in zip(t, q):
        h = header(T0_NS + int(round(ti * 1e9)), "eci")
        qs.append(msg_type("geometry_msgs/msg/QuaternionStamped")(header=h, quaternion=msg_type("geometry_msgs/msg/Quaternion")(x=qi[0], y=qi[1], z=qi[2], w=qi[3])))
        ws.append(msg_type("geometry_msgs/msg/Vector3Stamped")(header=h, vector=msg_type("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=2.0)))
    return ScoringInputs(truth_attitude=qs, truth_rate=ws, line_bias_m=0.0)


def _batch(t_s: float, err_rad: np.ndarray, err_w: np.ndarray, sigma: float, converged: bool = True) -> object:
    q = quat.multiply(_q_true(np.array([t_s]))[0], quat.from_rotation_vector(err_rad))
    w = W_TRUE + err_w
    cov = np.diag([sigma**2] * 3 + [(sigma / 10) ** 2] * 3).reshape(-1)
    return msg_type("spin_att_msgs/msg/AttitudeBatch")(
        header=header(T0_NS + int(round(t_s * 1e9)), "eci"), eci_epoch_gps_s=0.0, window_start_rel_s=0.0, window_end_rel_s=6.0,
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
    # NEES/6 per batch: (1 + (1e-3 / (d/10))^2)/6 and (4 + (2e-3 / (d/10))^2)/6.
    s_w = d / 10
    expected = ((1 + (1e-3 / s_w) ** 2) / 6 + (4 + (2e-3 / s_w) ** 2) / 6) / 2
    assert fig["nees"]["mean"] == pytest.approx(expected, rel=1e-6)
    assert fig["restarts"]["mean"] == 8.0
