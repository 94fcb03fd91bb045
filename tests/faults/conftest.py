"""Fixtures of the fault-injection suite (rules and counts: ``faultlib.py``)."""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from faultlib import CRC_BAG_SECONDS, FAILURE_KINDS, OUTCOMES, PLURAL, SCALE, SMALL_BAG, Faults

_RECORDERS: dict[str, Faults] = {}


@pytest.fixture
def faults(request: pytest.FixtureRequest) -> Iterator[Faults]:
    """The outcome recorder of one case (counted in the end-of-run tally)."""
    f = Faults()
    _RECORDERS[request.node.nodeid] = f
    yield f


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.when == "call" and report.passed and "tests/faults/" in report.nodeid:
        OUTCOMES["passed"] += 1
        recorder = _RECORDERS.pop(report.nodeid, None)
        if recorder is not None and recorder.outcome in ("clear error", "complete"):
            OUTCOMES[recorder.outcome] += 1
    if report.when == "call" and report.failed and "tests/faults/" in report.nodeid:
        longrepr = str(report.longrepr)
        kind = next((k for k in FAILURE_KINDS if f"{k}:" in longrepr), "traceback")
        OUTCOMES[f"failed ({kind})"] += 1


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not OUTCOMES:
        return
    failed = {k: OUTCOMES[f"failed ({k})"] for k in FAILURE_KINDS}
    cases = OUTCOMES["passed"] + sum(failed.values())
    other = OUTCOMES["passed"] - OUTCOMES["clear error"] - OUTCOMES["complete"]
    terminalreporter.write_line(
        f"faults: {cases} cases (scale {SCALE}), {OUTCOMES['passed']} passed: {OUTCOMES['clear error']} clear "
        f"errors, {OUTCOMES['complete']} complete outputs, {other} property/behaviour checks; "
        + ", ".join(f"{n} {PLURAL[k]}" for k, n in failed.items())
    )


@pytest.fixture(scope="session")
def crc_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 3 s of bags/mica_small written by BagWriter (chunk, data and summary CRCs); read only."""
    from spin_att_nodes.io.bag import BagReader, BagWriter

    out = tmp_path_factory.mktemp("crc") / "small"
    with BagReader(SMALL_BAG) as reader, BagWriter(out) as writer:
        stop = reader.start_ns + round(CRC_BAG_SECONDS * 1e9)
        for topic, typename, t_ns, raw in reader.raw_messages(stop_ns=stop):
            writer.write_raw(topic, typename, raw, t_ns)
    return out


@pytest.fixture(scope="session")
def crc_messages(crc_bag: Path) -> list[tuple[str, int, bytes]]:
    """Every message of :func:`crc_bag`: (topic, log time, bytes), in the reader's order."""
    from spin_att_nodes.io.bag import BagReader

    with BagReader(crc_bag) as reader:
        return [(t, n, d) for t, _, n, d in reader.raw_messages()]
