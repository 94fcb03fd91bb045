"""make bench's bookkeeping (its figures are measured by ``make bench`` itself, never here)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from spin_att_nodes import bench


def test_host_gauge_times_its_loop() -> None:
    assert bench.host_gauge_s(1000) > 0.0


def test_the_table_notes_each_timed_entry_s_host_gauge() -> None:
    results = {
        "machine": {"cpus": 2, "load_average": 1.5},
        "process": bench._entry(60.0, 5.0, cpu_s=8.0, host_gauge_s=[0.33, 0.41], startup_s=0.7),
        "graph": {**bench._entry(60.0, 6.0, cpu_s=11.0, host_gauge_s=[0.36, 0.35]), "ratio_to_process": 0.83},
    }
    text = bench.format_results(results)
    process_line = next(line for line in text.splitlines() if line.startswith("process"))
    graph_line = next(line for line in text.splitlines() if line.startswith("graph"))
    assert "start-up 0.70 s before the first message; host gauge 0.33 s before, 0.41 s after" in process_line
    assert "0.83x the realtime factor of process; host gauge 0.36 s before, 0.35 s after" in graph_line
    assert "host gauge: a pure-Python loop" in text


def test_gauged_brackets_the_step_with_the_gauge(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    readings = iter([0.4, 0.6])

    def gauge_s() -> float:
        calls.append("gauge")
        return next(readings)

    def step() -> str:
        calls.append("step")
        return "done"

    monkeypatch.setattr(bench, "host_gauge_s", gauge_s)
    out, gauge = bench._gauged(step)
    assert out == "done" and gauge == [0.4, 0.6] and calls == ["gauge", "step", "gauge"]


def test_run_bench_writes_its_results(tmp_path: Path) -> None:
    out = tmp_path / "results.json"
    bag = Path(__file__).resolve().parents[1] / "bags" / "mica_small"  # exists: nothing is simulated
    results = bench.run_bench(bag, out, None, steps=["cli_help"])
    assert json.loads(out.read_text())["cli_help"]["wall_s"] == results["cli_help"]["wall_s"] > 0.0
