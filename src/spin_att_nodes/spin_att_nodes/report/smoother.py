"""Report extension of issue 13: the flight-long smoother's solution.

Called by :func:`spin_att_nodes.report.summary.write_report` as ``extend(bag, out_dir, summary)``
(after the issue 7 extension, :mod:`.mag_hci`, which draws the smoother in the side-by-side
figure). Figs. 6-10 draw the smoother's stream themselves (``report/figures.py``). This module adds:

* ``summary["solutions"]["smoother"]``: the smoother scored against the truth with the keys of
  ``solutions.gps`` and its own (continuity, inertia ratios, phase pattern;
  :func:`spin_att_nodes.scoring.smoother.score`), and its line in ``summary["solutions_table"]``;
  without truth, ``summary["smoother"]``: what the solution itself claims (inertia ratios with
  their sigma, covariance-predicted RMS, convergence);
* ``fig12_phase_pattern.png``: the estimated differential phase pattern (real harmonics of
  degrees 2..L, :mod:`..attitude.pattern`) as a sky plot in body coordinates (off-boresight
  angle from body +z as the radius, azimuth from body +x), and beside it, when the bag has
  truth, the true one at every direction the flight saw (:func:`..scoring.smoother.true_pattern_samples`:
  the antenna phase centres as ``/truth/diff_phase`` holds them; the vehicle reflections, which the
  bag does not hold, are scored by ``score-attitude --scenario``), both with degrees 0 and 1 taken
  out over the seen directions (the line bias and a baseline error: not part of the estimated
  pattern).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from spin_att_nodes.attitude import pattern
from spin_att_nodes.io.convert import smoothed_solution_from_msg
from spin_att_nodes.scoring import attitude as score_attitude
from spin_att_nodes.scoring import mag_hci as score_mag_hci
from spin_att_nodes.scoring import smoother as score_smoother


def _sky(ax: Any, u_body: np.ndarray, value_mm: np.ndarray, title: str, vmax: float, scatter: bool,
         theta_max_deg: float) -> Any:
    """One polar sky plot: radius = off-boresight angle (deg) from body +z, angle = azimuth from body +x."""
    theta_deg = np.degrees(np.arccos(np.clip(u_body[..., 2], -1.0, 1.0)))
    az = np.arctan2(u_body[..., 1], u_body[..., 0])
    if scatter:
        art = ax.scatter(az, theta_deg, c=value_mm, s=6, cmap="RdBu_r", vmin=-vmax, vmax=vmax)
    else:
        art = ax.pcolormesh(az, theta_deg, value_mm, cmap="RdBu_r", vmin=-vmax, vmax=vmax, shading="auto")
    ax.set_title(title, fontsize=9)
    ax.set_rlabel_position(135)
    ax.set_ylim(0.0, theta_max_deg)
    return art


def fig_phase_pattern(sol: Any, u_seen: np.ndarray, true_m: np.ndarray | None, true_label: str, path: Path) -> Path:
    """``fig12_phase_pattern.png`` (module docstring): over the seen part of the sky (10 deg beyond
    the largest off-boresight angle seen), the whole sky when the seen directions are unknown."""
    theta_seen = np.degrees(np.arccos(np.clip(u_seen[:, 2], -1.0, 1.0))) if u_seen.size else np.array([170.0])
    theta_max = min(180.0, float(theta_seen.max()) + 10.0)
    az, theta = np.meshgrid(np.linspace(-np.pi, np.pi, 121), np.radians(np.linspace(0.0, theta_max, 61)))
    u_grid = np.stack([np.sin(theta) * np.cos(az), np.sin(theta) * np.sin(az), np.cos(theta)], axis=-1)
    est_grid = pattern.evaluate(sol.pattern_coefficients_m, u_grid, sol.pattern_degree) * 1e3
    panels = 2 if true_m is not None and true_m.size else 1
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels + 1.0, 5.0), subplot_kw={"projection": "polar"}, squeeze=False)
    vmax = float(np.nanmax(np.abs(est_grid)))
    true_mm = np.zeros(0)
    if panels == 2 and true_m is not None:
        low = np.column_stack([np.ones(len(u_seen)), u_seen])
        true_mm = (true_m - low @ np.linalg.lstsq(low, true_m, rcond=None)[0]) * 1e3
        vmax = max(vmax, float(np.percentile(np.abs(true_mm), 99)))
    vmax = vmax if vmax > 0.0 else 1.0
    art = _sky(axes[0, 0], u_grid, est_grid, f"estimated (degrees 2..{sol.pattern_degree}), mm", vmax, False, theta_max)
    if u_seen.size:
        axes[0, 0].plot(np.arctan2(u_seen[:, 1], u_seen[:, 0]), theta_seen, ",", color="0.3", alpha=0.3)
    if panels == 2:
        _sky(axes[0, 1], u_seen, true_mm, f"true at the seen directions ({true_label}), mm", vmax, True, theta_max)
    fig.colorbar(art, ax=axes.ravel().tolist(), shrink=0.8, label="differential phase pattern (degrees 0, 1 removed), mm")
    fig.suptitle("Fig. 12: differential phase pattern in body coordinates (radius: angle from body +z, deg)")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def extend(bag: Path, out_dir: Path, summary: dict[str, Any]) -> list[Path]:
    """Add the smoother's figures to ``summary``; return the figure written (if any)."""
    inp = score_smoother.read_smoother(bag)
    converged = [m for m in inp.solutions if m.converged]
    if not converged:
        if inp.solutions:
            summary.setdefault("notes", []).append(
                f"smoother: no converged solution ({inp.solutions[-1].status_reason or 'no reason given'})")
        return []
    sol = smoothed_solution_from_msg(converged[-1])
    u_seen, true_m = np.zeros((0, 3)), None
    if inp.has_truth:
        scored = score_smoother.score(inp)
        summary.setdefault("solutions", {})["smoother"] = scored
        summary.setdefault("solutions_table", score_mag_hci.table({}).splitlines())
        summary["solutions_table"].append(score_mag_hci.table({"smoother": scored}).splitlines()[1])
        truth = score_attitude._TruthAttitude(inp.truth_attitude, inp.truth_rate, inp.truth_eci_epoch_gps_s)
        u_seen, true_m = score_smoother.true_pattern_samples(inp, truth, sol.eci_epoch_gps_s)
    else:
        stream = score_smoother.stream_of(inp)
        ok = np.all(np.isfinite(stream.covariance.reshape(-1, 36)), axis=1)
        summary["smoother"] = {
            "predicted": {"attitude_rms_deg": score_attitude._rms_sigma_deg(stream.covariance[ok, :3, :3]),
                          "rate_rms_deg_s": score_attitude._rms_sigma_deg(stream.covariance[ok, 3:, 3:])},
            "inertia": score_smoother.inertia_figures(sol, None),
            "batches": {"total": len(inp.solutions), "converged": len(converged)},
        }
    if sol.pattern_degree < 2:
        return []
    return [fig_phase_pattern(sol, u_seen, true_m, "phase centres, from /truth/diff_phase", out_dir / "fig12_phase_pattern.png")]
