"""``summary.json`` and the terminal summary of a processed bag.

Every figure comes from the scoring tools, unchanged: ``scoring/attitude.py`` (attitude and
rate errors, batches, NEES, integers; needs ``/truth/*``), ``scoring/tracks.py`` (tracking,
needs ``/truth/tracks``), and the run information that ``process`` / ``graph`` store in the bag
(``pipeline/process.py: read_run_info``: flight time, wall time, realtime factor). A figure the
bag cannot give (no truth, no run information) is ``null``, with the reason under ``notes``.

Keys (at least): ``attitude_error_deg`` {rms_total, rms_transverse, rms_spin_axis, max_total},
``rate_error_deg_s`` {rms}, ``batches`` {total, converged}, ``ambiguity`` {success_rate},
``nees`` {mean}, ``tracking`` {detection_rate, phase_nees_mean}, ``timing`` {flight_s, wall_s,
realtime_factor}; ``predicted`` {attitude_rms_deg, rate_rms_deg_s, batches}: what the batches'
covariances claim, the one accuracy figure a real flight (no truth) has
(``scoring/attitude.py: predicted_accuracy``); plus the rest of both scorers' output,
``reference``, ``figures``, ``notes``.

Extension modules ``spin_att_nodes.report.mag_hci`` (issue 7) and ``spin_att_nodes.report.smoother``
(issue 13), when installed, are called in that order as ``extend(bag, out_dir, summary) ->
list[Path]``: each adds its keys (e.g. ``solutions``, ``solutions.smoother``) to ``summary`` and
returns the figures it wrote.
"""
from __future__ import annotations

import importlib
import importlib.util
import json
import math
from pathlib import Path
from typing import Any

from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.pipeline.process import read_run_info
from spin_att_nodes.report.data import FlightData
from spin_att_nodes.report.figures import write_figures
from spin_att_nodes.scoring import attitude as score_attitude
from spin_att_nodes.scoring import tracks as score_tracks

EXTENSIONS = ("spin_att_nodes.report.mag_hci", "spin_att_nodes.report.smoother")
"""Report extensions called when installed (see the module docstring)."""


def _clean(value: Any) -> Any:
    """JSON-safe copy: NaN/inf -> None, numpy scalars -> Python numbers."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _attitude_without_truth(data: FlightData) -> dict[str, Any]:
    n_total = len(data.batches)
    flagged = sum(1 for b in data.batches if b.converged)
    nan4 = {"rms_total": None, "rms_transverse": None, "rms_spin_axis": None, "max_total": None}
    return {
        "attitude_error_deg": nan4, "rate_error_deg_s": {"rms": None},
        "batches": {"total": n_total, "converged": None, "flagged_converged": flagged},
        "ambiguity": {"success_rate": None}, "nees": {"mean": None},
    }


def build_summary(bag: str | Path, data: FlightData) -> dict[str, Any]:
    """The summary of ``bag`` (see the module docstring)."""
    bag = Path(bag)
    with BagReader(bag) as reader:
        topics = reader.topics
    notes: list[str] = []
    summary: dict[str, Any] = {"bag": str(bag)}
    if "/truth/attitude" in topics and "/truth/angular_velocity" in topics:
        summary.update(score_attitude.score(score_attitude.read_inputs(bag)))
    else:
        summary.update(_attitude_without_truth(data))
        notes.append("no /truth/attitude: attitude errors, NEES and integer success are not scored")
    if "/truth/tracks" in topics and "/gnss/tracks" in topics:
        summary["tracking"] = score_tracks.score_bag(bag)
    else:
        summary["tracking"] = {"detection_rate": None, "phase_nees_mean": None}
        notes.append("no /truth/tracks or /gnss/tracks: tracking is not scored")
    info = read_run_info(bag)
    if info is not None:
        summary["timing"] = {"flight_s": info["flight_s"], "wall_s": info["wall_s"],
                             "realtime_factor": info["realtime_factor"], "command": info["command"],
                             "complete": info["complete"]}
    else:
        summary["timing"] = {"flight_s": None, "wall_s": None, "realtime_factor": None}
        notes.append("no run information in the bag (not written by spin-att process/graph)")
    summary["predicted"] = score_attitude.predicted_accuracy(data.batches)
    summary["reference"] = [r.label for r in data.references()]
    batches = sorted(data.batches, key=stamp_ns)
    summary["not_converged_reasons"] = sorted({str(b.status_reason) for b in batches if not b.converged})
    summary["notes"] = notes
    return summary


def write_report(bag: str | Path, out_dir: str | Path) -> dict[str, Any]:
    """Figures and ``summary.json`` of ``bag`` into ``out_dir``; returns the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = FlightData.read(bag)
    summary = build_summary(bag, data)
    figures = write_figures(data, out)
    for name in EXTENSIONS:
        if importlib.util.find_spec(name) is not None:
            figures += importlib.import_module(name).extend(Path(bag), out, summary)
    summary["figures"] = [str(p) for p in figures]
    summary = _clean(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n")
    return summary


def _fmt(value: Any, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def terminal_summary(summary: dict[str, Any]) -> str:
    """A few lines for the terminal."""
    att, rate, b = summary["attitude_error_deg"], summary["rate_error_deg_s"], summary["batches"]
    trk, tim, pred = summary["tracking"], summary["timing"], summary.get("predicted", {})
    lines = [
        f"attitude error (converged batches, vs truth): RMS total {_fmt(att['rms_total'], '.3f')} deg "
        f"(transverse {_fmt(att['rms_transverse'], '.3f')}, spin axis {_fmt(att['rms_spin_axis'], '.3f')}), "
        f"max {_fmt(att['max_total'], '.3f')} deg",
        f"spin-rate error RMS: {_fmt(rate['rms'], '.4f')} deg/s",
        f"the batches' covariances predict (no truth needed): attitude RMS "
        f"{_fmt(pred.get('attitude_rms_deg'), '.3f')} deg, spin-rate RMS "
        f"{_fmt(pred.get('rate_rms_deg_s'), '.4f')} deg/s",
        f"batches: {b['total']} total, {_fmt(b['converged'], 'd')} converged to the truth; "
        f"NEES mean {_fmt(summary['nees']['mean'], '.2f')}; "
        f"integer success {_fmt(summary['ambiguity']['success_rate'], '.3f')}",
        f"tracking: detection rate {_fmt(trk['detection_rate'], '.3f')}, phase NEES mean "
        f"{_fmt(trk['phase_nees_mean'], '.2f')}",
        f"timing: {_fmt(tim['flight_s'], '.1f')} s of flight in {_fmt(tim['wall_s'], '.1f')} s wall "
        f"({_fmt(tim['realtime_factor'], '.2f')}x realtime)",
    ]
    lines += summary.get("solutions_table", [])  # issue 7: GPS, mag/HCI and joint vs truth (report/mag_hci.py)
    lines += [f"note: {n}" for n in summary.get("notes", [])]
    return "\n".join(lines)
