"""Campaigns on real Dask clusters: a LocalCluster, and `dask scheduler` + `dask worker` processes.

Short flights (3 s, one 2 s batch, no mag/HCI stage) keep each run to a few seconds of CPU.
Every server listens on 127.0.0.1 only, without dashboards.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from spin_att_nodes.campaign.runner import TABLE, WORKER_ENV, CampaignError, read_rows, run_campaign
from spin_att_nodes.campaign.spec import spec_from_dict

SHORT: dict[str, Any] = {
    "name": "short", "scenario": "mica_ideal", "seeds": [1, 2], "stages": ["tracker", "diff_phase", "attitude"],
    "set": {"window.duration_s": 3.0, "attitude.batch_length_s": 2.0, "attitude.batch_period_s": 2.0},
    "grid": {"bursts.duration_s": [0.0114, 0.0228]},
}
"""4 runs: 2 burst lengths x 2 seeds."""
NOT_COMPARED = ("worker", "host", "started_utc", "time.", "summary.timing.", "bags")
"""Columns that may differ between two executions of the same run (where and how fast it ran)."""


def figures(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per run id, every column except where and how long it ran."""
    return {r["run_id"]: {k: v for k, v in r.items() if not k.startswith(NOT_COMPARED)} for r in rows}


def _local(spec: dict[str, Any], out: Path, **kw: Any) -> Any:
    return run_campaign(spec_from_dict(spec), out, workers=2, dashboard_address=None, **kw)


@pytest.fixture(scope="module")
def local_campaign(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    out = tmp_path_factory.mktemp("local") / "campaign"
    return out, _local(SHORT, out)


def test_four_run_campaign_on_a_local_cluster_gives_four_rows(local_campaign: tuple[Path, Any],
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    out, result = local_campaign
    rows = read_rows(out)
    assert (result.total, result.done, result.failed, result.workers) == (4, 4, 0, 2)
    assert len(rows) == 4 and len({r["run_id"] for r in rows}) == 4
    assert [(r["axis.bursts.duration_s"], r["seed"]) for r in rows] == [(0.0114, 1), (0.0114, 2), (0.0228, 1),
                                                                         (0.0228, 2)]
    assert all(r["status"] == "ok" and r["error"] is None for r in rows)
    assert len({r["worker"] for r in rows}) == 2  # both worker processes ran runs
    assert all(r["blas_threads"] == "1" and r["malloc_mmap_threshold"] == WORKER_ENV["MALLOC_MMAP_THRESHOLD_"] for r in rows)
    for r in rows:  # each summary.json kept, and its figures flattened into the row
        summary = json.loads((out / "runs" / r["run_id"] / "summary.json").read_text())
        assert r["summary.attitude_error_deg.rms_total"] == summary["attitude_error_deg"]["rms_total"]
        assert r["summary.batches.total"] == summary["batches"]["total"] >= 1
        assert r["param.window.duration_s"] == 3.0 and r["flight_s"] == 3.0
        assert r["time.total_s"] >= r["time.simulate_s"] + r["time.process_s"] > 0
    assert not list((out / "runs").glob("*/*/metadata.yaml"))  # bags deleted after scoring


def test_rerun_skips_the_finished_runs(local_campaign: tuple[Path, Any]) -> None:
    out, _ = local_campaign
    before = (out / TABLE).read_bytes()
    again = _local(SHORT, out)
    assert (again.total, again.skipped, again.done, again.workers) == (4, 4, 0, 0)  # no cluster was started
    assert (out / TABLE).read_bytes() == before


def test_unreachable_scheduler_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(CampaignError, match=r"cannot connect to the Dask scheduler at tcp://127\.0\.0\.1:9"):
        run_campaign(spec_from_dict(SHORT), tmp_path / "c", scheduler="tcp://127.0.0.1:9", connect_timeout_s=2.0)


# ---- a real scheduler: `dask scheduler` and two `dask worker` processes on loopback ----

def _dask(*args: str) -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe), *args] if exe.is_file() else [sys.executable, "-m", "dask", *args]


class DaskProcesses:
    """A scheduler and named workers, each its own process group, on 127.0.0.1."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.file = tmp / "scheduler.json"
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: list[Any] = []
        # As README's cluster section says: BLAS threads 1, and glibc's malloc thresholds raised.
        env = {**os.environ, "DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON": json.dumps(WORKER_ENV)}
        self._start("scheduler", _dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                       "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(self.file)), env)
        deadline = time.monotonic() + 60
        while not self.file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        self.address = json.loads(self.file.read_text())["address"]
        for name in ("wA", "wB"):
            self._start(name, _dask("worker", self.address, "--name", name, "--host", "127.0.0.1", "--nworkers", "1",
                                    "--nthreads", "1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"), env)

    def _start(self, name: str, cmd: list[str], env: dict[str, str]) -> None:
        self.logs.append((self.tmp / f"{name}.log").open("wb"))  # closed in close()
        self.procs[name] = subprocess.Popen(cmd, stdout=self.logs[-1], stderr=subprocess.STDOUT, env=env,
                                            start_new_session=True)

    def kill(self, name: str) -> None:
        """SIGKILL a worker's nanny and worker process at once."""
        os.killpg(self.procs[name].pid, signal.SIGKILL)
        self.procs[name].wait(10)

    def close(self) -> None:
        for name in reversed(list(self.procs)):
            proc = self.procs[name]
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(20)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(10)
        for log in self.logs:
            log.close()


@pytest.fixture(scope="module")
def dask_processes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaskProcesses]:
    procs = DaskProcesses(tmp_path_factory.mktemp("dask"))
    try:
        from distributed import Client

        with Client(procs.address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        yield procs
    finally:
        procs.close()
    assert all(p.poll() is not None for p in procs.procs.values())


def test_campaign_on_an_existing_scheduler_gives_the_same_table(local_campaign: tuple[Path, Any],
                                                                 dask_processes: DaskProcesses, tmp_path: Path) -> None:
    """Also the determinism test: the same campaign run twice (other processes, another cluster)
    gives identical figures."""
    out, _ = local_campaign
    result = run_campaign(spec_from_dict(SHORT), tmp_path / "c", scheduler=dask_processes.address)
    rows = read_rows(tmp_path / "c")
    assert (result.done, result.failed, result.workers, result.scheduler) == (4, 0, 2, dask_processes.address)
    assert {r["worker"] for r in rows} <= set(_workers(dask_processes).values())
    assert all(r["blas_threads"] == "1" and r["malloc_mmap_threshold"] == WORKER_ENV["MALLOC_MMAP_THRESHOLD_"] for r in rows)
    local = figures(read_rows(out))
    assert figures(rows) == {k: local[k] for k in figures(rows)}


def _workers(procs: DaskProcesses) -> dict[str, str]:
    from distributed import Client

    with Client(procs.address, timeout=30) as client:
        return {w["name"]: addr for addr, w in client.scheduler_info(n_workers=-1)["workers"].items()}


def test_a_failing_run_is_a_failed_row_and_the_others_finish(dask_processes: DaskProcesses, tmp_path: Path) -> None:
    # A window 200000 s after launch lies outside the shipped navigation file: simulate raises.
    spec = {**SHORT, "seeds": [1], "grid": {"window.start_after_launch_s": [200.0, 200000.0]},
            "set": {**SHORT["set"], "bursts.duration_s": 0.0114}}

    def run(**kw: Any) -> Any:
        return run_campaign(spec_from_dict(spec), tmp_path / "c", scheduler=dask_processes.address, **kw)

    result = run(keep_bags=True)
    rows = {r["axis.window.start_after_launch_s"]: r for r in read_rows(tmp_path / "c")}
    assert (result.done, result.failed) == (2, 1)
    bad, good = rows[200000.0], rows[200.0]
    assert bad["status"] == "failed" and bad["failed_step"] == "simulate"
    assert "simulate: ScenarioError" in bad["error"] and "brdc0010.22n" in bad["error"]
    assert bad["summary.attitude_error_deg.rms_total"] is None
    assert "Traceback" in (tmp_path / "c" / "runs" / bad["run_id"] / "error.txt").read_text()
    assert good["status"] == "ok" and good["summary.batches.total"] >= 1
    kept = tmp_path / "c" / "runs" / good["run_id"]  # --keep-bags: both bags, finalized
    assert good["bags"] == str(kept.resolve())
    assert (kept / "simulated" / "metadata.yaml").is_file() and (kept / "processed" / "metadata.yaml").is_file()
    again = run()  # failed rows count as done ...
    assert again.done == 0
    retried = run(retry_failed=True)  # ... unless asked to retry them
    assert (retried.done, retried.failed, len(read_rows(tmp_path / "c"))) == (1, 1, 2)


def test_a_worker_killed_mid_campaign_has_its_runs_redone_elsewhere(local_campaign: tuple[Path, Any],
                                                                    dask_processes: DaskProcesses,
                                                                    tmp_path: Path) -> None:
    from distributed import Client

    out, _ = local_campaign
    workers = _workers(dask_processes)
    result: dict[str, Any] = {}
    thread = threading.Thread(target=lambda: result.update(run=run_campaign(
        spec_from_dict(SHORT), tmp_path / "c", scheduler=dask_processes.address)))
    thread.start()
    in_flight: list[str] = []
    with Client(dask_processes.address, timeout=30) as client:
        deadline = time.monotonic() + 240
        while not in_flight and time.monotonic() < deadline:  # wait until wA runs a task, then kill it
            in_flight = [str(k) for k in client.processing().get(workers["wA"], ())]
            time.sleep(0.1)
        assert in_flight, "worker wA never got a run"
        dask_processes.kill("wA")
    thread.join(600)
    rows = read_rows(tmp_path / "c")
    assert result["run"].done == 4 and result["run"].failed == 0
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in spec_from_dict(SHORT).runs())  # each once
    by_key = {f"spin-att-run-{r['run_id']}": r for r in rows}
    assert all(by_key[k]["worker"] == workers["wB"] for k in in_flight)  # the killed worker's runs, redone on wB
    local = figures(read_rows(out))
    assert figures(rows) == {k: local[k] for k in figures(rows)}
