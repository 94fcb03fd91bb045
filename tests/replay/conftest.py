"""Fixtures of the end-to-end tests (workstream F): bags/mica_small processed once per session."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"


@pytest.fixture(scope="session")
def processed_small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``spin-att process bags/mica_small`` with the shipped parameters (the default graph); read only."""
    from spin_att_nodes.pipeline.process import run_process
    from spin_att_nodes.pipeline.registry import default_params_file, stages_from_file

    out = tmp_path_factory.mktemp("processed") / "mica_small_processed"
    run_process(SMALL_BAG, out, stages_from_file(default_params_file()))
    return out


@pytest.fixture(scope="session")
def small_report(processed_small: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The report of :func:`processed_small`: (directory, summary)."""
    from spin_att_nodes.report.summary import write_report

    out = tmp_path_factory.mktemp("report")
    return out, write_report(processed_small, out)
