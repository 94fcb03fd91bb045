"""make bench's bookkeeping (its figures are measured by ``make bench`` itself, never here)."""
from __future__ import annotations

import json
from collections.abc import Callable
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


def test_ratios_interleave_the_runs_and_take_each_ratio_s_median(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    order: list[str] = []
    walls = {"process": iter([4.0, 5.0, 6.0]), "graph": iter([5.0, 5.0, 8.0]), "graph_floor": iter([4.4, 5.0, 6.0])}

    class Result:
        def __init__(self, wall_s: float) -> None:
            self.wall_s = wall_s

    def fake_process(bag: Path, out: Path, params: Path | None, label: str) -> tuple[list[object], Result, float]:
        order.append("process")
        return [], Result(next(walls["process"])), 0.0

    def fake(name: str) -> Callable[..., dict[str, float]]:
        def run(*args: object) -> dict[str, float]:
            order.append(name)
            return {"wall_s": next(walls[name])}
        return run

    monkeypatch.setattr(bench, "time_process", fake_process)
    monkeypatch.setattr(bench, "time_graph", fake("graph"))
    monkeypatch.setattr(bench, "time_graph_floor", fake("graph_floor"))
    rt = bench.time_ratios(tmp_path / "bag", None, 60.0, tmp_path, 3)
    assert order == ["process", "graph", "graph_floor"] * 3
    assert rt["ratio_to_process"]["graph"] == pytest.approx([0.8, 1.0, 0.75])
    assert rt["median_ratio_to_process"] == pytest.approx({"graph": 0.8, "graph_floor": 1.0})
    text = bench.format_results({"machine": {"cpus": 2, "load_average": 0.5}, "ratios": rt})
    assert "graph / process, 3 interleaved rounds: 0.80, 1.00, 0.75 (median 0.80x)" in text
    assert "walls s: process 4.00, 5.00, 6.00; graph 5.00, 5.00, 8.00; graph_floor 4.40, 5.00, 6.00" in text


def test_ratio_rounds_below_one_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        bench.main(["--ratio-rounds", "0", "--steps", "cli_help"])
    assert exc.value.code == 2
    assert "--ratio-rounds: 0; it takes 1 or more" in capsys.readouterr().err
