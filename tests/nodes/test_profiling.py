"""SPIN_ATT_PROFILE_DIR: a node process writes its cProfile there; unset, nothing is written."""
from __future__ import annotations

import pstats
from pathlib import Path

import pytest

from spin_att_nodes.nodes.profiling import PROFILE_ENV, profiled


def _work() -> int:
    return sum(i * i for i in range(20000))


def test_profile_written_with_the_work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(PROFILE_ENV, str(tmp_path / "prof"))
    with profiled("tracker"):
        _work()
    stats = pstats.Stats(str(tmp_path / "prof" / "tracker.prof"))
    assert any(name == "_work" for (_, _, name) in stats.stats)  # type: ignore[attr-defined]


def test_nothing_written_when_unset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(PROFILE_ENV, raising=False)
    monkeypatch.chdir(tmp_path)
    with profiled("tracker"):
        _work()
    assert list(tmp_path.iterdir()) == []
