"""Bad parameter files: each is one clear error before anything runs (no output is created).

Every float parameter of every stage gets a non-finite value; every tuple parameter a NaN
element; then misspelled sections, wrong types, YAML tags, files that are not parameter files.
An empty file is not an error: it warns that the defaults are used.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from faultlib import SCALE, SMALL_BAG, Faults

from spin_att_nodes.cli import main
from spin_att_nodes.pipeline.config import ConfigError
from spin_att_nodes.pipeline.registry import GRAPH, stages_from_file

NON_FINITE = (".nan", ".inf") + (("-.inf",) if SCALE > 1 else ())


def _fields(kind: type) -> list[tuple[str, str]]:
    out = []
    for spec in GRAPH:
        _, config_cls = spec.load()
        out += [(spec.name, f.name) for f in dataclasses.fields(config_cls)
                if isinstance(getattr(config_cls(), f.name), kind)]
    return out


def _params(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path


def _expect_error(path: Path, faults: Faults, *needles: str) -> None:
    try:
        stages_from_file(path, [s.name for s in GRAPH])
    except ConfigError as exc:
        line = str(exc)
        faults.clear_error(line)
        for needle in needles:
            assert needle in line, f"{needle!r} not named in {line!r}"
        return
    faults.fail("silent loss", f"accepted: {path.read_text()!r}")


@pytest.mark.parametrize("value", NON_FINITE)
@pytest.mark.parametrize(("node", "name"), _fields(float))
def test_non_finite_float(node: str, name: str, value: str, tmp_path: Path, faults: Faults) -> None:
    path = _params(tmp_path, f"{node}:\n  ros__parameters:\n    {name}: {value}\n")
    _expect_error(path, faults, node, name, "finite")


@pytest.mark.parametrize(("node", "name"), _fields(tuple))
def test_non_finite_element(node: str, name: str, tmp_path: Path, faults: Faults) -> None:
    path = _params(tmp_path, f"{node}:\n  ros__parameters:\n    {name}: [0.1, .nan, 0.0]\n")
    _expect_error(path, faults, node, name)


BAD_FILES = {
    "misspelled section": ("trackr:\n  ros__parameters:\n    detection_cn0_dbhz: 30.0\n", "trackr"),
    "misspelled, near another": ("atitude:\n  ros__parameters: {}\n", "did you mean 'attitude'"),
    "section without ros__parameters": ("tracker:\n  detection_cn0_dbhz: 30.0\n", "tracker"),
    "ros__parameters not a mapping": ("tracker:\n  ros__parameters: [1, 2]\n", "tracker"),
    "top level a list": ("- tracker\n- attitude\n", "params.yaml"),
    "top level a string": ("just text\n", "params.yaml"),
    "unknown parameter": ("tracker:\n  ros__parameters:\n    detection_cn0: 30.0\n", "detection_cn0"),
    "string for a float": ("tracker:\n  ros__parameters:\n    detection_cn0_dbhz: high\n", "detection_cn0_dbhz"),
    "list for a float": ("tracker:\n  ros__parameters:\n    detection_cn0_dbhz: [1]\n", "detection_cn0_dbhz"),
    "bool for a float": ("tracker:\n  ros__parameters:\n    detection_cn0_dbhz: true\n", "detection_cn0_dbhz"),
    "string for a tuple": ("diff_phase:\n  ros__parameters:\n    baseline_body_m: abc\n", "baseline_body_m"),
    "python tag": ("tracker: !!python/object/apply:os.system ['true']\n", "params.yaml"),
    "yaml syntax": ("tracker: [unclosed\n", "params.yaml"),
    "binary": ("\x00\x01\x02\xff", "params.yaml"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file(case: str, tmp_path: Path, faults: Faults) -> None:
    text, needle = BAD_FILES[case]
    path = tmp_path / "params.yaml"
    path.write_bytes(text.encode("latin-1"))
    _expect_error(path, faults, needle)


@pytest.mark.parametrize("case", ["misspelled section", "string for a float", "python tag"])
def test_cli_bad_params_is_one_line_exit_2_and_no_output(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], faults: Faults
) -> None:
    path = _params(tmp_path, BAD_FILES[case][0])
    out = tmp_path / "out"
    assert main(["process", str(SMALL_BAG), str(out), "--params", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("spin-att: error: ") and "\n" not in err
    assert not out.exists()
    faults.clear_error(err)


def test_empty_file_warns_and_uses_defaults(tmp_path: Path) -> None:
    lines: list[str] = []
    stages = stages_from_file(_params(tmp_path, ""), ["tracker"], warn=lines.append)
    assert lines == [f"{tmp_path / 'params.yaml'}: the file sets no parameters: every stage uses its defaults"]
    assert stages[0].config == type(stages[0].config)()


def test_missing_file_is_one_line(tmp_path: Path, faults: Faults) -> None:
    _expect_error(tmp_path / "params.yaml", faults, "params.yaml")
