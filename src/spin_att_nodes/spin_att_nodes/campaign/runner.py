"""Run a campaign on Dask (``spin-att campaign``): one task per run, results in ``DIR/runs.parquet``.

* **Cluster**: by default a ``dask.distributed.LocalCluster`` on 127.0.0.1 with one worker
  process per core, each single-threaded and with BLAS threads set to 1 (the attitude batch's
  small solves gain nothing from threads); ``scheduler="tcp://HOST:PORT"`` connects to an
  existing cluster instead. Before submitting, every worker must report the client's
  spin_att_nodes version (a run id includes it).
* **Tasks**: ``campaign.task.run_task(spec, run_id, keep_dir)``, one per run, keyed by the run id.
  A worker that dies takes its running task with it; the scheduler gives it to another worker.
* **Results**: as each run completes, its row goes into ``DIR/runs.parquet`` (written anew,
  atomically, with pyarrow; rows in the spec's order) and its summary into
  ``DIR/runs/<run_id>/summary.json`` (a failed run: ``error.txt`` with the traceback). A row holds
  the run's parameters (``axis.<name>`` per swept axis, ``param.<dotted.field>`` per field it
  sets; lists as JSON text), its status and
  error, its timing (``time.*``), and the summary flattened (``summary.<dotted.key>``; lists as
  JSON text). ``DIR/campaign.json`` records each invocation (cluster, runs done, wall time).
* **Resumable**: runs already in the table are skipped (``retry_failed`` reruns the failed ones).
"""
from __future__ import annotations

import datetime as dt
import importlib.util
import json
import os
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spin_att_nodes import __version__
from spin_att_nodes.campaign.spec import CampaignSpec, Run, check_runs
from spin_att_nodes.campaign.task import run_task

TABLE = "runs.parquet"
RUNS_DIR = "runs"
LOG = "campaign.json"
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "SPIN_ATT_WORKER_THREADS": "1",
              "MALLOC_TRIM_THRESHOLD_": "134217728", "MALLOC_MMAP_THRESHOLD_": "33554432"}
"""The environment of every LocalCluster worker, set before numpy loads: one BLAS thread, one
tracker thread (``gnss.workers``: a worker per core is already all cores), and glibc's malloc
thresholds. Dask's default ``MALLOC_TRIM_THRESHOLD_=65536`` pins the mmap threshold
at 128 KiB: every large numpy temporary is then a fresh mmap, and one 6 s flight costs 732722 page
faults and 6.6 s user + 2.8 s sys, against 23119 and 6.2 + 0.2 s with glibc's defaults, and 655 and
5.3 + 0.0 s with these values (measured, one run each)."""


class CampaignError(RuntimeError):
    """The cluster cannot be reached or its workers cannot run this campaign; the message says why."""


@dataclass
class CampaignResult:
    """What one invocation did."""

    out_dir: Path
    total: int
    skipped: int
    done: int = 0
    failed: int = 0
    wall_s: float = 0.0
    scheduler: str = ""
    dashboard: str | None = None
    workers: int = 0
    rows: list[dict[str, Any]] = field(default_factory=list)


def flatten(value: Any, prefix: str) -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{prefix + "a.b": 1}``; lists become JSON text (one column type)."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for key, item in value.items():
            out.update(flatten(item, f"{prefix}{key}."))
        return out
    key = prefix[:-1]
    if isinstance(value, (list, tuple)):
        return {key: json.dumps(value)}
    return {key: value}


def _cell(value: Any) -> Any:
    return value if value is None or isinstance(value, (bool, int, float, str)) else json.dumps(value)


def make_row(spec: CampaignSpec, run: Run, result: dict[str, Any]) -> dict[str, Any]:
    """The table row of a run from what :func:`run_task` returned."""
    row = {"run_id": run.run_id, "variant": run.variant_label, "seed": run.seed}
    row.update({f"axis.{name}": _cell(label) for name, label in run.variant})
    row.update({f"param.{path}": _cell(value) for path, value in run.fields})
    row.update(result["row"])
    if result.get("summary") is not None:
        row.update(flatten(result["summary"], "summary."))
    return row


def failed_result(run: Run, spec: CampaignSpec, exc: BaseException) -> dict[str, Any]:
    """The result of a task that raised outside :func:`run_task`'s own handling (e.g. KilledWorker)."""
    first = str(exc).splitlines()[0] if str(exc) else ""
    return {"row": {"run_id": run.run_id, "campaign": spec.name, "variant": run.variant_label, "seed": run.seed,
                    "version": spec.version, "status": "failed", "error": f"dask: {type(exc).__name__}: {first}"},
            "summary": None, "traceback": repr(exc)}


STRING_COLUMNS = ("error", "failed_step", "bags", "worker", "host", "started_utc", "blas_threads",
                  "malloc_trim_threshold", "malloc_mmap_threshold")
"""Columns that hold text even when every run so far left them empty."""


def read_rows(out_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of ``DIR/runs.parquet`` (none when there is no table yet)."""
    import pyarrow.parquet as pq

    path = Path(out_dir) / TABLE
    if not path.is_file():
        return []
    try:
        return list(pq.read_table(path).to_pylist())
    except Exception as exc:  # pyarrow raises its own types for a damaged file
        raise CampaignError(f"{path}: cannot read the campaign table: {exc}") from None


def _column(name: str, values: list[Any]) -> Any:
    import pyarrow as pa

    if name in STRING_COLUMNS:
        return pa.array([None if v is None else str(v) for v in values], type=pa.string())
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds (e.g. a number here, text there): as JSON text
        return pa.array([None if v is None else json.dumps(v) for v in values], type=pa.string())


def write_table(out_dir: Path, rows: list[dict[str, Any]], order: dict[str, int]) -> None:
    """Write every row to ``DIR/runs.parquet`` atomically, in the spec's run order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = sorted(rows, key=lambda r: (order.get(r["run_id"], len(order)), r["run_id"]))
    names = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.table({n: _column(n, [r.get(n) for r in rows]) for n in names})
    tmp = out_dir / f".{TABLE}.tmp{os.getpid()}"
    pq.write_table(table, tmp)
    tmp.replace(out_dir / TABLE)


def _write_run_files(out_dir: Path, run: Run, result: dict[str, Any]) -> None:
    run_dir = out_dir / RUNS_DIR / run.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("summary.json", "error.txt"):
        (run_dir / stale).unlink(missing_ok=True)
    if result.get("summary") is not None:
        (run_dir / "summary.json").write_text(json.dumps(result["summary"], indent=2) + "\n")
    if result.get("traceback"):
        (run_dir / "error.txt").write_text(f"{result['row'].get('error')}\n\n{result['traceback']}")


@contextmanager
def _client(scheduler: str | None, workers: int | None, dashboard_address: str | None,
            connect_timeout_s: float) -> Iterator[Any]:
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else len(os.sched_getaffinity(0))
    # The nanny sets these in each worker process before it starts (instead of dask's defaults).
    with dask.config.set({"distributed.nanny.pre-spawn-environ": dict(WORKER_ENV)}):
        # Every server on loopback: without a dashboard the scheduler's HTTP server (health, metrics)
        # would otherwise take :8787 on all interfaces.
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=dashboard_address or "127.0.0.1:0",
                               scheduler_kwargs={"dashboard": dashboard_address is not None}, env=WORKER_ENV)
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def _worker_version() -> str:
    import spin_att_nodes

    return spin_att_nodes.__version__


def _check_workers(client: Any) -> int:
    """Number of workers; each must import spin_att_nodes at the client's version."""
    client.wait_for_workers(1, timeout=60)
    try:
        versions = client.run(_worker_version)
    except Exception as exc:  # whatever the workers raised, in one line
        raise CampaignError(f"the Dask workers cannot import spin_att_nodes ({type(exc).__name__}: {exc}); "
                            f"install the same spin_att version ({__version__}) on every worker") from None
    wrong = {w: v for w, v in versions.items() if v != __version__}
    if wrong:
        worker, version = next(iter(wrong.items()))
        raise CampaignError(f"worker {worker} has spin_att_nodes {version}, this client {__version__}: "
                            f"install the same version on every worker")
    return len(versions)


def _log(out_dir: Path, entry: dict[str, Any]) -> None:
    path = out_dir / LOG
    log = json.loads(path.read_text()) if path.is_file() else {"invocations": []}
    log["invocations"].append(entry)
    path.write_text(json.dumps(log, indent=2) + "\n")


def _identity(items: Iterable[Any], total: int, desc: str) -> Iterable[Any]:
    return items


def run_campaign(
    spec: CampaignSpec,
    out_dir: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    keep_bags: bool = False,
    retry_failed: bool = False,
    dashboard_address: str | None = "127.0.0.1:8787",
    connect_timeout_s: float = 20.0,
    progress: Callable[[Iterable[Any], int, str], Iterable[Any]] = _identity,
    announce: Callable[[str], None] = lambda line: None,
) -> CampaignResult:
    """Run every run of ``spec`` not yet in ``out_dir``'s table (see the module docstring)."""
    from distributed import as_completed

    out = Path(out_dir)
    runs = check_runs(spec)
    order = {r.run_id: i for i, r in enumerate(runs)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "spec.json").write_text(json.dumps({"name": spec.name, "scenario": spec.scenario_name,
                                               "params": spec.params_source, "seeds": list(spec.seeds),
                                               "steps": list(spec.steps), "axes": [a.name for a in spec.axes],
                                               "version": spec.version}, indent=2) + "\n")
    rows = read_rows(out)
    skip = {r["run_id"] for r in rows if not (retry_failed and r.get("status") != "ok")}
    rows = [r for r in rows if r["run_id"] in skip]
    todo = [r for r in runs if r.run_id not in skip]
    result = CampaignResult(out_dir=out, total=len(runs), skipped=len(runs) - len(todo))
    if not todo:
        return result
    keep_dir = str((out / RUNS_DIR).resolve()) if keep_bags else None
    started = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    with _client(scheduler, workers, dashboard_address, connect_timeout_s) as client:
        result.workers = _check_workers(client)
        result.scheduler = str(client.scheduler.address)
        result.dashboard = client.dashboard_link if scheduler is not None or dashboard_address is not None else None
        if scheduler is None and dashboard_address is not None and importlib.util.find_spec("bokeh") is None:
            result.dashboard = None
        announce(f"campaign {spec.name}: {len(todo)} runs to do ({result.skipped} already in {out / TABLE}) on "
                 f"{result.workers} Dask workers, scheduler {result.scheduler}; dashboard: "
                 + (result.dashboard or "unavailable (none asked for, or bokeh not installed)"))
        by_key = {}
        futures = []
        for run in todo:
            fut = client.submit(run_task, spec, run.run_id, keep_dir, key=f"spin-att-run-{run.run_id}", pure=False)
            by_key[fut.key] = run
            futures.append(fut)
        for fut in progress(as_completed(futures), len(futures), f"campaign {spec.name}"):
            run = by_key[fut.key]
            try:
                res = fut.result()
            except Exception as exc:  # the task could not run: a worker lost too often, ...
                res = failed_result(run, spec, exc)
            _write_run_files(out, run, res)
            row = make_row(spec, run, res)
            rows.append(row)
            result.rows.append(row)
            result.done += 1
            result.failed += row.get("status") != "ok"
            write_table(out, rows, order)
            fut.release()
    result.wall_s = time.perf_counter() - t0
    _log(out, {"started_utc": started,
               "scheduler": "LocalCluster" if scheduler is None else scheduler, "workers": result.workers,
               "runs_done": result.done, "runs_failed": result.failed, "runs_skipped": result.skipped,
               "wall_s": result.wall_s, "version": __version__})
    return result
