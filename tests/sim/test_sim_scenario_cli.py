"""Scenario validation and the ``spin-att simulate`` command line: one-line errors naming the field."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from spin_att_nodes.cli import main
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import gps_s_to_ns
from spin_att_nodes.sim.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario, scenario_from_dict
from spin_att_nodes.sim.simulate import select_ephemerides


def _default() -> dict[str, Any]:
    return yaml.safe_load(DEFAULT_SCENARIO.read_text())


def _with(section: str, key: str, value: Any) -> dict[str, Any]:
    data = _default()
    data[section][key] = value
    return data


def test_default_scenario_is_mica_like() -> None:
    sc = load_scenario()
    assert sc.samples_per_burst == 130279
    assert len(sc.burst_starts_rel_s) == 120
    assert gps_s_to_ns(sc.start_gps_s) % 1_000_000 == 0  # bursts start on whole milliseconds
    j = sc.rigid_body.principal_inertia_kg_m2
    assert j[2] < min(j[:2]) and sc.rigid_body.spin_rate_hz == 0.3
    assert abs(sc.antennas.line_bias_m / 0.1903 - round(sc.antennas.line_bias_m / 0.1903)) > 0.1
    assert len(select_ephemerides(sc)) >= 24


@pytest.mark.parametrize(
    ("data", "field"),
    [
        (_with("window", "duration_s", -1.0), "window.duration_s: must be > 0"),
        (_with("bursts", "duration_s", 0.6), "bursts.duration_s: must not exceed bursts.period_s"),
        (_with("front_end", "encoding", "ibyte"), "front_end.encoding: must be one of real, complex"),
        (_with("front_end", "sample_rate_hz", "fast"), "front_end.sample_rate_hz: expected a number"),
        (_with("rigid_body", "principal_inertia_kg_m2", [1.0, 5.0, 5.2]), "z must be the minor axis"),
        (_with("antennas", "positions_body_m", [[0.15, 0.0, 0.4]]), "antennas.positions_body_m"),
        (_with("bursts", "mode", "sometimes"), "bursts.mode"),
        (_with("epoch", "launch_gps_time", "2022-13-01T00:00:00"), "epoch.launch_gps_time: expected ISO 8601"),
        (_with("hci", "boresight_body", [0.0, 0.0, 0.0]), "hci.boresight_body"),
    ],
)
def test_bad_values_name_the_field(data: dict[str, Any], field: str) -> None:
    with pytest.raises(ScenarioError, match=field.replace("(", r"\(")) as err:
        scenario_from_dict(data)
    assert "\n" not in str(err.value)


def test_unknown_and_missing_keys() -> None:
    data = _with("launch", "apogee_km", 325)
    with pytest.raises(ScenarioError, match=r"launch\.apogee_km: unknown key"):
        scenario_from_dict(data)
    data = _default()
    del data["front_end"]["if_frequency_hz"]
    with pytest.raises(ScenarioError, match=r"front_end\.if_frequency_hz: missing"):
        scenario_from_dict(data)


def test_epoch_outside_the_ephemeris_validity() -> None:
    sc = scenario_from_dict(_with("epoch", "launch_gps_time", "2022-01-03T12:00:00"))
    with pytest.raises(ScenarioError, match=r"epoch\.launch_gps_time: .* outside the validity of brdc0010\.22n"):
        select_ephemerides(sc)


def _run(tmp_path: Path, capsys: pytest.CaptureFixture[str], data: dict[str, Any], *args: str) -> tuple[int, str]:
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    rc = main(["simulate", "--scenario", str(path), "--out", str(tmp_path / "bag"), *args])
    return rc, capsys.readouterr().err


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, err = _run(tmp_path, capsys, _default(), "--duration", "-3")
    assert rc == 2 and err.startswith("spin-att: error: window.duration_s: must be > 0") and err.count("\n") == 1
    rc, err = _run(tmp_path, capsys, _with("epoch", "launch_gps_time", "2010-07-01T12:00:00"))
    assert rc == 2 and "epoch.launch_gps_time" in err and "outside the validity" in err
    rc, err = _run(tmp_path, capsys, _with("front_end", "encoding", "int16"))
    assert rc == 2 and "front_end.encoding" in err
    rc, err = _run(tmp_path, capsys, _default(), "--start", "560")
    assert rc == 2 and "after impact" in err


def test_cli_continuous_mode_writes_contiguous_bursts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = _default()
    data["bursts"]["period_s"] = 0.05  # keep the test small: 2 contiguous 50 ms bursts
    rc, err = _run(tmp_path, capsys, data, "--continuous", "--duration", "0.1", "--seed", "5")
    assert rc == 0, err
    with BagReader(tmp_path / "bag") as reader:
        bursts = [m for _, _, _, m in reader.messages(["/rf/bursts"])]
    assert len(bursts) == 2
    n = bursts[0].samples_per_antenna
    assert n == round(0.05 * 5.714e6)
    gap_ns = (bursts[1].header.stamp.sec - bursts[0].header.stamp.sec) * 10**9 + (
        bursts[1].header.stamp.nanosec - bursts[0].header.stamp.nanosec)
    assert gap_ns == 50_000_000  # back to back: each burst is one full period of samples
