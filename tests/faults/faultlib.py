"""The fault-injection suite (issue 16): its size, the outcome tally and the rules of a case.

Every case must end in exactly one of two outcomes: a clear error (a project exception or a
one-line message and a non-zero exit, no traceback) or a complete and correct output. A case
records its outcome through the ``faults`` fixture; anything else fails it under one of the
suite's four counts: ``traceback`` (an unexpected exception, a traceback or an "internal error"
line), ``hang`` (a run past its time limit), ``silent loss`` (fewer or different messages than
the input without an error) and ``unfinalized`` (an output bag without metadata.yaml or that
does not read back). The counts are printed at the end (``make faults`` runs a longer version:
``SPIN_ATT_FAULTS_SCALE=4``, more offsets, seeds and fuzzing examples).
"""
from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SMALL_BAG = REPO / "bags" / "mica_small"
LEGACY_BAG = REPO / "bags" / "mica_small_gps_stamps"
"""mica_small as spin_att wrote it before (GPS-time stamps, and no CRCs: rosbags writes none)."""
SCALE = max(1, int(os.environ.get("SPIN_ATT_FAULTS_SCALE", "1")))
"""Multiplier of the number of injected faults (1 in ``make test``)."""
CRC_BAG_SECONDS = 3.0
"""The corruption cases use the first 3 s of mica_small, rewritten by our writer (CRCs, 3 chunks)."""

OUTCOMES: Counter[str] = Counter()
FAILURE_KINDS = ("traceback", "hang", "silent loss", "unfinalized")
PLURAL = {"traceback": "tracebacks", "hang": "hangs", "silent loss": "silent losses",
          "unfinalized": "unfinalized outputs"}


class Faults:
    """Records one case's outcome; a wrong one fails the case under one of :data:`FAILURE_KINDS`."""

    def __init__(self) -> None:
        self.outcome = ""

    def clear_error(self, line: str = "") -> None:
        """The case ended in a clear error; ``line`` (if given) must be one line without a traceback."""
        if "Traceback" in line or "internal error" in line:
            self.fail("traceback", line)
        if line.strip().count("\n"):
            self.fail("traceback", f"more than one line: {line!r}")
        self.outcome = "clear error"

    def complete(self) -> None:
        """The case produced a complete and correct output."""
        self.outcome = "complete"

    def fail(self, kind: str, detail: str) -> None:
        assert kind in FAILURE_KINDS
        self.outcome = kind
        pytest.fail(f"{kind}: {detail}")
