"""``make bench``: the one place speed is measured (no timed assertions in the tests).

Times, on the default 60 s MICA-like bag (``bags/cache/mica_realistic_60s``, simulated when missing):

* ``simulate``: the simulator writing the default flight (into a scratch bag when the cached
  one already exists, so the figure is always measured);
* ``track``, ``diff_phase``, ``attitude``, ``attitude_smoother`` (and ``mag_hci`` when
  installed): each stage's own time inside one ``spin-att process`` run (its ``on_message`` and
  ``finish`` calls, measured where the stage runs: the tracker in the worker process,
  ``pipeline/pipelined.py``); ``attitude_smoother_300s``: the flight-long smoother's on the 300 s flight;
* ``process``: the whole ``spin-att process`` command (a child process: start-up, bag reading
  and writing included), with ``startup_s``, its start-up before the first message (interpreter,
  imports, stage construction, bag opening, the worker's start; from the run information), the CPU
  time of its main and worker processes (how the work falls on the two cores) and the wall time
  each waited for the other (``main_wait_s``, ``worker_wait_s``: which one holds the other up);
* ``cli_help``: ``spin-att --help``, the best of 3;
* ``numba``: a 1 s ``simulate`` and ``process`` of the 10 s fixture bag in fresh processes on
  numba's JIT with an empty numba cache (cold: every kernel compiles) and again with the cache it
  left (warm: load); and, where ``make setup`` built the kernels ahead of time
  (:mod:`spin_att_nodes.aot`; ``aot`` in the results says whether every step used them), that
  ``process`` with the build against the JIT's with its cache; every other step runs after a
  warm-up that fills numba's cache, so none of them pays a compile (nor Python's: ``make bench``
  runs after ``make setup``, which byte-compiles the sources);
* ``graph``: the whole ``spin-att graph --drop-raw`` run, every node its own OS process (DDS on
  loopback), start-up included, as ``make demo`` runs it;
* ``graph_floor``: the floor of the graph's design on this machine
  (:mod:`spin_att_nodes.nodes.graph_floor`): the graph's processes, topics, QoS and messages with
  every stage node a stand-in that spends its stage's measured CPU per message and does nothing
  else of ours; ``imports_s`` (the least serial start) plus its time after the forks, set against
  ``process`` as the graph is: a floor for any implementation of the design with these stages and
  codecs, with the CPU its stand-ins' decoding and encoding took (``codec_cpu_s``);
* ``ratios``: ``process``, ``graph`` and ``graph_floor`` again, interleaved, ``--ratio-rounds``
  rounds (default 3): each round's graph / process and floor / process ratios of realtime factors,
  and their medians. The ratio sets two runs taken a minute apart against each other, and on a
  shared host one slow minute for one of them moves it by 0.2 (``process`` 4.3 s in one round,
  6.0 s in the next, same code): the median of interleaved rounds is the figure to read;
* ``process_300s``: ``spin-att process`` on the 300 s flight of ``simulate --start 180 --duration
  300`` (``bags/cache/mica_300s``, simulated when missing), to show the cost growing linearly
  with flight length (skip with ``--no-long``).
* ``campaign``: 10 runs of a 6 s flight (simulate, process, score), first one after another in
  this process, then as ``spin-att campaign`` on a LocalCluster with one worker per core (cluster
  start-up included); its ratio to the first (``--campaign-only`` runs just this entry).

Each timed entry also records ``host_gauge_s``, the host's speed just before and just after it
(:func:`host_gauge_s`: a fixed pure-Python loop): on a shared host the same code's figures move
by up to 2x with it.

``--steps`` runs only the named entries (e.g. ``--steps process,graph``; the stage entries come
with ``process``). Prints each one's realtime factor (flight time / wall time) and its CPU time (user + system, of
the children too for the graph: on a loaded machine CPU time says more than wall time), and
writes ``bench/results.json``; for the attitude stage also the mean time per batch and the mean
number of restarts. A cProfile run of ``process`` on the default flight writes its top entries
(cumulative and own time) to ``bench/profile.txt`` (skip with ``--no-profile``).
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from spin_att_nodes import aot
from spin_att_nodes.cli._flight_progress import FlightProgress
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.pipeline.process import ProcessResult, read_run_info, run_process
from spin_att_nodes.pipeline.registry import default_params_file, stages_from_file
from spin_att_nodes.sim.scenario import Scenario, load_scenario
from spin_att_nodes.sim.simulate import DEFAULT_BAG, simulate_in_place

R = TypeVar("R")

LONG_BAG = Path("bags/cache/mica_300s")
LONG_START_S, LONG_DURATION_S = 180.0, 300.0
"""The long flight of ``make bench``: ``simulate --start 180 --duration 300``."""
PROFILE_TOP = 40
"""Entries of each ``bench/profile.txt`` table."""
GAUGE_ADDITIONS = 10_000_000
"""Integer additions of :func:`host_gauge_s`'s loop: 0.36-0.78 s on the 2-core machine, long enough
to average over the host's second-to-second changes of speed."""

LABELS = {"tracker": "track"}
BATCH_TOPICS = {"attitude": ("/attitude/batch",), "mag_hci": ("/attitude/mag_hci/batch",),
                "attitude_joint": ("/attitude/joint/batch",)}
"""The batch topic of each batch stage (for the per-batch figures)."""
"""Benchmark names of the stages whose name differs (issue 6 says 'track')."""


@dataclass
class StageTiming:
    """One stage's time inside a ``process`` run (from its run information) and its batches."""

    name: str
    wall_s: float
    cpu_s: float
    batches: list[Any] = field(default_factory=list)


def _entry(flight_s: float, wall_s: float, **extra: Any) -> dict[str, Any]:
    return {"flight_s": flight_s, "wall_s": wall_s, "realtime_factor": flight_s / wall_s if wall_s > 0 else None,
            **extra}


def host_gauge_s(additions: int = GAUGE_ADDITIONS) -> float:
    """Seconds this host takes now for a pure-Python loop of ``additions`` integer additions.

    A shared host's speed changes from one minute to the next (up to 2x on the 2-core machine,
    with no steal time reported inside the VM and a load average that does not see it), and
    every realtime factor with it. The bench times this fixed loop before and after each timed
    step (:func:`_gauged`), so that a figure can be read against the host's speed around it and
    two benches against each other (lower = faster host). It is a bracket, not a reading during
    the step: the speed can change within seconds."""
    t0 = time.perf_counter()
    total = 0
    for i in range(additions):
        total += i
    return time.perf_counter() - t0


def _gauged(step: Callable[[], R]) -> tuple[R, list[float]]:
    """``step()`` and the host gauge (:func:`host_gauge_s`) just before and just after it."""
    before = host_gauge_s()
    out = step()
    return out, [before, host_gauge_s()]


def _cpu_s(who: int = resource.RUSAGE_SELF) -> float:
    use = resource.getrusage(who)
    return use.ru_utime + use.ru_stime


def time_simulate(bag: Path, scratch: Path, scenario: Scenario | None = None) -> tuple[Path, dict[str, Any]]:
    """Simulate ``scenario`` (default: the default flight) into ``bag`` if missing, else into
    ``scratch``, and time it."""
    from spin_att_nodes.cli._progress import progress

    scenario = scenario or load_scenario()
    target = scratch / f"simulated_{bag.name}" if (bag / "metadata.yaml").is_file() else bag
    t0, c0 = time.perf_counter(), _cpu_s()
    simulate_in_place(scenario, target, progress)
    wall_s, cpu_s = time.perf_counter() - t0, _cpu_s() - c0
    return bag, _entry(scenario.window.duration_s, wall_s, cpu_s=cpu_s)


def long_scenario() -> Scenario:
    """The default scenario over the long window (``--start 180 --duration 300``)."""
    return load_scenario().replace("window", start_after_launch_s=LONG_START_S, duration_s=LONG_DURATION_S)


def time_process(bag: Path, out: Path, params: Path | None, label: str) -> tuple[list[StageTiming], Any, float]:
    """``spin-att process`` over ``bag`` as a child process (start-up included); returns each
    stage's timing (with its batches, read back from ``out``), the result and the CPU s.

    The result's ``wall_s`` is the command's; ``startup_s`` its start-up before the first message.
    """
    cmd = [sys.executable, "-m", "spin_att_nodes.cli", "process", str(bag), str(out)]
    cmd += ["--params", str(params)] if params else []
    print(f"{label} ...", flush=True)
    t0, c0 = time.perf_counter(), _cpu_s(resource.RUSAGE_CHILDREN)
    run = subprocess.run(cmd, capture_output=True, text=True,
                         env={**os.environ, "CI": "true"})
    wall_s, cpu_s = time.perf_counter() - t0, _cpu_s(resource.RUSAGE_CHILDREN) - c0
    info = read_run_info(out)
    if run.returncode != 0 or info is None:
        raise RuntimeError(f"bench: spin-att process failed (status {run.returncode}): {run.stderr.strip()[-500:]}")
    result = ProcessResult(**{k: v for k, v in info.items() if k in ProcessResult.__dataclass_fields__})
    result.wall_s = wall_s
    stages = [StageTiming(name, result.stage_wall_s[name], result.stage_cpu_s[name]) for name in result.stages]
    with BagReader(out) as reader:
        for topic, _, _, msg in reader.messages([t for t in reader.topics if t.endswith("/batch")]):
            for st in stages:
                if topic in BATCH_TOPICS.get(st.name, ()):
                    st.batches.append(msg)
    return stages, result, cpu_s


def time_cli_help(repeats: int = 3) -> dict[str, Any]:
    """``spin-att --help`` (the best of ``repeats``): the start-up every command pays at least."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "spin_att_nodes.cli", "--help"], capture_output=True, check=True)
        walls.append(time.perf_counter() - t0)
    return {"wall_s": min(walls)}


NUMBA_BAG = Path("bags/mica_small")
"""The 10 s fixture bag whose processing compiles (or loads) every compiled kernel of ``process``."""


def _numba_runs(scratch: Path, env: dict[str, str], simulate: bool = True) -> tuple[float, float]:
    """A 1 s ``simulate`` (the IF synthesis kernels; unless ``simulate`` is false) and ``process
    --one-process`` of :data:`NUMBA_BAG` (the tracker's, LAMBDA's, the integer fixing's and the
    dynamics' kernels), as child processes: (wall s, CPU s) of the two together."""
    cli = [sys.executable, "-m", "spin_att_nodes.cli"]
    commands = [["process", str(NUMBA_BAG), str(scratch / "proc"), "--one-process", "--drop-raw"]]
    if simulate:
        commands.insert(0, ["simulate", "--duration", "1", "--out", str(scratch / "sim")])
    t0, c0 = time.perf_counter(), _cpu_s(resource.RUSAGE_CHILDREN)
    for cmd in commands:
        scratch.mkdir(parents=True, exist_ok=True)
        run = subprocess.run(cli + cmd, capture_output=True, text=True, env={**env, "CI": "true"})
        if run.returncode != 0:
            raise RuntimeError(f"bench: spin-att {cmd[0]} failed (status {run.returncode}): {run.stderr.strip()[-500:]}")
        shutil.rmtree(scratch, ignore_errors=True)
    return time.perf_counter() - t0, _cpu_s(resource.RUSAGE_CHILDREN) - c0


def warm_numba_cache(scratch: Path) -> None:
    """Compile (or load) every kernel into numba's own cache before anything is timed, so that no
    timed step pays a first compile (:func:`time_numba` measures that cost on its own)."""
    print("bench: warming the numba cache ...", flush=True)
    _numba_runs(scratch, dict(os.environ))


def time_numba(scratch: Path) -> dict[str, Any]:
    """The JIT's first-run cost: :func:`_numba_runs` on the JIT (``SPIN_ATT_AOT=0``) with an empty
    numba cache (cold: every kernel compiles) and again with the cache that left (warm: import +
    load); the difference is the compile a fresh checkout without the ahead-of-time build pays
    once. And ``process`` of the same bag with the build (:mod:`spin_att_nodes.aot`, when current)
    and an empty numba cache: what a fresh checkout pays after ``make setup``."""
    with tempfile.TemporaryDirectory(prefix="spin_att_numba_") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, aot.AOT_ENV: "0"}
        (cold, cold_cpu), (warm, warm_cpu) = (_numba_runs(scratch, env) for _ in range(2))
    out = {"cold_s": cold, "warm_s": warm, "cold_cpu_s": cold_cpu, "warm_cpu_s": warm_cpu, "aot": aot.build_status()}
    if out["aot"] == "current":
        with tempfile.TemporaryDirectory(prefix="spin_att_numba_") as cache:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            out["aot_process_s"], out["aot_process_cpu_s"] = _numba_runs(scratch, env, simulate=False)
        with tempfile.TemporaryDirectory(prefix="spin_att_numba_") as cache:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache, aot.AOT_ENV: "0"}
            _numba_runs(scratch, env, simulate=False)  # fills this cache: the next run loads (JIT, warm)
            out["jit_process_warm_s"], out["jit_process_warm_cpu_s"] = _numba_runs(scratch, env, simulate=False)
    return out


def write_profile(bag: Path, out: Path, params: Path | None, path: Path) -> None:
    """cProfile of ``run_process`` over ``bag``, every stage in this process (a profile cannot
    see into a worker): the top entries by cumulative and by own time."""
    stages = stages_from_file(params)
    prof = cProfile.Profile()
    with FlightProgress("bench: profile") as bar:
        prof.runcall(run_process, bag, out, stages, progress=bar.update)
    text = io.StringIO()
    for key in ("cumulative", "tottime"):
        text.write(f"# spin-att process {bag}: top {PROFILE_TOP} by {key} (cProfile; times inflated by it)\n")
        pstats.Stats(prof, stream=text).strip_dirs().sort_stats(key).print_stats(PROFILE_TOP)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.getvalue())


def time_graph(bag: Path, out: Path, params: Path | None, flight_s: float) -> dict[str, Any]:
    """Run ``spin-att graph`` (separate processes) over ``bag`` into ``out`` and time it."""
    cmd = [sys.executable, "-m", "spin_att_nodes.cli", "graph", str(bag), str(out), "--drop-raw"]
    cmd += ["--params", str(params)] if params else []
    t0, c0 = time.perf_counter(), _cpu_s(resource.RUSAGE_CHILDREN)
    run = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "CI": "true"})
    wall_s, cpu_s = time.perf_counter() - t0, _cpu_s(resource.RUSAGE_CHILDREN) - c0
    if run.returncode != 0:
        raise RuntimeError(f"bench: spin-att graph failed (status {run.returncode}): {run.stderr.strip()[-500:]}")
    return _entry(flight_s, wall_s, cpu_s=cpu_s)


def time_graph_floor(bag: Path, params: Path | None, flight_s: float, scratch: Path) -> dict[str, Any]:
    """Run the graph's floor (:mod:`spin_att_nodes.nodes.graph_floor`) over ``bag`` in a fresh process."""
    out = scratch / "graph_floor.json"
    cmd = [sys.executable, "-m", "spin_att_nodes.nodes.graph_floor", str(bag), "--json", str(out)]
    cmd += ["--params", str(params)] if params else []
    run = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "CI": "true"})
    if run.returncode != 0:
        raise RuntimeError(f"bench: graph_floor failed (status {run.returncode}): {run.stderr.strip()[-500:]}")
    floor = json.loads(out.read_text())
    return _entry(flight_s, floor["total_s"], cpu_s=floor["cpu_s"], imports_s=floor["imports_s"],
                  after_fork_s=floor["after_fork_s"], deliveries=floor["deliveries"], node_cpu_s=floor["node_cpu_s"],
                  stage_cpu_s=floor["stage_cpu_s"], done_s=floor["done_s"], codec_cpu_s=floor["codec_cpu_s"])


BENCH_CAMPAIGN: dict[str, Any] = {
    "name": "bench", "seeds": 5,
    "set": {"window.duration_s": 6.0, "attitude.batch_length_s": 4.0, "attitude.batch_period_s": 2.0,
            "mag_hci.batch_length_s": 4.0, "mag_hci.batch_period_s": 2.0},
    "grid": {"bursts.duration_s": [0.0114, 0.0228]},
}
"""The campaign entry: 10 runs (2 burst lengths x 5 seeds) of 6 s flights of the default scenario,
every stage, 4 s batches every 2 s (so that a run's steps weigh as in a long flight)."""


def time_ratios(bag: Path, params: Path | None, flight_s: float, scratch: Path, rounds: int) -> dict[str, Any]:
    """``rounds`` interleaved rounds of ``process``, ``graph`` and ``graph_floor`` over ``bag``: each
    round's walls, its ratios to ``process`` (realtime factor over ``process``'s: ``process``'s wall
    over the other's) and the median of each ratio."""
    walls: dict[str, list[float]] = {"process": [], "graph": [], "graph_floor": []}
    for k in range(rounds):
        walls["process"].append(time_process(bag, scratch / f"ratio_process_{k}", params,
                                             f"bench: ratios, round {k + 1} of {rounds}: process")[1].wall_s)
        walls["graph"].append(time_graph(bag, scratch / f"ratio_graph_{k}", params, flight_s)["wall_s"])
        walls["graph_floor"].append(time_graph_floor(bag, params, flight_s, scratch)["wall_s"])
    ratios = {name: [p / w for p, w in zip(walls["process"], walls[name], strict=True)] for name in ("graph", "graph_floor")}
    return {"rounds": rounds, "wall_s": walls, "ratio_to_process": ratios,
            "median_ratio_to_process": {name: statistics.median(r) for name, r in ratios.items()}}


def _all_cpu_s() -> float:
    """CPU seconds of this process and of its finished children (a LocalCluster's workers)."""
    return _cpu_s(resource.RUSAGE_SELF) + _cpu_s(resource.RUSAGE_CHILDREN)


def time_campaign(scratch: Path, workers: int, flight_s: float = 6.0) -> dict[str, Any]:
    """The same 10 runs one after another in this process, then as a campaign on a LocalCluster
    (``flight_s``: each run's flight length; the cluster's start-up weighs less on longer ones)."""
    from spin_att_nodes.campaign.runner import run_campaign
    from spin_att_nodes.campaign.spec import check_runs, spec_from_dict
    from spin_att_nodes.campaign.task import run_task
    from spin_att_nodes.cli._progress import progress
    from spin_att_nodes.sim.scenario import DEFAULT_SCENARIO

    spec = spec_from_dict({**BENCH_CAMPAIGN, "scenario": DEFAULT_SCENARIO.stem,
                           "set": {**BENCH_CAMPAIGN["set"], "window.duration_s": flight_s}})
    runs = check_runs(spec)
    flight_s = sum(spec.scenario_for(r).window.duration_s for r in runs)
    t0, cpu0 = time.perf_counter(), _all_cpu_s()
    for run in progress(runs, len(runs), "bench: campaign runs one after another", unit="run"):
        if run_task(spec, run.run_id)["row"]["status"] != "ok":
            raise RuntimeError(f"bench: campaign run {run.run_id} failed")
    sequential_s, sequential_cpu_s = time.perf_counter() - t0, _all_cpu_s() - cpu0
    t0, cpu0 = time.perf_counter(), _all_cpu_s()
    result = run_campaign(spec, scratch / "campaign", workers=workers, dashboard_address=None,
                          progress=lambda items, total, desc: progress(items, total, f"bench: {desc}", unit="run"))
    wall_s, cpu_s = time.perf_counter() - t0, _all_cpu_s() - cpu0
    if result.failed:
        raise RuntimeError(f"bench: {result.failed} campaign runs failed")
    return _entry(flight_s, wall_s, runs=len(runs), workers=result.workers, sequential_wall_s=sequential_s,
                  ratio_to_sequential=wall_s / sequential_s, sequential_cpu_s=sequential_cpu_s, cpu_s=cpu_s,
                  load_average=os.getloadavg()[0])


STEPS = ("simulate", "process", "graph", "graph_floor", "ratios", "process_300s", "profile", "cli_help", "numba", "campaign")
"""The entries of a full ``make bench``, in the order they run (``--steps`` picks some)."""


def _flight_s(bag: Path) -> float:
    with BagReader(bag) as reader:
        return (reader.end_ns - reader.start_ns) * 1e-9


def run_bench(bag: Path, out_json: Path, params: Path | None, steps: Sequence[str] = STEPS,
              profile: Path | None = None, skip_simulate: bool = False, ratio_rounds: int = 3) -> dict[str, Any]:
    """Run the benchmark's ``steps``; returns (and writes) the results (``profile``: where the
    profile step writes its table, bench/profile.txt; ``ratio_rounds``: the ``ratios`` step's rounds)."""
    results: dict[str, Any] = {"bag": str(bag), "params": str(params) if params else None,
                               "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                           "platform": platform.platform(), "load_average": os.getloadavg()[0]},
                               "aot": aot.build_status()}
    with tempfile.TemporaryDirectory(prefix="spin_att_bench_") as tmp:
        scratch = Path(tmp)
        if set(steps) - {"cli_help", "numba"}:
            warm_numba_cache(scratch / "warm")
        if ("simulate" in steps and not skip_simulate) or not (bag / "metadata.yaml").is_file():
            (bag, results["simulate"]), gauge_s = _gauged(lambda: time_simulate(bag, scratch))
            results["simulate"]["host_gauge_s"] = gauge_s
        if "process" in steps:
            (stages, result, process_cpu_s), gauge_s = _gauged(
                lambda: time_process(bag, scratch / "processed", params, "bench: process"))
            for st in stages:
                extra: dict[str, Any] = {}
                if st.batches:
                    extra = {"batches": len(st.batches), "mean_s_per_batch": st.wall_s / len(st.batches),
                             "mean_restarts": sum(int(b.restarts) for b in st.batches) / len(st.batches),
                             "converged": sum(bool(b.converged) for b in st.batches)}
                results[LABELS.get(st.name, st.name)] = _entry(result.flight_s, st.wall_s, cpu_s=st.cpu_s,
                                                               host_gauge_s=gauge_s, **extra)
            results["process"] = _entry(result.flight_s, result.wall_s, cpu_s=process_cpu_s, stages=result.stages,
                                        host_gauge_s=gauge_s,
                                        startup_s=result.startup_s, main_cpu_s=result.cpu_s,
                                        worker_cpu_s=result.worker_cpu_s, worker=result.worker,
                                        main_wait_s=result.main_wait_s, worker_wait_s=result.worker_wait_s)
        if "graph" in steps:
            print("bench: graph (one process per node) ...", flush=True)
            results["graph"], gauge_s = _gauged(lambda: time_graph(bag, scratch / "graph", params, _flight_s(bag)))
            results["graph"]["host_gauge_s"] = gauge_s
            if "process" in results:
                results["graph"]["ratio_to_process"] = (results["graph"]["realtime_factor"]
                                                        / results["process"]["realtime_factor"])
        if "graph_floor" in steps:
            print("bench: graph_floor (the graph's design with stand-in stages) ...", flush=True)
            results["graph_floor"], gauge_s = _gauged(
                lambda: time_graph_floor(bag, params, _flight_s(bag), scratch))
            results["graph_floor"]["host_gauge_s"] = gauge_s
            if "process" in results:
                results["graph_floor"]["ratio_to_process"] = (results["graph_floor"]["realtime_factor"]
                                                              / results["process"]["realtime_factor"])
        if "ratios" in steps:
            results["ratios"] = time_ratios(bag, params, _flight_s(bag), scratch, ratio_rounds)
        if "process_300s" in steps:
            if not (LONG_BAG / "metadata.yaml").is_file():
                _, results["simulate_300s"] = time_simulate(LONG_BAG, scratch, long_scenario())
            (long_stages, long_result, long_cpu_s), gauge_s = _gauged(
                lambda: time_process(LONG_BAG, scratch / "long", params, "bench: process 300 s"))
            results["simulate_300s"] = results.pop("simulate_300s", None) or {"cached": str(LONG_BAG)}
            results["process_300s"] = _entry(long_result.flight_s, long_result.wall_s, cpu_s=long_cpu_s,
                                             host_gauge_s=gauge_s)
            for st in long_stages:
                if st.name == "attitude_smoother":
                    results["attitude_smoother_300s"] = _entry(long_result.flight_s, st.wall_s, cpu_s=st.cpu_s)
            if "process" in results:
                results["process_300s"]["ratio_to_60s"] = (results["process_300s"]["realtime_factor"]
                                                           / results["process"]["realtime_factor"])
        if "profile" in steps and profile is not None:
            write_profile(bag, scratch / "profiled", params, profile)
        if "cli_help" in steps:
            results["cli_help"] = time_cli_help()
        if "numba" in steps:
            results["numba"] = time_numba(scratch / "numba")
        if "campaign" in steps:
            results["campaign"] = time_campaign(scratch, len(os.sched_getaffinity(0)))
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(results, indent=2) + "\n")
    return results


def format_results(results: dict[str, Any]) -> str:
    """The table printed by ``make bench``."""
    lines = [f"{'step':<13} {'flight s':>9} {'wall s':>9} {'realtime x':>11} {'cpu s':>8}  notes"]
    for name, r in results.items():
        if not isinstance(r, dict) or "realtime_factor" not in r:
            continue
        note = ""
        if "ratio_to_sequential" in r:
            note = (f"{r['runs']} runs on {r['workers']} Dask workers: {r['ratio_to_sequential']:.2f}x the "
                    f"{r['sequential_wall_s']:.1f} s of the same runs one after another in one process "
                    f"(CPU {r['cpu_s']:.0f} s against {r['sequential_cpu_s']:.0f} s; load average "
                    f"{r['load_average']:.1f} on {os.cpu_count()} CPUs)")
        if "mean_s_per_batch" in r:
            note = (f"{r['batches']} batches, {r['mean_s_per_batch']:.2f} s/batch, "
                    f"{r['mean_restarts']:.1f} restarts/batch, {r['converged']} converged")
        if "startup_s" in r:
            note = f"start-up {r['startup_s']:.2f} s before the first message"
            if r.get("worker"):
                note += (f"; CPU s: main process {r['main_cpu_s']:.2f}, worker ({','.join(r['worker'])}) "
                         f"{r['worker_cpu_s']:.2f}; waited s: main for the worker {r['main_wait_s']:.2f}, "
                         f"worker for main {r['worker_wait_s']:.2f}")
        if "ratio_to_process" in r:
            note = f"{r['ratio_to_process']:.2f}x the realtime factor of process"
        if "after_fork_s" in r:
            note = (f"the graph's floor: imports {r['imports_s']:.2f} s + {r['after_fork_s']:.2f} s after the forks"
                    + (f" (codecs {r['codec_cpu_s']:.2f} of its CPU s)" if "codec_cpu_s" in r else "")
                    + (f", {r['ratio_to_process']:.2f}x the realtime factor of process" if "ratio_to_process" in r else ""))
        if "ratio_to_60s" in r:
            note = f"{r['ratio_to_60s']:.2f}x the realtime factor of the 60 s process run"
        if "host_gauge_s" in r:
            gauge = "host gauge {:.2f} s before, {:.2f} s after".format(*r["host_gauge_s"])
            note = f"{note}; {gauge}" if note else gauge
        cpu = f"{r['cpu_s']:>8.2f}" if "cpu_s" in r else f"{'':>8}"
        lines.append(f"{name:<13} {r['flight_s']:>9.1f} {r['wall_s']:>9.2f} {r['realtime_factor']:>11.2f} {cpu}  {note}")
    if "ratios" in results:
        rt = results["ratios"]
        for name, ratios in rt["ratio_to_process"].items():
            lines.append(f"{name} / process, {rt['rounds']} interleaved rounds: "
                         f"{', '.join(f'{r:.2f}' for r in ratios)} (median {rt['median_ratio_to_process'][name]:.2f}x)")
        lines.append("  walls s: " + "; ".join(f"{name} {', '.join(f'{w:.2f}' for w in walls)}"
                                             for name, walls in rt["wall_s"].items()))
    if "cli_help" in results:
        lines.append(f"spin-att --help: {results['cli_help']['wall_s']:.2f} s (best of 3)")
    if "numba" in results:
        nb = results["numba"]
        lines.append(f"numba JIT: simulate 1 s + process {NUMBA_BAG} in fresh processes {nb['cold_s']:.2f} s "
                     f"({nb['cold_cpu_s']:.2f} CPU s) with an empty cache (every kernel compiles), {nb['warm_s']:.2f} s "
                     f"({nb['warm_cpu_s']:.2f} CPU s) with the cache it left (import + load)")
        if "aot_process_s" in nb:
            lines.append(f"kernels built ahead of time ({nb['aot']}): process {NUMBA_BAG} in a fresh process "
                         f"{nb['aot_process_s']:.2f} s ({nb['aot_process_cpu_s']:.2f} CPU s; no numba), against "
                         f"{nb['jit_process_warm_s']:.2f} s ({nb['jit_process_warm_cpu_s']:.2f} CPU s) on the JIT "
                         "with its cache")
        else:
            lines.append(f"kernels built ahead of time: {nb['aot']}")
    machine = results.get("machine", {})
    lines.append(f"compiled kernels: built ahead of time ({results['aot']})" if results.get("aot") == "current"
                 else f"compiled kernels: numba's JIT (ahead-of-time build {results.get('aot', '?')})")
    lines.append(f"load average at the start: {machine.get('load_average', float('nan')):.1f} "
                 f"on {os.cpu_count()} CPUs (a loaded machine depresses every realtime factor)")
    if any(isinstance(r, dict) and "host_gauge_s" in r for r in results.values()):
        lines.append(f"host gauge: a pure-Python loop of {GAUGE_ADDITIONS:.0e} additions before and after each step "
                     "(lower = faster host; a shared host's speed moves every figure)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m spin_att_nodes.bench`` (``make bench``)."""
    parser = argparse.ArgumentParser(prog="spin_att_nodes.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--bag", type=Path, default=DEFAULT_BAG, help="input bag (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("bench/results.json"), help="results file")
    parser.add_argument("--params", type=Path, default=None, help="parameter file (default: config/params.yaml)")
    parser.add_argument("--skip-simulate", action="store_true", help="do not time the simulator (bag cached)")
    parser.add_argument("--no-long", action="store_true", help="leave out the 300 s flight")
    parser.add_argument("--no-profile", action="store_true", help="leave out the profile (bench/profile.txt)")
    parser.add_argument("--profile-out", type=Path, default=Path("bench/profile.txt"), help="profile file")
    parser.add_argument("--steps", default=",".join(STEPS),
                        help="comma-separated entries to run (default: all, %(default)s)")
    parser.add_argument("--ratio-rounds", type=int, default=3,
                        help="interleaved rounds of the ratios step (default: %(default)s)")
    parser.add_argument("--campaign-only", action="store_true", help="only the campaign entry (10 runs)")
    parser.add_argument("--campaign-workers", type=int, default=len(os.sched_getaffinity(0)),
                        help="LocalCluster workers of the campaign entry (default: one per core)")
    parser.add_argument("--campaign-flight-s", type=float, default=6.0,
                        help="flight length of each campaign-entry run, s (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.campaign_only:
        with tempfile.TemporaryDirectory(prefix="spin_att_bench_") as tmp:
            results = {"campaign": time_campaign(Path(tmp), args.campaign_workers, args.campaign_flight_s)}
        print(format_results(results))
        return 0
    if args.ratio_rounds < 1:
        parser.error(f"--ratio-rounds: {args.ratio_rounds}; it takes 1 or more")
    steps = [s for s in args.steps.split(",") if s]
    unknown = sorted(set(steps) - set(STEPS))
    if unknown:
        parser.error(f"--steps: unknown step(s) {', '.join(unknown)}; the steps are {', '.join(STEPS)}")
    steps = [s for s in steps if not (args.no_long and s == "process_300s") and not (args.no_profile and s == "profile")]
    results = run_bench(args.bag, args.out, args.params or default_params_file(), steps,
                        profile=args.profile_out, skip_simulate=args.skip_simulate, ratio_rounds=args.ratio_rounds)
    print(format_results(results))
    print(f"machine: {results['machine']['cpus']} CPUs; results: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
