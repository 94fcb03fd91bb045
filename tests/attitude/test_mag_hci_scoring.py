"""The solutions table: known injected errors per solution and axis come back; the report
extension adds ``solutions`` and its figure, or a note without truth."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.bag import BagWriter
from spin_att_nodes.io.gpstime import gps_to_ros_ns
from spin_att_nodes.io.typestore import header, msg_type
from spin_att_nodes.report.mag_hci import extend
from spin_att_nodes.scoring.mag_hci import score_solutions, table

T0_NS = 1_325_000_000 * 1_000_000_000
ERRORS_DEG = {"gps": (0.1, 0.0, 0.0), "mag_hci": (0.0, 0.0, 0.3), "joint": (0.0, 0.05, 0.0)}
TOPICS = {"gps": "/attitude", "mag_hci": "/attitude/mag_hci", "joint": "/attitude/joint"}


def _q_msg(q: np.ndarray) -> object:
    return msg_type("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3])


def _write(bag: Path, with_truth: bool) -> None:
    t = np.arange(0.0, 10.0, 0.05)
    w = np.array([0.01, -0.02, 1.88])
    q_true = quat.normalize(quat.multiply(quat.from_rotation_vector(np.array([0.3, -0.2, 0.1])),
                                          quat.from_rotation_vector(t[:, None] * w[None])))
    qs, vs = msg_type("geometry_msgs/msg/QuaternionStamped"), msg_type("geometry_msgs/msg/Vector3Stamped")
    v3 = msg_type("geometry_msgs/msg/Vector3")
    with BagWriter(bag) as writer:
        for i, ti in enumerate(t):
            t_ns = T0_NS + round(ti * 1e9)
            if with_truth:
                writer.write("/truth/attitude", "geometry_msgs/msg/QuaternionStamped",
                             qs(header=header(t_ns, "eci"), quaternion=_q_msg(q_true[i])), gps_to_ros_ns(t_ns))
                writer.write("/truth/angular_velocity", "geometry_msgs/msg/Vector3Stamped",
                             vs(header=header(t_ns, "body"), vector=v3(x=w[0], y=w[1], z=w[2])), gps_to_ros_ns(t_ns))
            for name, err in ERRORS_DEG.items():
                q = quat.multiply(q_true[i], quat.from_rotation_vector(np.radians(np.array(err))))
                writer.write(f"{TOPICS[name]}/quaternion", "geometry_msgs/msg/QuaternionStamped",
                             qs(header=header(t_ns, "eci"), quaternion=_q_msg(q)), gps_to_ros_ns(t_ns))
                if i % 40 == 20:  # a batch epoch every 2 s, covariance (0.1 deg, 0.01 rad/s)^2
                    batch = msg_type("spin_att_msgs/msg/AttitudeBatch")(
                        header=header(t_ns, "eci"), q0=_q_msg(q), omega0_body_rad_s=v3(x=w[0], y=w[1], z=w[2]),
                        covariance=np.diag([np.radians(0.1) ** 2] * 3 + [1e-4] * 3).reshape(-1), converged=True,
                        eci_epoch_gps_s=0.0, window_start_rel_s=-3.0, window_end_rel_s=3.0, delta_rho0_m=np.nan,
                        arc_prns=np.zeros(0, np.uint8), arc_ids=np.zeros(0, np.uint32),
                        integer_ambiguities=np.zeros(0, np.int32), reference_prn=0, cost=0.0, iterations=1,
                        restarts=1, ratio=np.nan, success_rate=np.nan, num_measurements=10, num_satellites=0,
                        status_reason="")
                    writer.write(f"{TOPICS[name]}/batch", "spin_att_msgs/msg/AttitudeBatch", batch, gps_to_ros_ns(t_ns))


def test_injected_errors_per_solution_and_axis(tmp_path: Path) -> None:
    _write(tmp_path / "bag", with_truth=True)
    sol = score_solutions(tmp_path / "bag")
    assert list(sol) == ["gps", "mag_hci", "joint"]
    for name, err in ERRORS_DEG.items():
        np.testing.assert_allclose(sol[name]["rms_axis_deg"]["epoch"], err, atol=1e-6)
        np.testing.assert_allclose(sol[name]["rms_axis_deg"]["stream"], err, atol=1e-6)
        assert sol[name]["batches"] == {"total": 5, "converged": 5, "flagged_converged": 5}
        np.testing.assert_allclose(sol[name]["nees"]["mean"], (np.linalg.norm(err) / 0.1) ** 2 / 6, rtol=1e-6)
    lines = table(sol).splitlines()
    assert lines[1].split()[:5] == ["gps", "0.100", "0.100", "0.000", "0.000"]
    assert lines[2].split()[4] == "0.300"


def test_report_extension(tmp_path: Path) -> None:
    _write(tmp_path / "bag", with_truth=True)
    summary: dict = {}
    figs = extend(tmp_path / "bag", tmp_path, summary)
    assert [f.name for f in figs] == ["fig11_solutions_vs_truth.png"] and figs[0].stat().st_size > 10_000
    assert set(summary["solutions"]) == {"gps", "mag_hci", "joint"}
    assert summary["solutions_table"][0].split()[0] == "solution"
    _write(tmp_path / "bare", with_truth=False)
    summary = {}
    assert extend(tmp_path / "bare", tmp_path, summary) == []
    assert summary["notes"] == ["no /truth/attitude: the solutions are not scored"]
