"""Fixtures of the end-to-end tests (workstream F): bags/mica_small processed once per session.

bags/mica_small is an ideal-world bag (scenario mica_ideal: the estimators' own world, for
checks against the Cramér-Rao bound), so it is processed with the parameters of that
scenario's knowledge (no model-error terms), written by spin_att_nodes.sim.params.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"


@pytest.fixture(scope="session")
def ideal_params(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The parameter file of mica_ideal's knowledge (the shipped file with its values in place)."""
    from spin_att_nodes.sim.params import write_params_file
    from spin_att_nodes.sim.scenario import load_scenario

    return write_params_file(load_scenario("mica_ideal"), tmp_path_factory.mktemp("params") / "mica_ideal_params.yaml")


@pytest.fixture(scope="session")
def processed_small(tmp_path_factory: pytest.TempPathFactory, ideal_params: Path) -> Path:
    """``spin-att process bags/mica_small`` with mica_ideal's parameters (the default graph); read
    only. Every input message reaches every stage: none is dropped."""
    from spin_att_nodes.pipeline.process import run_process
    from spin_att_nodes.pipeline.registry import stages_from_file

    out = tmp_path_factory.mktemp("processed") / "mica_small_processed"
    result = run_process(SMALL_BAG, out, stages_from_file(ideal_params))
    assert result.complete and result.dropped == 0, f"{result.dropped} message(s) dropped"
    return out


@pytest.fixture(scope="session")
def small_report(processed_small: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The report of :func:`processed_small`: (directory, summary)."""
    from spin_att_nodes.report.summary import write_report

    out = tmp_path_factory.mktemp("report")
    return out, write_report(processed_small, out)
