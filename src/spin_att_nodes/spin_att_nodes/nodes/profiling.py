"""CPU profiles of node processes: ``SPIN_ATT_PROFILE_DIR=D spin-att graph ...`` writes
``D/<node>.prof`` (and ``D/<node>-worker.prof`` for replay's worker thread), cProfile on the
thread's own CPU clock, loadable with ``python -m pstats`` or ``pstats.Stats``.

Where the graph's time goes is a question about many processes at once; a profile of each node,
taken in the run itself, answers it without changing what the run does (unset: no profiling).
"""
from __future__ import annotations

import cProfile
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

PROFILE_ENV = "SPIN_ATT_PROFILE_DIR"
"""Directory for per-node profiles; unset or empty: nothing is profiled."""


@contextmanager
def profiled(name: str) -> Iterator[None]:
    """Profile the calling thread while inside; write ``$SPIN_ATT_PROFILE_DIR/<name>.prof`` at the end."""
    directory = os.environ.get(PROFILE_ENV)
    if not directory:
        yield
        return
    prof = cProfile.Profile(time.thread_time)
    prof.enable()
    try:
        yield
    finally:
        prof.disable()
        Path(directory).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(Path(directory) / f"{name}.prof")
