"""Progress over flight time for streaming runs (``process``, ``graph``): tqdm, or plain lines under CI=true."""
from __future__ import annotations

import os
import sys
from types import TracebackType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # imported with the first bar: after the first message (process's start-up), never under CI=true
    from tqdm import tqdm


class FlightProgress:
    """Shows how much of a bag's flight time has been handled (seconds of flight).

    Call :meth:`update` with the log time reached; use as a context manager so the bar closes.
    """

    def __init__(self, desc: str) -> None:
        self.desc = desc
        self.plain = os.environ.get("CI", "").lower() == "true"
        self._bar: tqdm[Any] | None = None
        self._next_tenth = 1
        self._total_s = 0.0

    def __enter__(self) -> FlightProgress:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def update(self, t_ns: int, start_ns: int, end_ns: int) -> None:
        """The run has reached log time ``t_ns`` of a bag spanning ``start_ns`` .. ``end_ns``."""
        total_s = max((end_ns - start_ns) * 1e-9, 1e-9)
        done_s = min(max((t_ns - start_ns) * 1e-9, 0.0), total_s)
        if self.plain:
            while self._next_tenth <= 10 and done_s >= total_s * self._next_tenth / 10:
                print(f"{self.desc}: {total_s * self._next_tenth / 10:.1f}/{total_s:.1f} s of flight",
                      file=sys.stderr, flush=True)
                self._next_tenth += 1
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=round(total_s, 1), desc=self.desc, unit="s", file=sys.stderr, leave=False,
                             bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s of flight [{elapsed}<{remaining}]")
        self._bar.update(round(done_s, 1) - self._bar.n)

    def close(self) -> None:
        """Close the bar (idempotent)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
