"""The paper's Figs. 4-10 for one processed bag, as PNG files (matplotlib, no display needed).

| file | paper | content |
|---|---|---|
| ``fig04_diff_phase_batch.png`` | Fig. 4 | single-differenced phase lambda*dphi_AB of one batch, per PRN |
| ``fig05_diff_phase_segment.png`` | Fig. 5 | one 0.0228 s segment of Fig. 4 enlarged, with +-1 sigma |
| ``fig06_quaternion.png`` | Fig. 6 | quaternion components: propagated estimate, batch q0 (x) with +-1 sigma (red o), references |
| ``fig07_transverse_discrepancy.png`` | Fig. 7 | body x and y angle discrepancy against each reference |
| ``fig08_spin_axis_discrepancy.png`` | Fig. 8 | body z (spin-axis) angle discrepancy |
| ``fig09_total_discrepancy.png`` | Fig. 9 | total angle discrepancy |
| ``fig10_angular_velocity.png`` | Fig. 10 | body rates: propagated estimate, batch omega0 (x) with +-1 sigma (red o), truth |

Where the bag has the flight-long smoother's stream (``/attitude/smoothed/*``, issue 13), Figs. 6-10
draw it too (orange line): its quaternions and rates, and its discrepancy against each reference.

Discrepancy = ``attitude_error_body_rad(q_est, q_ref)`` (``attitude/quaternion.py``): the body-frame
small rotation from the reference to the estimate (z = spin axis). The +-1 sigma of a quaternion
component at a batch epoch maps the batch's 3x3 attitude covariance through
``dq/d(dtheta) = 1/2 q (x) [e_k, 0]``. Times are seconds since the bag's first message.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.io.convert import ns_to_gps_s
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.report.data import FlightData, Reference

Array = NDArray[np.float64]
REF_STYLES = {"truth": {"color": "k", "ls": "--"}, "mag/HCI": {"color": "tab:green", "ls": "-."}}
EST_STYLE = {"color": "tab:blue", "marker": ".", "ls": "none", "ms": 2.0}
SMOOTHED_STYLE = {"color": "tab:orange", "lw": 1.2}
"""The flight-long smoother's stream (issue 13), drawn beside the batches' in Figs. 6-10."""
DPI = 120


def quaternion_sigma(q: Array, cov_att: Array) -> Array:
    """1-sigma of each quaternion component given the body-frame attitude covariance (3x3).

    ``q = q0 (x) exp(dtheta/2)`` so ``dq/d(dtheta_k) = 1/2 q0 (x) [e_k, 0]``.
    """
    g = np.stack([0.5 * quat.multiply(q, np.r_[np.eye(3)[k], 0.0]) for k in range(3)], axis=-1)
    return np.sqrt(np.einsum("ik,kl,il->i", g, cov_att, g))


def _aligned(q: Array, q_ref: Array) -> Array:
    """``q`` with each row's sign chosen to share the hemisphere of ``q_ref`` (same rotation)."""
    return q * np.where(np.sum(q * q_ref, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)


def _continuous(q: Array) -> Array:
    out = q.copy()
    for i in range(1, len(out)):
        if out[i] @ out[i - 1] < 0.0:
            out[i] = -out[i]
    return out


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _no_data(path: Path, title: str, why: str) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.set_title(title)
    ax.text(0.5, 0.5, why, ha="center", va="center", transform=ax.transAxes)
    ax.set_axis_off()
    return _save(fig, path)


def pick_batch(data: FlightData) -> Any | None:
    """The batch of Figs. 4-5: the converged batch nearest the middle of the flight (any batch if none)."""
    batches = data.converged_batches() or sorted(data.batches, key=stamp_ns)
    return batches[len(batches) // 2] if batches else None


def _batch_arcs(data: FlightData, batch: Any) -> list[Any]:
    t0 = ns_to_gps_s(stamp_ns(batch))
    lo, hi = t0 + batch.window_start_rel_s, t0 + batch.window_end_rel_s
    return [m for m in data.diff_phase if lo - 1e-6 <= ns_to_gps_s(stamp_ns(m)) <= hi + 1e-6]


def fig_diff_phase(data: FlightData, out: Path) -> list[Path]:
    """Figs. 4 and 5: one batch of single-differenced phases, and one segment of it enlarged."""
    p4, p5 = out / "fig04_diff_phase_batch.png", out / "fig05_diff_phase_segment.png"
    batch = pick_batch(data)
    arcs = _batch_arcs(data, batch) if batch is not None else []
    if not arcs:
        why = "no /gnss/diff_phase inside an /attitude/batch window"
        return [_no_data(p4, "Fig. 4: single-differenced carrier phase", why),
                _no_data(p5, "Fig. 5: one segment of Fig. 4", why)]
    t0 = ns_to_gps_s(stamp_ns(batch))
    prns = sorted({int(m.prn) for m in arcs})
    colors = {p: plt.cm.tab10(i % 10) for i, p in enumerate(prns)}
    fig, ax = plt.subplots(figsize=(9, 5))
    for prn in prns:
        first = True
        for m in (a for a in arcs if int(a.prn) == prn):
            t = ns_to_gps_s(stamp_ns(m)) - t0 + np.asarray(m.t_rel_s)
            ax.plot(t, np.asarray(m.single_diff_range_m), ".", ms=2.5, color=colors[prn],
                    label=f"PRN {prn}" if first else None)
            first = False
    ax.set_xlabel(f"time since batch epoch t0 = {t0 - data.start_s:.1f} s, s")
    ax.set_ylabel(r"single-differenced phase $\lambda\,\Delta\phi_{AB}$, m")
    ax.set_title("Fig. 4: batch of single-differenced carrier phases from the RTS smoother")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=2, markerscale=4)
    paths = [_save(fig, p4)]

    seg = max(arcs, key=lambda m: (len(m.t_rel_s), -abs(ns_to_gps_s(stamp_ns(m)) - t0 - 3.0)))
    seg_t = ns_to_gps_s(stamp_ns(seg))
    same_burst = [m for m in arcs if int(m.burst_index) == int(seg.burst_index)]
    fig, ax = plt.subplots(figsize=(9, 5))
    for m in same_burst:
        t_ms = 1e3 * np.asarray(m.t_rel_s)
        y = np.asarray(m.single_diff_range_m)
        ax.errorbar(t_ms, y, yerr=np.asarray(m.sigma_m), fmt=".", ms=4, capsize=2, elinewidth=0.8,
                    color=colors[int(m.prn)], label=f"PRN {int(m.prn)}")
    ax.set_xlabel(f"time since segment start ({seg_t - data.start_s:.2f} s, burst {int(seg.burst_index)}), ms")
    ax.set_ylabel(r"$\lambda\,\Delta\phi_{AB}$ $\pm 1\sigma$, m")
    ax.set_title("Fig. 5: one 0.0228 s segment of single-differenced carrier phase")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=2)
    paths.append(_save(fig, p5))
    return paths


def _estimate_with_epochs(ax: Any, t: Array, y: Array, t_b: Array, y_b: Array, sig_b: Array, name: str) -> None:
    """The paper's style: the propagated estimate, the batch epoch values (x), +-1 sigma (red o)."""
    ax.plot(t, y, label="GPS estimate (propagated)", **EST_STYLE)
    ax.plot(t_b, y_b, "x", color="tab:blue", ms=8, mew=1.5, label=f"batch ${name}$")
    for s in (-1, 1):
        ax.plot(t_b, y_b + s * sig_b, "o", mfc="none", color="tab:red", ms=6,
                label=rf"${name} \pm 1\sigma$" if s == 1 else None)


def fig_quaternion(data: FlightData, refs: list[Reference], out: Path) -> Path:
    """Fig. 6: quaternion time histories with +-1 sigma at the batch epochs."""
    path = out / "fig06_quaternion.png"
    t, q = data.stream()
    t_b, q_b, _, cov = data.batch_epochs()
    if t.size == 0 and t_b.size == 0:
        return _no_data(path, "Fig. 6: quaternion time histories", "no converged /attitude/batch")
    ref = refs[0] if refs else None
    q = _aligned(q, ref.attitude(t)) if ref is not None else _continuous(q)
    q_b = _aligned(q_b, ref.attitude(t_b)) if ref is not None else q_b
    sig = np.array([quaternion_sigma(q_b[i], cov[i, :3, :3]) for i in range(len(t_b))]).reshape(-1, 4)
    lo = min(t.min(initial=np.inf), t_b.min(initial=np.inf)) - 1.0
    hi = max(t.max(initial=-np.inf), t_b.max(initial=-np.inf)) + 1.0
    curves = []
    for r in refs:
        t_r = r.t_s[(r.t_s >= lo) & (r.t_s <= hi)]
        q_r = r.attitude(t_r)
        curves.append((r, t_r, _aligned(q_r, ref.attitude(t_r)) if ref is not None else q_r))
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    t_s, q_s = data.smoothed_stream()
    q_s = _aligned(q_s, ref.attitude(t_s)) if ref is not None and t_s.size else _continuous(q_s)
    for k, ax in enumerate(axes):
        for r, t_r, q_r in curves:
            ax.plot(t_r - data.start_s, q_r[:, k], lw=1.0, label=r.label, **REF_STYLES.get(r.label, {}))
        _estimate_with_epochs(ax, t - data.start_s, q[:, k], t_b - data.start_s, q_b[:, k], sig[:, k], "q_0")
        if t_s.size:
            ax.plot(t_s - data.start_s, q_s[:, k], label="smoother", **SMOOTHED_STYLE)
        ax.set_ylabel(f"$q_{k + 1}$ ({'xyzw'[k]})")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Fig. 6: quaternion time histories (body in eci)")
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1].set_xlabel("time since bag start, s")
    return _save(fig, path)


def _discrepancies(refs: list[Reference], t: Array, q: Array) -> list[tuple[Reference, Array, Array]]:
    """Per reference: the stream's times and body-frame discrepancy (deg) where the reference covers them."""
    out = []
    for r in refs:
        ok = r.covers(t)
        out.append((r, t[ok], np.degrees(quat.attitude_error_body_rad(q[ok], r.attitude(t[ok]))).reshape(-1, 3)))
    return out


def _epoch_discrepancy(data: FlightData, r: Reference) -> tuple[Array, Array, Array]:
    t_b, q_b, _, cov = data.batch_epochs()
    ok = r.covers(t_b)
    err = np.degrees(quat.attitude_error_body_rad(q_b[ok], r.attitude(t_b[ok]))).reshape(-1, 3)
    sig = np.degrees(np.sqrt(np.diagonal(cov[ok, :3, :3], axis1=1, axis2=2))).reshape(-1, 3)
    return t_b[ok], err, sig


def _discrepancy_fig(
    data: FlightData, refs: list[Reference], path: Path, title: str, rows: list[tuple[str, Callable[[Array], Array],
                                                                                  Callable[[Array], Array]]]
) -> Path:
    if not refs or not data.quaternions:
        why = "no reference (truth or mag/HCI) in the bag" if not refs else "no /attitude/quaternion"
        return _no_data(path, title, why)
    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.8 * len(rows) + 0.6), sharex=True, squeeze=False)
    for (ylabel, of_err, of_sig), ax in zip(rows, axes[:, 0], strict=True):
        for r, t, err in _discrepancies(refs, *data.stream()):
            style = {"color": REF_STYLES.get(r.label, {}).get("color", "tab:blue")}
            ax.plot(t - data.start_s, of_err(err), ".", ms=2.0, label=f"GPS - {r.label}", **style)
            t_b, e_b, s_b = _epoch_discrepancy(data, r)
            ax.plot(t_b - data.start_s, of_err(e_b), "x", ms=8, mew=1.5, label=f"batch epoch vs {r.label}", **style)
            if r is refs[0] and ylabel.startswith("total"):
                ax.plot(t_b - data.start_s, of_sig(s_b), "o", mfc="none", color="tab:red", ms=6,
                        label=r"$1\sigma$ total, $\sqrt{\mathrm{tr}\,P_\theta}$")
            elif r is refs[0]:
                for s in (-1, 1):
                    ax.plot(t_b - data.start_s, of_err(e_b) + s * of_sig(s_b), "o", mfc="none", color="tab:red",
                            ms=6, label=r"$\pm 1\sigma$ at batch epoch" if s == 1 else None)
        for r, t, err in _discrepancies(refs, *data.smoothed_stream()):
            if t.size:
                ax.plot(t - data.start_s, of_err(err), label=f"smoother - {r.label}", **SMOOTHED_STYLE,
                        ls="-" if r is refs[0] else ":")
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title)
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1, 0].set_xlabel("time since bag start, s")
    return _save(fig, path)


def fig_discrepancy(data: FlightData, refs: list[Reference], out: Path) -> list[Path]:
    """Figs. 7-9: transverse, spin-axis and total angle discrepancy against each reference."""
    return [
        _discrepancy_fig(data, refs, out / "fig07_transverse_discrepancy.png",
                         "Fig. 7: angle discrepancy, transverse axes", [
                             ("about body x, deg", lambda e: e[:, 0], lambda s: s[:, 0]),
                             ("about body y, deg", lambda e: e[:, 1], lambda s: s[:, 1])]),
        _discrepancy_fig(data, refs, out / "fig08_spin_axis_discrepancy.png",
                         "Fig. 8: angle discrepancy, spin axis", [
                             ("about body z (spin), deg", lambda e: e[:, 2], lambda s: s[:, 2])]),
        _discrepancy_fig(data, refs, out / "fig09_total_discrepancy.png",
                         "Fig. 9: total angle discrepancy", [
                             ("total angle, deg", lambda e: np.linalg.norm(e, axis=1),
                              lambda s: np.linalg.norm(s, axis=1))]),
    ]


def fig_angular_velocity(data: FlightData, refs: list[Reference], out: Path) -> Path:
    """Fig. 10: body angular velocity components with +-1 sigma at the batch epochs."""
    path = out / "fig10_angular_velocity.png"
    t, w = data.rate_stream()
    t_b, _, w_b, cov = data.batch_epochs()
    if t.size == 0 and t_b.size == 0:
        return _no_data(path, "Fig. 10: angular velocity", "no converged /attitude/batch")
    sig = np.sqrt(np.diagonal(cov[:, 3:, 3:], axis1=1, axis2=2)).reshape(-1, 3)
    t_s, w_s = data.smoothed_rate_stream()
    lo, hi = min(t.min(initial=np.inf), t_b.min(initial=np.inf)), max(t.max(initial=-np.inf), t_b.max(initial=-np.inf))
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    for k, ax in enumerate(axes):
        for r in refs:
            if r.t_rate_s is None:
                continue
            t_r = r.t_rate_s[(r.t_rate_s >= lo - 1) & (r.t_rate_s <= hi + 1)]
            rate = r.rate(t_r)
            if rate is not None:
                ax.plot(t_r - data.start_s, np.degrees(rate[:, k]), lw=1.0, label=r.label,
                        **REF_STYLES.get(r.label, {}))
        _estimate_with_epochs(ax, t - data.start_s, np.degrees(w[:, k]), t_b - data.start_s, np.degrees(w_b[:, k]),
                              np.degrees(sig[:, k]), r"\omega_0")
        if t_s.size:
            ax.plot(t_s - data.start_s, np.degrees(w_s[:, k]), label="smoother", **SMOOTHED_STYLE)
        ax.set_ylabel(rf"$\omega_{'xyz'[k]}$, deg/s")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Fig. 10: angular velocity of body w.r.t. eci, body components")
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time since bag start, s")
    return _save(fig, path)


def write_figures(data: FlightData, out: Path) -> list[Path]:
    """Write Figs. 4-10 into ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    refs = data.references()
    return [*fig_diff_phase(data, out), fig_quaternion(data, refs, out), *fig_discrepancy(data, refs, out),
            fig_angular_velocity(data, refs, out)]
