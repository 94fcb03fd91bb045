"""Error budget: the default flight with each error source switched off in turn (``spin-att error-budget``).

Worlds: ``all on`` (the scenario as it is), ``all off`` (every ``errors`` block off and the truth
at the nominal values: every knowledge sigma 0) and, for each source, the scenario with that one
off: the seven ``errors`` blocks and ``knowledge`` (the drawn truth: inertia, principal axes,
spin rate, antenna positions, noise levels). Each world is simulated for every seed and
processed by the full graph (tracker, diff_phase, attitude, mag_hci, attitude_joint) with the
*same* parameter file, the shipped one (the team's knowledge of the realistic flight), as a
flight team would; then scored against the truth (:mod:`spin_att_nodes.scoring.mag_hci`).

Per world and solution (GPS batch, mag/HCI, joint), over all its batches of all seeds: the
attitude RMS at the batch epochs (deg), the rate RMS (deg/s), the mean NEES, and the batches
converged / total and confidently wrong (> 3 sigma). A run's result is kept in
``OUT/runs/<world>_<seed>.json``, so an interrupted budget resumes; its bags are deleted once
scored. The runs are independent: with ``workers`` (or ``scheduler``) they run as tasks on Dask,
the campaign's cluster (:mod:`spin_att_nodes.campaign.runner`: a LocalCluster on 127.0.0.1, or
an existing scheduler), each in its own work directory.
"""
from __future__ import annotations

import dataclasses
import json
import math
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from spin_att_nodes.pipeline.process import run_process
from spin_att_nodes.pipeline.registry import default_params_file, stages_from_file
from spin_att_nodes.scoring.mag_hci import score_solutions
from spin_att_nodes.sim.scenario import Scenario
from spin_att_nodes.sim.simulate import simulate

STAGES = ("tracker", "diff_phase", "attitude", "mag_hci", "attitude_joint")
SOLUTIONS = ("gps", "mag_hci", "joint")
DEFAULT_SEEDS = (11, 12, 13)


def worlds(sc: Scenario) -> dict[str, Scenario]:
    """``{world name: scenario}``: all on, each source off in turn, all off (module docstring)."""
    ideal_knowledge = dataclasses.replace(
        sc.knowledge, **{f.name: 0.0 for f in dataclasses.fields(sc.knowledge) if f.name != "fixed"}, fixed={})
    out = {"all on": sc}
    for name in sc.errors.names():
        out[f"no {name}"] = dataclasses.replace(sc, errors=sc.errors.without(name))
    out["no knowledge"] = dataclasses.replace(sc, knowledge=ideal_knowledge)
    out["all off"] = dataclasses.replace(sc, errors=sc.errors.without(*sc.errors.names()), knowledge=ideal_knowledge)
    return out


def run_one(sc: Scenario, work: Path, params: Path | None) -> dict[str, Any]:
    """Simulate, process and score one world and seed; the bags are removed afterwards."""
    bag, out = work / "bag", work / "processed"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    try:
        simulate(sc, bag)
        result = run_process(bag, out, stages_from_file(params, STAGES), drop_raw=True)
        scores = score_solutions(out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"dropped": result.dropped, "solutions": {
        name: {"attitude_rms_deg": s["attitude_error_deg"]["rms_total"], "rate_rms_deg_s": s["rate_error_deg_s"]["rms"],
               "nees_mean": s["nees"]["mean"], "converged": s["batches"]["converged"], "total": s["batches"]["total"],
               "confidently_wrong": s["batches"]["confidently_wrong"]}
        for name, s in scores.items()}}


def combine(runs: Iterable[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per solution, over the runs' batches: RMS of the RMS figures (weighted by converged
    batches), mean NEES (weighted), and the batch counts."""
    acc: dict[str, dict[str, float]] = {}
    for run in runs:
        for name, s in run["solutions"].items():
            a = acc.setdefault(name, {"att2": 0.0, "rate2": 0.0, "nees": 0.0, "n": 0, "total": 0, "wrong": 0})
            n = s["converged"]
            if n:
                a["att2"] += n * s["attitude_rms_deg"] ** 2
                a["rate2"] += n * s["rate_rms_deg_s"] ** 2
                a["nees"] += n * s["nees_mean"]
            a["n"] += n
            a["total"] += s["total"]
            a["wrong"] += s["confidently_wrong"]
    return {
        name: {"attitude_rms_deg": math.sqrt(a["att2"] / a["n"]) if a["n"] else math.nan,
               "rate_rms_deg_s": math.sqrt(a["rate2"] / a["n"]) if a["n"] else math.nan,
               "nees_mean": a["nees"] / a["n"] if a["n"] else math.nan,
               "converged": int(a["n"]), "total": int(a["total"]), "confidently_wrong": int(a["wrong"])}
        for name, a in acc.items()
    }


def _run_path(out: Path, world: str, seed: int) -> Path:
    return out / "runs" / f"{world.replace(' ', '_')}_{seed}.json"


def run_budget(sc: Scenario, seeds: Iterable[int], out: Path, params: Path | None = None,
               only: Iterable[str] | None = None,
               progress: Callable[[Iterable[Any], int, str], Iterable[Any]] = lambda it, n, d: it,
               workers: int | None = None, scheduler: str | None = None) -> dict[str, Any]:
    """The budget over ``seeds`` into ``out`` (``budget.json``, ``budget.md``); returns the table data.
    With ``workers`` or ``scheduler`` the runs not yet done are Dask tasks (module docstring)."""
    params = params if params is not None else default_params_file()
    table = {k: v for k, v in worlds(sc).items() if only is None or k in set(only)}
    seeds = list(seeds)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    todo = [(w, s) for w in table for s in seeds if not _run_path(out, w, s).is_file()]
    if workers is None and scheduler is None:
        for world, seed in progress(todo, len(todo), "error budget"):
            _run_path(out, world, seed).write_text(json.dumps(run_one(table[world].replace_seed(seed), out / "work", params)))
    elif todo:
        from distributed import as_completed

        from spin_att_nodes.campaign.runner import _check_workers, _client

        with _client(scheduler, workers, None, 20.0) as client:
            _check_workers(client)
            futures = {client.submit(run_one, table[w].replace_seed(s), (out / "work" / f"{w.replace(' ', '_')}_{s}").resolve(),
                                     params, key=f"spin-att-budget-{w.replace(' ', '_')}-{s}", pure=False): (w, s)
                       for w, s in todo}
            for fut in progress(as_completed(futures), len(futures), "error budget"):
                world, seed = futures[fut]
                _run_path(out, world, seed).write_text(json.dumps(fut.result()))
                fut.release()
    rows = {w: combine(json.loads(_run_path(out, w, s).read_text()) for s in seeds) for w in table}
    data = {"scenario": sc.name, "duration_s": sc.window.duration_s, "start_after_launch_s": sc.window.start_after_launch_s,
            "seeds": seeds, "params": str(params), "worlds": rows}
    (out / "budget.json").write_text(json.dumps(data, indent=1))
    (out / "budget.md").write_text(markdown(data) + "\n")
    return data


def markdown(data: dict[str, Any]) -> str:
    """The budget as a Markdown table: one row per world, per solution attitude / rate / NEES."""
    def f(v: float, spec: str) -> str:
        return "n/a" if v is None or math.isnan(v) else format(v, spec)

    head = "| world | " + " | ".join(f"{s}: att deg / rate deg/s / NEES / conv (>3σ)" for s in SOLUTIONS) + " |"
    lines = [head, "|---|" + "---|" * len(SOLUTIONS)]
    for world, sol in data["worlds"].items():
        cells = []
        for s in SOLUTIONS:
            r = sol.get(s)
            cells.append("-" if r is None else f"{f(r['attitude_rms_deg'], '.3f')} / {f(r['rate_rms_deg_s'], '.3f')} / "
                         f"{f(r['nees_mean'], '.2f')} / {r['converged']}/{r['total']} ({r['confidently_wrong']})")
        lines.append(f"| {world} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
