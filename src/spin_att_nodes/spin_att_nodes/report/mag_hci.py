"""Report extension of issue 7: the GPS, mag/HCI and joint solutions side by side.

Called by :func:`spin_att_nodes.report.summary.write_report` as ``extend(bag, out_dir, summary)``.
The paper's discrepancy figures between GPS and mag/HCI (Figs. 7-9) are drawn by
``report/figures.py``, which takes ``/attitude/mag_hci/quaternion`` as a reference. This module adds:

* ``summary["solutions"]``: every solution in the bag scored against the truth
  (:func:`spin_att_nodes.scoring.mag_hci.score_solutions`), and ``summary["solutions_table"]``,
  the same figures as printable lines;
* ``fig11_solutions_vs_truth.png``: error about body x, y, z of each solution's 20 Hz history
  against the truth, with each solution's per-axis RMS in the legend; the flight-long smoother's
  stream (issue 13) too when the bag has it (its scores: :mod:`.smoother`).

Without truth nothing is scored; a note says so.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import ns_to_gps_s
from spin_att_nodes.io.gpstime import ros_to_gps_ns
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.scoring import attitude as score_attitude
from spin_att_nodes.scoring import mag_hci as score_mag_hci
from spin_att_nodes.scoring import smoother as score_smoother

STYLES = {"gps": "tab:blue", "mag_hci": "tab:green", "joint": "tab:red", "smoother": "tab:orange"}
LABELS = {"gps": "GPS", "mag_hci": "mag/HCI", "joint": "joint GPS+mag+HCI", "smoother": "smoother (issue 13)"}


def _stream_errors(bag: Path, inputs: dict[str, score_attitude.ScoringInputs]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per solution: its 20 Hz stream's times and error about body x, y, z against the truth (deg);
    the flight-long smoother's too when the bag has it."""
    out = {}
    for name, inp in inputs.items():
        if not inp.quaternions:
            continue
        truth = score_attitude._TruthAttitude(inp.truth_attitude, inp.truth_rate, inp.truth_eci_epoch_gps_s)
        t = np.array([ns_to_gps_s(stamp_ns(m)) for m in inp.quaternions])
        q = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for m in inp.quaternions])
        out[name] = (t, np.degrees(quat.attitude_error_body_rad(q, truth.attitude(t, score_attitude.solution_eci_epoch(inp.batches)))))
    smoothed = score_smoother.read_smoother(bag)
    if smoothed.quaternions and smoothed.has_truth:
        stream = score_smoother.stream_of(smoothed)
        truth = score_attitude._TruthAttitude(smoothed.truth_attitude, smoothed.truth_rate, smoothed.truth_eci_epoch_gps_s)
        q_true = truth.attitude(stream.t_gps_s, stream.eci_epoch_gps_s)
        out["smoother"] = (stream.t_gps_s, np.degrees(quat.attitude_error_body_rad(stream.q, q_true)))
    return out


def _figure(errors: dict[str, tuple[np.ndarray, np.ndarray]], start_s: float, path: Path) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for name, (t, err) in errors.items():
        rms = np.sqrt(np.mean(err**2, axis=0))
        for k, ax in enumerate(axes):
            ax.plot(t - start_s, err[:, k], ".", ms=1.5, color=STYLES[name], label=f"{LABELS[name]} (RMS {rms[k]:.3f} deg)")
    for k, ax in enumerate(axes):
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(f"error about body {'xyz'[k]}{' (spin)' if k == 2 else ''}, deg")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    axes[0].set_title("Attitude error of each solution against the truth (20 Hz histories)")
    axes[-1].set_xlabel("time since bag start, s")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def extend(bag: Path, out_dir: Path, summary: dict[str, Any]) -> list[Path]:
    """Add ``solutions`` (and its table) to ``summary``; return the figure written (if any)."""
    with BagReader(bag) as reader:
        topics, start_s = reader.topics, ros_to_gps_ns(reader.start_ns) * 1e-9  # GPS, like the stamps read
    if not all(t in topics for t in score_mag_hci.TRUTH):
        summary.setdefault("notes", []).append("no /truth/attitude: the solutions are not scored")
        return []
    inputs = score_mag_hci.read_solutions(bag)
    if not inputs:
        return []
    solutions = {name: score_mag_hci.score_inputs(inp) for name, inp in inputs.items()}
    summary["solutions"] = solutions
    summary["solutions_table"] = score_mag_hci.table(solutions).splitlines()
    return [_figure(_stream_errors(bag, inputs), start_s, out_dir / "fig11_solutions_vs_truth.png")]

