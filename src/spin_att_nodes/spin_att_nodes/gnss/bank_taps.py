"""Which correlator taps the bank's compiled sums take four at a time as vector lanes
(:func:`.kernels.tap_sums`, :func:`.kernels.banks_sums`): plain Python, so that choosing the bank's
path (:func:`.correlators.correlator_banks`) needs no compiler; :mod:`.kernels` compiles
:func:`even_step` for its own choice inside the loops."""
from __future__ import annotations

VECTOR_TAP_STEPS = (1, 2)
"""Tap spacings, samples, that the bank sums four at a time as vector lanes."""


def even_step(t0: int, t1: int, t2: int, t3: int) -> int:
    """The spacing of four tap starts if they are evenly spaced, else 0."""
    step = t1 - t0
    return step if t2 - t1 == step and t3 - t2 == step else 0


def vector_taps(tap_starts: list[int]) -> bool:
    """Whether the bank sums every one of these taps as a vector lane: groups of four, each evenly
    spaced by one of :data:`VECTOR_TAP_STEPS` (the default bank's four taps are)."""
    groups = [tap_starts[i:i + 4] for i in range(0, len(tap_starts), 4)]
    return all(len(g) == 4 and even_step(*g) in VECTOR_TAP_STEPS for g in groups)
