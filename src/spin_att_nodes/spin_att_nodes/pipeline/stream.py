"""One stream per estimate: overlapping batch histories cut into one sequence of stamps.

Batch windows of length L every P < L overlap by L - P (6 s every 4 s: 2 s). Each batch
propagates its solution over its whole window, so two batches would publish the same stamps.
:class:`BatchStream` publishes each stamp from one batch only: the one whose window middle is
nearest (the middle P seconds of each window, ``[middle - P/2, middle + P/2)``). The first batch
also publishes the start of its window and the last one the end of its window (held back until
the next batch or ``finish()``), and where a batch did not converge its neighbours' windows fill
what they cover. Stamps leave in increasing order, each once.
"""
from __future__ import annotations

from collections.abc import Sequence

from spin_att_nodes.pipeline.stage import Output

Sample = tuple[int, list[Output]]
"""(stamp, GPS int ns; the outputs at that stamp, e.g. quaternion and angular velocity)."""


class BatchStream:
    """Cuts consecutive batches' histories into one stream (module docstring)."""

    def __init__(self, batch_period_s: float) -> None:
        self.half_period_ns = round(0.5 * batch_period_s * 1e9)
        self._tail: list[Sample] = []
        self._last_ns: int | None = None
        self._previous_converged = False

    def batch(self, window_start_ns: int, window_end_ns: int, samples: Sequence[Sample] | None) -> list[Output]:
        """The outputs to publish now for one batch (in batch order); ``samples`` None = not converged."""
        if samples is None:
            out = self._emit(self._tail)  # nobody owns this batch's part: the previous window fills it
            self._tail, self._previous_converged = [], False
            return out
        middle = (window_start_ns + window_end_ns) // 2
        lo = middle - self.half_period_ns if self._previous_converged else window_start_ns
        hi = middle + self.half_period_ns
        out = self._emit([s for s in samples if lo <= s[0] < hi])
        self._tail = [s for s in samples if s[0] >= hi]
        self._previous_converged = True
        return out

    def finish(self) -> list[Output]:
        """End of stream: the last converged batch publishes the rest of its window."""
        out = self._emit(self._tail)
        self._tail = []
        return out

    def _emit(self, samples: Sequence[Sample]) -> list[Output]:
        out: list[Output] = []
        for t_ns, outputs in samples:
            if self._last_ns is None or t_ns > self._last_ns:
                out.extend(outputs)
                self._last_ns = t_ns
        return out
