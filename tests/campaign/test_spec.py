"""Campaign specs, run ids, the table's rows and the report's statistics (no cluster, no flight)."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.campaign import report
from spin_att_nodes.campaign.runner import flatten, read_rows, write_table
from spin_att_nodes.campaign.spec import CampaignSpecError, check_runs, load_spec, run_id, spec_from_dict

REPO = Path(__file__).resolve().parents[2]
BASE: dict[str, Any] = {"name": "t", "scenario": "mica_ideal", "seeds": 2,
                        "grid": {"bursts.duration_s": [0.0114, 0.0228]}}


def spec(**changes: Any) -> Any:
    return spec_from_dict({**BASE, **changes})


def test_grid_runs_are_every_combination_times_the_seeds() -> None:
    s = spec(grid={"bursts.duration_s": [0.0114, 0.0228, 0.0456], "attitude.batch_length_s": [6.0, 8.0]}, seeds=[3, 4])
    runs = s.runs()
    assert len(runs) == 3 * 2 * 2 and len({r.run_id for r in runs}) == 12
    assert runs[0].variant == (("bursts.duration_s", 0.0114), ("attitude.batch_length_s", 6.0)) and runs[0].seed == 3
    assert runs[1].variant == runs[0].variant and runs[1].seed == 4
    assert runs[2].variant == (("bursts.duration_s", 0.0114), ("attitude.batch_length_s", 8.0))
    r = runs[-1]
    assert s.scenario_for(r).bursts.duration_s == 0.0456 and s.scenario_for(r).seed == 4
    assert s.params_for(r)["attitude"]["batch_length_s"] == 8.0
    # the rest of the parameter file unchanged, but for what the scenario's knowledge decides
    decided = {"clock_phase_psd_cycles2_s", "clock_freq_psd_hz2_s"}
    assert {k: v for k, v in s.params_for(r)["tracker"].items() if k not in decided} == \
        {k: v for k, v in s.params["tracker"].items() if k not in decided}


def test_without_a_params_file_each_run_gets_its_scenario_knowledge() -> None:
    s = spec(grid={"antennas.positions_body_m": [[[0.3, 0, 0.4], [-0.3, 0, 0.4]]]})
    run = s.runs()[0]
    # the estimator's baseline follows the run's (nominal) antennas, 0.6 m apart on body x
    assert s.params_for(run)["diff_phase"]["baseline_body_m"] == pytest.approx([0.6, 0.0, 0.0])
    assert s.params["diff_phase"]["baseline_body_m"] != pytest.approx([0.6, 0.0, 0.0])
    named = spec(params=str(REPO / "src/spin_att_nodes/config/params.yaml"),
                 grid={"antennas.positions_body_m": [[[0.3, 0, 0.4], [-0.3, 0, 0.4]]]})
    assert named.params_for(named.runs()[0])["diff_phase"]["baseline_body_m"] == \
        named.params["diff_phase"]["baseline_body_m"]  # a named file is taken as it is


def test_run_id_is_a_hash_of_fields_seed_and_version() -> None:
    fields = (("bursts.duration_s", 0.0114),)
    rid = run_id(fields, 1, "0.1.0")
    assert rid == spec().runs()[0].run_id  # same spec, same ids
    assert len(rid) == 12 and int(rid, 16) >= 0
    assert len({rid, run_id(fields, 2, "0.1.0"), run_id(fields, 1, "0.2.0"),
                run_id((("bursts.duration_s", 0.0228),), 1, "0.1.0")}) == 4


def test_a_linked_axis_moves_its_fields_together() -> None:
    s = spec(grid={"baseline_m": {"values": [0.15, 0.6], "set": {
        "antennas.positions_body_m": [[[0.075, 0, 0.4], [-0.075, 0, 0.4]], [[0.3, 0, 0.4], [-0.3, 0, 0.4]]],
        "diff_phase.baseline_body_m": [[0.15, 0, 0], [0.6, 0, 0]]}}})
    last = s.runs()[-1]
    assert last.variant == (("baseline_m", 0.6),) and last.variant_label == "baseline_m=0.6"
    assert s.scenario_for(last).antennas.positions_body_m == ((0.3, 0.0, 0.4), (-0.3, 0.0, 0.4))
    assert s.params_for(last)["diff_phase"]["baseline_body_m"] == [0.6, 0, 0]


def test_random_sampling_is_fixed_by_its_seed() -> None:
    body = {"samples": 6, "seed": 7, "axes": {"front_end.cn0_boresight_dbhz": {"uniform": [40.0, 50.0]},
                                               "rigid_body.spin_rate_hz": {"normal": [0.3, 0.02], "step": 0.001},
                                               "attitude.batch_length_s": {"choice": [6.0, 8.0]}}}
    data = {k: v for k, v in BASE.items() if k != "grid"}
    a = spec_from_dict({**data, "random": body})
    b = spec_from_dict({**data, "random": body})
    assert [r.run_id for r in a.runs()] == [r.run_id for r in b.runs()] and len(a.runs()) == 12
    rng = np.random.default_rng(7)  # the documented draw order: axis by axis, all samples of each
    cn0 = rng.uniform(40.0, 50.0, 6)
    spin = rng.normal(0.3, 0.02, 6)
    fields = [dict(r.fields) for r in a.runs()[::2]]
    assert [f["front_end.cn0_boresight_dbhz"] for f in fields] == pytest.approx(cn0, abs=0)
    drawn = np.array([f["rigid_body.spin_rate_hz"] for f in fields])
    assert np.all(np.abs(drawn - spin) <= 0.0005 + 1e-12)  # rounded to the step ...
    assert np.allclose(drawn * 1000, np.round(drawn * 1000), atol=1e-9, rtol=0)  # ... a multiple of 0.001
    assert {f["attitude.batch_length_s"] for f in fields} <= {6.0, 8.0}
    other = spec_from_dict({**data, "random": {**body, "seed": 8}})
    assert [r.run_id for r in other.runs()] != [r.run_id for r in a.runs()]


@pytest.mark.parametrize(("changes", "message"), [
    ({"grid": {"bursts.length_s": [0.01]}}, "unknown field 'bursts.length_s'"),
    ({"grid": {"nosuch.x": [1.0]}}, "'nosuch' is neither a scenario section"),
    ({"grid": {"attitude.batch_lenght_s": [6.0]}}, "unknown parameter(s) batch_lenght_s"),
    ({"grid": {"bursts.duration_s": [0.9]}}, "bursts.duration_s: must not exceed bursts.period_s"),
    ({"grid": {"baseline_m": {"values": [1, 2], "set": {"diff_phase.baseline_body_m": [[1, 0, 0]]}}}},
     "one value per entry of 'values' (2)"),
    ({"scenario": "mica_nosuch"}, "'mica_nosuch': no such scenario (shipped: "),
    ({"seeds": 0}, "seeds: expected a positive count"),
    ({"steps": ["process"]}, "steps: must be a prefix of"),
    ({"stages": ["tracker", "nosuch"]}, "unknown stage(s) nosuch"),
    ({"random": {"samples": 2, "seed": 1, "axes": {}}}, "give either 'grid' or 'random'"),
    ({"set": {"bursts.duration_s": 0.01}}, "bursts.duration_s set more than once"),
    ({"colour": "red"}, "unknown key(s) colour"),
])
def test_a_bad_spec_is_one_line_naming_the_field(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(CampaignSpecError) as err:
        check_runs(spec(**changes))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_shipped_campaigns_parse_and_check() -> None:
    duty = load_spec(REPO / "campaigns" / "duty_cycle.yaml")
    runs = check_runs(duty)
    assert len(runs) == 15 and duty.seeds == (1, 2, 3, 4, 5)
    assert [duty.scenario_for(r).bursts.duration_s for r in runs[::5]] == [0.0114, 0.0228, 0.0456]
    assert {duty.scenario_for(r).window.duration_s for r in runs} == {30.0}
    base = load_spec(REPO / "campaigns" / "baseline.yaml")
    runs = check_runs(base)
    assert len(runs) == 15
    for r in runs:  # the estimator is told the baseline the scenario flies
        pos = np.array(base.scenario_for(r).antennas.positions_body_m)
        assert np.allclose(pos[0] - pos[1], base.params_for(r)["diff_phase"]["baseline_body_m"])
        assert np.linalg.norm(pos[0] - pos[1]) == pytest.approx(dict(r.variant)["baseline_m"])


def test_flatten_and_table_round_trip(tmp_path: Path) -> None:
    flat = flatten({"a": {"b": 1, "c": [1.0, None]}, "d": None}, "summary.")
    assert flat == {"summary.a.b": 1, "summary.a.c": "[1.0, null]", "summary.d": None}
    rows: list[dict[str, Any]] = [{"run_id": "b", "status": "ok", "error": None, "x": 1.5, "n": 2},
            {"run_id": "a", "status": "failed", "error": "simulate: boom", "x": None}]
    write_table(tmp_path, rows, {"a": 0, "b": 1})
    back = read_rows(tmp_path)
    assert [r["run_id"] for r in back] == ["a", "b"]  # in the spec's order
    assert back[0] == {"run_id": "a", "status": "failed", "error": "simulate: boom", "x": None, "n": None}
    assert back[1]["x"] == 1.5 and back[1]["n"] == 2 and back[1]["error"] is None


def test_nees_interval_is_the_chi_square_quantiles() -> None:
    # chi2(6) 2.5 % and 97.5 % points (statistical tables): 1.2373, 14.4494; chi2(60): 40.4817, 83.2977
    assert report.nees_interval(1) == pytest.approx((1.2373 / 6, 14.4494 / 6), abs=1e-4)
    assert report.nees_interval(10) == pytest.approx((40.4817 / 60, 83.2977 / 60), abs=1e-4)
    assert all(math.isnan(v) for v in report.nees_interval(0))


def test_wilson_interval() -> None:
    lo, hi = report.wilson_interval(8, 10)  # the textbook example: 0.490 .. 0.943
    assert (lo, hi) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    lo, hi = report.wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=1e-4)


def _row(variant: str, label: float, seed: int, att: float, nees: list[float], conv: int = 2, total: int = 2,
         status: str = "ok") -> dict[str, Any]:
    ok = status == "ok"
    return {"run_id": f"{variant}{seed}", "variant": f"x={label}", "seed": seed, "axis.x": label, "status": status,
            "campaign": "c", "time.total_s": 10.0,
            "summary.attitude_error_deg.rms_total": att if ok else None,
            "summary.rate_error_deg_s.rms": att / 10 if ok else None,
            "summary.predicted.attitude_rms_deg": att if ok else None,
            "summary.batches.total": total if ok else None, "summary.batches.converged": conv if ok else None,
            "summary.ambiguity.arcs_checked": 100 if ok else None, "summary.ambiguity.success_rate": 0.99 if ok else None,
            "summary.per_batch.nees": json.dumps(nees) if ok else None,
            "summary.per_batch.attitude_error_deg": json.dumps([att, att]) if ok else None}


def test_report_statistics_and_figures(tmp_path: Path) -> None:
    rows = [_row("a", 1.0, s, att, [0.5, 1.5]) for s, att in zip(range(1, 11), np.linspace(0.1, 1.0, 10), strict=True)]
    rows += [_row("b", 2.0, 1, 0.3, [2.0, 4.0], conv=1), _row("b", 2.0, 2, 0.0, [], status="failed")]
    write_table(tmp_path, rows, {r["run_id"]: i for i, r in enumerate(rows)})
    result = report.write_campaign_report(tmp_path)
    a, b = result["variants"]["x=1.0"], result["variants"]["x=2.0"]
    att = np.linspace(0.1, 1.0, 10)
    assert a["attitude_error_deg"]["median"] == pytest.approx(np.median(att))
    assert a["attitude_error_deg"]["p90"] == pytest.approx(0.91) and a["attitude_error_deg"]["max"] == 1.0
    assert a["nees"]["mean"] == pytest.approx(1.0) and a["nees"]["batches"] == 20
    assert a["nees"]["interval"] == pytest.approx(report.nees_interval(20))
    assert a["integers"]["success_rate"] == pytest.approx(0.99) and a["integers"]["checked"] == 1000
    assert (b["runs"], b["failed"], b["convergence"]["fraction"], b["nees"]["mean"]) == (2, 1, 0.5, 3.0)
    names = sorted(Path(f).name for f in result["figures"])
    assert names == ["attitude_error_cdf.png", "nees_histogram.png", "vs_x.png"]
    assert all(Path(f).stat().st_size > 10_000 for f in result["figures"])
    table = (tmp_path / "report" / "report.md").read_text()
    assert "| 1.0 | 10 (0) | 0.550 / 0.910 / 1.000 |" in table
    assert "| 2.0 | 2 (1) |" in table and "3.00 [" in table


@pytest.mark.parametrize(("args", "message"), [
    (["campaign", "SPEC", "--out", "OUT", "--workers", "0"], "--workers must be >= 1, got 0"),
    (["campaign", "SPEC", "--out", "OUT", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
     "--workers applies to the LocalCluster"),
    (["campaign", "nosuch.yaml", "--out", "OUT"], "nosuch.yaml: cannot read campaign spec"),
    (["campaign", "BAD", "--out", "OUT"], "bad.yaml.grid.bursts.duration_s: expected a non-empty list"),
    (["campaign-report", "OUT"], "runs.parquet: no campaign table"),
])
def test_cli_errors_are_one_line(args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from spin_att_nodes.cli import main

    (tmp_path / "bad.yaml").write_text("name: b\nscenario: mica_ideal\nseeds: 1\ngrid: {bursts.duration_s: []}\n")
    (tmp_path / "OUT").mkdir()
    monkeypatch.chdir(tmp_path)
    subs = {"SPEC": str(REPO / "campaigns" / "duty_cycle.yaml"), "BAD": "bad.yaml"}
    assert main([subs.get(a, a) for a in args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("spin-att: error: ") and message in err and "\n" not in err
