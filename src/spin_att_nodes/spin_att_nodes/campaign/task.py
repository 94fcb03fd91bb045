"""One campaign run, as a pure function of (spec, run id): simulate, process, score.

:func:`run_task` is what a Dask worker executes. It calls the project's own functions in the
worker's process (``sim.simulate.simulate``, ``pipeline.process.run_process``,
``report.summary.build_summary`` plus the mag/HCI solutions of ``report/mag_hci.py``), never a
subprocess, in a scratch directory of the worker's own (deleted afterwards), or in
``keep_dir/<run_id>/`` with ``--keep-bags`` (which must then be a path the workers can write:
the client's DIR on one machine, a shared filesystem on a cluster).

It returns the run's row: parameters, status and timing, plus the summary (a nested dict, the
``summary.json`` of ``spin-att report`` without its figures); the client writes both. Any
exception of a step makes a failed row that names the step and the error, with the
traceback; the campaign goes on.
"""
from __future__ import annotations

import datetime as dt
import os
import shutil
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from spin_att_nodes.campaign.spec import CampaignSpec, Run

SCRATCH_ENV = "SPIN_ATT_CAMPAIGN_SCRATCH"
"""Where workers make their scratch directories (default: the system temporary directory)."""


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"local:{os.getpid()}"


def _score(bag: Path) -> dict[str, Any]:
    """``summary.json`` of ``spin-att report`` (``report/summary.py``), with the solutions of
    ``scoring/mag_hci.py`` when the bag has truth, without drawing the figures."""
    from spin_att_nodes.io.bag import BagReader
    from spin_att_nodes.report.data import FlightData
    from spin_att_nodes.report.summary import _clean, build_summary
    from spin_att_nodes.scoring import mag_hci as score_mag_hci

    summary = build_summary(bag, FlightData.read(bag))
    with BagReader(bag) as reader:
        if all(t in reader.topics for t in score_mag_hci.TRUTH):
            summary["solutions"] = score_mag_hci.score_solutions(bag)
    summary.pop("bag", None)
    return dict(_clean(summary))


def _steps(spec: CampaignSpec, run: Run, work: Path, row: dict[str, Any]) -> dict[str, Any] | None:
    from spin_att_nodes.pipeline.process import run_process
    from spin_att_nodes.pipeline.registry import build_stages, graph_specs
    from spin_att_nodes.sim.simulate import simulate

    summary: dict[str, Any] | None = None
    sim_bag, out_bag = work / "simulated", work / "processed"
    for step in spec.steps:
        row["failed_step"] = step
        t0 = time.perf_counter()
        if step == "simulate":
            scenario = spec.scenario_for(run)
            row["flight_s"] = scenario.window.duration_s
            counts = simulate(scenario, sim_bag)
            row["bursts"] = counts.get("/rf/bursts", 0)
        elif step == "process":
            stages = build_stages(spec.params_for(run), graph_specs(spec.stages), where=f"run {run.run_id}")
            result = run_process(sim_bag, out_bag, stages, drop_raw=True)
            row["dropped_messages"] = result.dropped
        elif step == "score":
            summary = _score(out_bag)
        row[f"time.{step}_s"] = time.perf_counter() - t0
    row["failed_step"] = None
    return summary


def run_task(spec: CampaignSpec, run_id: str, keep_dir: str | None = None) -> dict[str, Any]:
    """Run ``run_id`` of ``spec``; returns ``{"row": {...}, "summary": {...} | None, "traceback": str | None}``."""
    run = spec.run(run_id)
    row: dict[str, Any] = {
        "run_id": run.run_id, "campaign": spec.name, "variant": run.variant_label, "seed": run.seed,
        "version": spec.version, "status": "ok", "error": None, "worker": _worker_name(),
        "host": socket.gethostname(), "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "malloc_trim_threshold": os.environ.get("MALLOC_TRIM_THRESHOLD_"),
        "malloc_mmap_threshold": os.environ.get("MALLOC_MMAP_THRESHOLD_"),
        "started_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    keep = keep_dir is not None
    if keep_dir is not None:
        work = Path(keep_dir) / run.run_id
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir(parents=True)
    else:
        work = Path(tempfile.mkdtemp(prefix=f"spin_att_run_{run.run_id}_", dir=os.environ.get(SCRATCH_ENV)))
    t0 = time.perf_counter()
    summary, tb = None, None
    try:
        summary = _steps(spec, run, work, row)
    except Exception as exc:  # whatever a step raised, the run is a failed row
        row["status"] = "failed"
        row["error"] = f"{row['failed_step']}: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        tb = traceback.format_exc()
    finally:
        if not keep:
            shutil.rmtree(work, ignore_errors=True)
    row["time.total_s"] = time.perf_counter() - t0
    row["bags"] = str(work) if keep else None
    return {"row": row, "summary": summary, "traceback": tb}
