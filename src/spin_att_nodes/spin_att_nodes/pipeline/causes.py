"""One warning line per distinct cause: the first occurrence in full, then only a count.

A 10-minute flight has 1200 bursts; one bad setting must not print 1200 lines. Every runner of
stages (``spin-att process``, each stage node of ``spin-att graph``) keeps a :class:`CauseLog`:
a cause is its text with the numbers taken out (``burst 17: bad sample rate nan`` and ``burst 18:
bad sample rate nan`` are one cause), the first line of each is emitted as it happens, and
:meth:`CauseLog.summary` lists every cause with its count at the end.

Stages report what they could not use by appending lines to their ``causes`` list (a plain
attribute, optional in :class:`spin_att_nodes.pipeline.stage.Stage`); the runner drains it after
each call (:meth:`CauseLog.drain`).
"""
from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

CAUSE_PREFIX = "warning cause: "
"""Prefix of a stage node's end-of-run summary lines in its log (``spin-att graph`` collects them)."""
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|\bnan\b|\binf\b", re.IGNORECASE)


def cause_key(line: str) -> str:
    """The cause of a warning line: the line with every number (and nan, inf) replaced by '#'."""
    return _NUMBER.sub("#", line)


class CauseLog:
    """Counts warning lines by cause; emits the first of each through ``emit``."""

    def __init__(self, emit: Callable[[str], object]) -> None:
        self._emit = emit
        self.counts: dict[str, int] = {}
        self.first: dict[str, str] = {}

    def warn(self, line: str) -> None:
        """Record one occurrence; the first of its cause is emitted, the rest only counted."""
        key = cause_key(line)
        if key not in self.counts:
            self.counts[key] = 0
            self.first[key] = line
            self._emit(line)
        self.counts[key] += 1

    def drain(self, stage: Any) -> None:
        """Take and record the lines a stage appended to its ``causes`` list (if it has one)."""
        pending = getattr(stage, "causes", None)
        if pending:
            for line in pending:
                self.warn(line)
            pending.clear()

    @property
    def total(self) -> int:
        """Occurrences of every cause together."""
        return sum(self.counts.values())

    def summary(self) -> list[str]:
        """One line per cause, most frequent first: ``N x <first line>``."""
        order = sorted(self.counts, key=lambda k: (-self.counts[k], k))
        return [f"{self.counts[k]} x {self.first[k]}" for k in order]
