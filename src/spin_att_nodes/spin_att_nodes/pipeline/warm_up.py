"""A stage's one-off loading on a thread of its own (issue 14: start-up off the stream).

A stage whose first message pays a one-off cost (numba's import and disk cache, scipy modules)
starts :class:`WarmUp` ahead of its data (its ``start()``, called by ``spin-att process`` when the
first message has been read, by a worker at its start, by a graph node at its construction, or by
its first message) and joins it before the first piece of work that
needs it; the results never depend on it. Used by :class:`.tracker.TrackerStage` and
:class:`.attitude.AttitudeStage`, which differ only in what they do with a failure.
"""
from __future__ import annotations

import threading
from collections.abc import Callable


class WarmUp:
    """``load()`` on a daemon thread named ``name``, started at construction."""

    def __init__(self, load: Callable[[], None], name: str) -> None:
        self._error: Exception | None = None
        self._thread = threading.Thread(target=self._run, args=(load,), name=name, daemon=True)
        self._thread.start()

    def _run(self, load: Callable[[], None]) -> None:
        try:
            load()
        except Exception as exc:  # handed to the stage's own thread by join()
            self._error = exc

    def is_alive(self) -> bool:
        """Whether the loading still runs."""
        return self._thread.is_alive()

    def join(self) -> Exception | None:
        """Wait for the loading; the exception it raised, handed over once (None afterwards and
        when it succeeded), so a stage reports a failure once and then loads what it needs itself."""
        self._thread.join()
        error, self._error = self._error, None
        return error
