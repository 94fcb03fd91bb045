"""``spin-att report``: the PNGs, the summary keys (numbers from the scoring tools), no-truth bags."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.cli import main
from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.pipeline.process import read_run_info
from spin_att_nodes.report.figures import quaternion_sigma
from spin_att_nodes.scoring import attitude as score_attitude
from spin_att_nodes.scoring import tracks as score_tracks

FIGURES = ["fig04_diff_phase_batch.png", "fig05_diff_phase_segment.png", "fig06_quaternion.png",
           "fig07_transverse_discrepancy.png", "fig08_spin_axis_discrepancy.png", "fig09_total_discrepancy.png",
           "fig10_angular_velocity.png"]
KEYS = {"attitude_error_deg": {"rms_total", "rms_transverse", "rms_spin_axis", "max_total"},
        "rate_error_deg_s": {"rms"}, "batches": {"total", "converged"}, "ambiguity": {"success_rate"},
        "nees": {"mean"}, "tracking": {"detection_rate", "phase_nees_mean"},
        "timing": {"flight_s", "wall_s", "realtime_factor"}}


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_report_writes_the_figures_and_the_scorers_numbers(small_report: tuple[Path, dict[str, Any]],
                                                           processed_small: Path) -> None:
    out, s = small_report
    for name in FIGURES:
        width, height = _png_size(out / name)
        assert width >= 800 and height >= 300
        assert (out / name).stat().st_size > 20_000  # drawn data, not an empty frame
    assert set(FIGURES) <= {Path(p).name for p in s["figures"]}
    for key, sub in KEYS.items():
        assert sub <= set(s[key]), key
    expected = score_attitude.score(score_attitude.read_inputs(processed_small))
    for key in ("attitude_error_deg", "rate_error_deg_s", "batches", "ambiguity", "nees"):
        assert s[key] == expected[key]
    assert s["tracking"] == score_tracks.score_bag(processed_small)
    info = read_run_info(processed_small)
    assert info is not None
    assert (s["timing"]["flight_s"], s["timing"]["wall_s"]) == (info["flight_s"], info["wall_s"])
    assert s["reference"] == ["truth", "mag/HCI"] and s["notes"] == []
    assert (out / "summary.json").is_file()


def test_a_bag_without_truth_or_run_info_still_reports(processed_small: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "no_truth"
    with BagReader(processed_small) as reader, BagWriter(bag) as writer:
        for topic, typename, t_ns, data in reader.raw_messages():
            if not topic.startswith("/truth/") and topic != "/rf/bursts":
                writer.write_raw(topic, typename, data, t_ns)
    assert main(["report", str(bag), "--out", str(tmp_path / "r")]) == 0
    text = capsys.readouterr().out
    assert "RMS total n/a" in text and "note: no /truth/attitude" in text
    import json

    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["attitude_error_deg"]["rms_total"] is None and s["timing"]["realtime_factor"] is None
    assert s["batches"]["total"] == 2 and s["reference"] == ["mag/HCI"]
    # without truth, the batches' own covariances still say how good the solution claims to be
    with BagReader(bag) as reader:
        batches = [m for _, _, _, m in reader.messages(["/attitude/batch"])]
    assert s["predicted"] == score_attitude.predicted_accuracy(batches)
    assert 0.0 < s["predicted"]["attitude_rms_deg"] < 1.0 and 0.0 < s["predicted"]["rate_rms_deg_s"] < 1.0
    assert "covariances predict (no truth needed): attitude RMS" in text
    for name in FIGURES:
        _png_size(tmp_path / "r" / name)


def test_quaternion_sigma_is_half_the_angle_sigma_at_identity_and_rotates_with_q() -> None:
    cov = np.diag([1e-4, 4e-4, 9e-4])
    np.testing.assert_allclose(quaternion_sigma(np.array([0.0, 0.0, 0.0, 1.0]), cov), [5e-3, 1e-2, 1.5e-2, 0.0],
                               atol=1e-15)
    # about z by 90 deg: q (x) [e_k, 0] / 2 swaps the x and y sensitivities and couples w to z
    q = quat.from_rotation_vector(np.array([0.0, 0.0, np.pi / 2]))
    c = np.sqrt(0.5)
    expected = 0.5 * np.sqrt([c**2 * (1e-4 + 4e-4), c**2 * (1e-4 + 4e-4), c**2 * 9e-4, c**2 * 9e-4])
    np.testing.assert_allclose(quaternion_sigma(q, cov), expected, atol=1e-15)


def test_references_are_expressed_in_the_estimates_eci_frame(processed_small: Path) -> None:
    """A mag/HCI solution whose eci epoch is 600 s before the GPS one's is rotated into the GPS
    frame: the reference equals the message quaternions turned by OMEGA_E * 600 s about z."""
    import dataclasses

    from spin_att_nodes.gnss.frames import eci_epoch_change_quaternion
    from spin_att_nodes.report.data import FlightData

    data = FlightData.read(processed_small)
    gps_epoch = float(data.batches[0].eci_epoch_gps_s)
    assert data.mag_hci_batches and data.truth_diff_phase  # the fixture runs mag_hci; truth from simulate
    same = {r.label: r for r in data.references()}
    data.mag_hci_batches = [dataclasses.replace(b, eci_epoch_gps_s=gps_epoch - 600.0) for b in data.mag_hci_batches]
    moved = {r.label: r for r in data.references()}
    change = eci_epoch_change_quaternion(gps_epoch - 600.0, gps_epoch)
    np.testing.assert_allclose(quat.same_hemisphere(quat.multiply(change, same["mag/HCI"].q)),
                               quat.same_hemisphere(moved["mag/HCI"].q), atol=1e-12)
    np.testing.assert_array_equal(same["truth"].q, moved["truth"].q)  # truth and GPS share the epoch here


def test_figure_times_count_from_the_bag_start_in_gps_time(processed_small: Path) -> None:
    # the bag's log times are ROS time (UTC); the figures' time axes subtract its start from GPS
    # stamps, so the start is taken back to GPS time: the scenario's window start
    from spin_att_nodes.report.data import FlightData
    from spin_att_nodes.sim.scenario import load_scenario

    assert FlightData.read(processed_small).start_s == load_scenario().start_gps_s


def test_the_smoother_is_scored_beside_the_batches(small_report: tuple[Path, dict[str, Any]], processed_small: Path,
                                                   ideal_params: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """solutions.smoother has every key of solutions.gps, its numbers are scoring/smoother.py's, and
    score-attitude prints it next to its Cramer-Rao bound."""
    from spin_att_nodes.scoring import smoother as score_smoother

    _, s = small_report
    smoothed, gps = s["solutions"]["smoother"], s["solutions"]["gps"]
    assert set(gps) <= set(smoothed)
    direct = score_smoother.score(score_smoother.read_smoother(processed_small))
    assert smoothed["attitude_error_deg"]["rms_total"] == pytest.approx(direct["attitude_error_deg"]["rms_total"], rel=1e-12)
    assert smoothed["continuity"]["duplicate_stamps"] == 0 and smoothed["continuity"]["steps_beyond_true_plus_3_sigma"] == 0
    assert smoothed["batches"] == {"total": 1, "converged": 1, "flagged_converged": 1, "confidently_wrong": 0}
    assert any(line.startswith("smoother ") for line in s["solutions_table"])
    assert main(["score-attitude", str(processed_small), "--params", str(ideal_params), "--scenario", "mica_ideal"]) == 0
    printed = [line for line in capsys.readouterr().out.splitlines() if line.startswith("smoother")]
    assert "Cramer-Rao bound" in printed[0] and "0 duplicate stamps" in printed[1]
    assert "Jxx/Jzz 4.7273 +- 0.0000 (truth 4.7273, " in printed[2]  # mica_ideal's nominal moments are its truth: 5.2 / 1.1
