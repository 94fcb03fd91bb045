"""``spin-att campaign-report DIR``: per-variant statistics and figures from ``DIR/runs.parquet`` alone.

Per variant (one combination of the swept axes, over its seeds), from the runs that completed:

* attitude error: median, 90th percentile and maximum over the runs of each run's RMS total
  error (``summary.attitude_error_deg.rms_total``, batches converged to the truth, deg); the
  same for the rate error (``summary.rate_error_deg_s.rms``, deg/s);
* convergence fraction: batches converged to the truth / all batches, with its 95 % Wilson
  interval; integer success rate: correct integers / integers checked, with its Wilson interval;
* mean NEES over all the variant's scored batches, ``sum(nees_i) / n``, and the 95 %
  chi-square interval an honest covariance gives for that mean: ``chi2.ppf([0.025, 0.975], 6 n)
  / (6 n)`` (each batch's NEES is ``e^T P^-1 e / 6`` of a 6-vector, ``scoring/attitude.py``).

Figures (``DIR/report/``): ``attitude_error_cdf.png`` (per variant, the CDF of the per-batch
total attitude error), ``vs_<axis>.png`` per swept axis (each figure above against the axis
value (a random sampling: against each sampled field), with error bars: 10th-90th percentile
over runs for the errors, the Wilson intervals; for the NEES, the chi-square interval in grey),
``nees_histogram.png`` (per-batch NEES of each variant with the density of chi2(6)/6 over it).
``report.md`` holds the table, ``report.json`` the numbers.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from spin_att_nodes.campaign.runner import LOG, TABLE, read_rows
from spin_att_nodes.campaign.spec import RANDOM_AXIS

NEES_DOF = 6
"""Each batch's NEES is the mean over a 6-vector (dtheta, domega): 6 NEES ~ chi2(6)."""
CONFIDENCE = 0.95


def wilson_interval(successes: float, n: float, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (nan when n = 0)."""
    from scipy.stats import norm

    if n <= 0:
        return math.nan, math.nan
    z = float(norm.ppf(0.5 + confidence / 2.0))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def nees_interval(n_batches: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Interval that holds the mean NEES of ``n_batches`` honest batches with ``confidence``."""
    from scipy.stats import chi2

    if n_batches <= 0:
        return math.nan, math.nan
    k = NEES_DOF * n_batches
    return float(chi2.ppf((1 - confidence) / 2, k)) / k, float(chi2.ppf((1 + confidence) / 2, k)) / k


def _num(value: Any) -> float:
    return math.nan if value is None else float(value)


def _per_batch(rows: list[dict[str, Any]], key: str) -> list[float]:
    values: list[float] = []
    for r in rows:
        text = r.get(f"summary.per_batch.{key}")
        if text:
            values += [float(v) for v in json.loads(text) if v is not None]
    return values


def _spread(values: list[float]) -> dict[str, float]:
    arr = np.array([v for v in values if math.isfinite(v)])
    if arr.size == 0:
        return {"median": math.nan, "p10": math.nan, "p90": math.nan, "max": math.nan, "runs": 0}
    return {"median": float(np.median(arr)), "p10": float(np.percentile(arr, 10)),
            "p90": float(np.percentile(arr, 90)), "max": float(arr.max()), "runs": int(arr.size)}


def variant_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The statistics of one variant's rows (see the module docstring)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    total = sum(_num(r.get("summary.batches.total")) for r in ok if r.get("summary.batches.total") is not None)
    conv = sum(_num(r.get("summary.batches.converged")) for r in ok if r.get("summary.batches.converged") is not None)
    checked = [(_num(r.get("summary.ambiguity.arcs_checked")), _num(r.get("summary.ambiguity.success_rate"))) for r in ok]
    checked = [(n, s) for n, s in checked if math.isfinite(n) and math.isfinite(s) and n > 0]
    n_int = sum(n for n, _ in checked)
    good_int = sum(round(n * s) for n, s in checked)
    nees = _per_batch(ok, "nees")
    return {
        "runs": len(rows), "failed": len(rows) - len(ok),
        "attitude_error_deg": _spread([_num(r.get("summary.attitude_error_deg.rms_total")) for r in ok]),
        "rate_error_deg_s": _spread([_num(r.get("summary.rate_error_deg_s.rms")) for r in ok]),
        "predicted_attitude_deg": _spread([_num(r.get("summary.predicted.attitude_rms_deg")) for r in ok]),
        "convergence": {"fraction": conv / total if total else math.nan, "batches": int(total),
                        "interval": wilson_interval(conv, total)},
        "integers": {"success_rate": good_int / n_int if n_int else math.nan, "checked": int(n_int),
                     "interval": wilson_interval(good_int, n_int)},
        "nees": {"mean": float(np.mean(nees)) if nees else math.nan, "batches": len(nees),
                 "interval": nees_interval(len(nees))},
        "run_wall_s": _spread([_num(r.get("time.total_s")) for r in rows]),
    }


def _axes(rows: list[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(k[len("axis."):] for r in rows for k in r if k.startswith("axis.")))


def group_variants(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Rows by variant label, in table order."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(str(r["variant"]), []).append(r)
    return groups


def _f(value: float, spec: str) -> str:
    return "n/a" if not math.isfinite(value) else format(value, spec)


def markdown_table(stats: dict[str, dict[str, Any]], axes: list[str], labels: dict[str, dict[str, Any]]) -> str:
    """The per-variant table (deg, deg/s; intervals 95 %)."""
    head = [*axes, "runs (failed)", "attitude RMS median / p90 / max, deg", "rate RMS median / p90 / max, deg/s",
            "converged batches", "integer success", "mean NEES [95% chi2 interval]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for variant, s in stats.items():
        a, w, c, i, n = (s["attitude_error_deg"], s["rate_error_deg_s"], s["convergence"], s["integers"], s["nees"])
        cells = [str(labels[variant].get(ax, "")) for ax in axes] + [
            f"{s['runs']} ({s['failed']})",
            f"{_f(a['median'], '.3f')} / {_f(a['p90'], '.3f')} / {_f(a['max'], '.3f')}",
            f"{_f(w['median'], '.3f')} / {_f(w['p90'], '.3f')} / {_f(w['max'], '.3f')}",
            f"{_f(c['fraction'], '.3f')} of {c['batches']}",
            f"{_f(i['success_rate'], '.4f')} of {i['checked']}",
            f"{_f(n['mean'], '.2f')} [{_f(n['interval'][0], '.2f')}, {_f(n['interval'][1], '.2f')}] ({n['batches']} batches)",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _x_values(labels: list[Any]) -> tuple[np.ndarray, list[str] | None]:
    try:
        return np.array([float(v) for v in labels]), None
    except (TypeError, ValueError):
        return np.arange(len(labels), dtype=float), [str(v) for v in labels]


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _bars(ax: Any, x: np.ndarray, ticks: list[str] | None, centre: list[float], lo: list[float], hi: list[float],
          fmt: str = "o-", **kw: Any) -> None:
    c, lo_a, hi_a = (np.array(v, dtype=float) for v in (centre, lo, hi))
    ax.errorbar(x, c, yerr=[np.maximum(c - lo_a, 0.0), np.maximum(hi_a - c, 0.0)], fmt=fmt, capsize=4, **kw)
    if ticks is not None:
        ax.set_xticks(x, ticks, rotation=20, fontsize=7)


def _plot_vs_axis(axis: str, stats: dict[str, dict[str, Any]], labels: dict[str, dict[str, Any]],
                  grid_axes: list[str], path: Path) -> Path:
    others = [a for a in grid_axes if a != axis]
    series: dict[str, list[str]] = {}
    for variant in stats:
        key = ", ".join(f"{a}={labels[variant].get(a)}" for a in others)
        series.setdefault(key, []).append(variant)
    fig, panels = plt.subplots(2, 3, figsize=(13, 7.5))
    flat = panels.ravel()
    for key, variants in series.items():
        x, ticks = _x_values([labels[v].get(axis) for v in variants])
        st = [stats[v] for v in variants]

        def spread(name: str, s: list[dict[str, Any]] = st) -> tuple[list[float], list[float], list[float]]:
            return [v[name]["median"] for v in s], [v[name]["p10"] for v in s], [v[name]["p90"] for v in s]

        def interval(name: str, centre: str,
                     s: list[dict[str, Any]] = st) -> tuple[list[float], list[float], list[float]]:
            return [v[name][centre] for v in s], [v[name]["interval"][0] for v in s], [v[name]["interval"][1] for v in s]

        _bars(flat[0], x, ticks, *spread("attitude_error_deg"), label=f"measured {key}".strip())
        _bars(flat[0], x, ticks, *spread("predicted_attitude_deg"), fmt="s--", alpha=0.6,
              label=f"covariance predicts {key}".strip())
        _bars(flat[1], x, ticks, *spread("rate_error_deg_s"), label=key or None)
        _bars(flat[2], x, ticks, *interval("convergence", "fraction"), label=key or None)
        _bars(flat[3], x, ticks, *interval("integers", "success_rate"), label=key or None)
        mean, lo, hi = interval("nees", "mean")  # the interval is where an honest filter's mean falls
        flat[4].vlines(x, lo, hi, color="0.6", lw=6, alpha=0.5)
        flat[4].plot(x, mean, "o-", label=key or None)
        flat[5].plot(x, [s["run_wall_s"]["median"] for s in st], "o-", label=key or None)
    flat[4].axhline(1.0, color="0.4", lw=0.8)
    titles = ["attitude RMS per run, deg (median, 10-90 %)", "rate RMS per run, deg/s (median, 10-90 %)",
              "batches converged to the truth (95 % Wilson)", "integer success rate (95 % Wilson)",
              "mean NEES (grey: 95 % chi2 interval of an honest filter)", "wall time per run, s (median)"]
    for ax, title in zip(flat, titles, strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(axis)
        ax.grid(True, alpha=0.3)
    flat[0].legend(fontsize=7)
    if len(series) > 1:
        flat[1].legend(fontsize=7)
    fig.suptitle(f"campaign figures against {axis}")
    return _save(fig, path)


def _plot_cdf(groups: dict[str, list[dict[str, Any]]], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 5))
    for variant, rows in groups.items():
        err = np.sort(_per_batch([r for r in rows if r.get("status") == "ok"], "attitude_error_deg"))
        if err.size:
            ax.step(err, np.arange(1, err.size + 1) / err.size, where="post", label=f"{variant} ({err.size} batches)")
    ax.set_xlabel("total attitude error of a batch at its epoch, deg")
    ax.set_ylabel("fraction of batches")
    ax.set_title("CDF of the attitude error per variant (batches converged to the truth)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def _plot_nees(groups: dict[str, list[dict[str, Any]]], path: Path) -> Path:
    from scipy.stats import chi2

    n = max(1, len(groups))
    cols = min(3, n)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(4.5 * cols, 3.6 * ((n + cols - 1) // cols)),
                             squeeze=False)
    x = np.linspace(0.0, 4.0, 400)
    for ax, (variant, rows) in zip(axes.ravel(), groups.items(), strict=False):  # spare panels hidden below
        nees = np.array(_per_batch([r for r in rows if r.get("status") == "ok"], "nees"))
        if nees.size:
            ax.hist(nees, bins=np.linspace(0.0, max(4.0, float(nees.max())), 25), density=True, alpha=0.6,
                    label=f"{nees.size} batches, mean {nees.mean():.2f}")
        ax.plot(x, NEES_DOF * chi2.pdf(NEES_DOF * x, NEES_DOF), "k-", label="chi2(6)/6 (honest)")
        ax.set_title(variant, fontsize=8)
        ax.set_xlabel("NEES of a batch")
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(groups):]:
        ax.set_visible(False)
    return _save(fig, path)


def timing(out_dir: Path, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The campaign's own timing: wall time of its invocations against the sum of its runs' times."""
    log_path = out_dir / LOG
    invocations = json.loads(log_path.read_text())["invocations"] if log_path.is_file() else []
    wall = sum(float(i["wall_s"]) for i in invocations)
    runs = sum(_num(r.get("time.total_s")) for r in rows if r.get("time.total_s") is not None)
    return {"invocations": len(invocations), "wall_s": wall, "sum_of_run_s": runs,
            "workers": [i.get("workers") for i in invocations],
            "wall_over_sum_of_runs": wall / runs if runs else math.nan}


def write_campaign_report(out_dir: str | Path) -> dict[str, Any]:
    """Statistics, table and figures of ``DIR/runs.parquet`` into ``DIR/report/``; returns the numbers."""
    out = Path(out_dir)
    rows = read_rows(out)
    if not rows:
        raise ValueError(f"{out / TABLE}: no campaign table (run spin-att campaign SPEC --out {out} first)")
    axes = _axes(rows)
    groups = group_variants(rows)
    params = list(dict.fromkeys(k[len("param."):] for r in rows for k in r if k.startswith("param.")))
    labels = {v: {**{p: rs[0].get(f"param.{p}") for p in params}, **{a: rs[0].get(f"axis.{a}") for a in axes}}
              for v, rs in groups.items()}
    grid_axes = [a for a in axes if a != RANDOM_AXIS]
    plot_axes = grid_axes + ([p for p in params if len({json.dumps(labels[v][p]) for v in groups}) > 1]
                             if RANDOM_AXIS in axes else [])
    stats = {v: variant_stats(rs) for v, rs in groups.items()}
    report_dir = out / "report"
    report_dir.mkdir(exist_ok=True)
    figures = [_plot_cdf(groups, report_dir / "attitude_error_cdf.png"),
               _plot_nees(groups, report_dir / "nees_histogram.png")]
    figures += [_plot_vs_axis(a, stats, labels, grid_axes, report_dir / f"vs_{a}.png") for a in plot_axes]
    table = markdown_table(stats, axes, labels)
    result = {"campaign": rows[0].get("campaign"), "runs": len(rows), "variants": stats,
              "timing": timing(out, rows), "figures": [str(f) for f in figures], "table": table}
    (report_dir / "report.md").write_text(f"# campaign {result['campaign']}\n\n{table}\n")
    (report_dir / "report.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    return result
