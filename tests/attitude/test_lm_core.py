"""Issue 13 item 5 and issue 14: the GPS batch and the mag/HCI batch run on the one LM core
(``solver.lock_step_lm``) and on the faster evaluation, and give what the separate loops of
before gave.

Reference: ``tests/data/reference/lm_core_reference.npz``, the inputs and outputs of every
``solve_batch`` and ``solve_mag_hci`` call of a realistic 60 s flight plus synthetic GPS batches
that take the LM through rejected starts, growing damping, restart chunks and no convergence,
computed by the code of before (main at 8f26239; :mod:`lm_reference` says how). Every float
agrees to 1e-9 (relative to max(1, |x|)); integers, flags and reasons are equal, except a mag/HCI
batch's reported ``iterations``, which may differ by up to :data:`MAG_ITERATIONS_TOL`: its rows
are compiled loops since issue 14 (``attitude/mag_hci_kernels.py``, the same arithmetic in another
order), and near a minimum an LM trial changes the cost by ~1e-13 relative, so whether it is kept
(``cost_new < cost``) and when the damping lets the stopping test fire turn on rounding; the
solution itself agrees to 1e-9 (6 of the 14 flight batches count 1-4 trials more or fewer).
"""
from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.attitude import batch, mag_hci, solver

from .lm_reference import unflatten

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "reference" / "lm_core_reference.npz"
REL_TOL = 1e-9
MAG_ITERATIONS_TOL = 5


@pytest.fixture(scope="module")
def store() -> Iterator[Any]:
    with np.load(REFERENCE, allow_pickle=False) as z:
        yield {k: z[k] for k in z.files}


def _cases(store: dict[str, Any], kind: str) -> list[str]:
    return sorted({k.split(".")[0] for k in store if k.startswith(kind) and k[len(kind)].isdigit()},
                  key=lambda s: int(s[len(kind):]))


def _rng(store: dict[str, Any], key: str) -> np.random.Generator:
    rng = np.random.default_rng(0)
    rng.bit_generator.state = json.loads(str(store[f"{key}.rng"]))
    return rng


def _differences(new: Any, ref: Any, iterations_tol: int = 0) -> list[str]:
    bad = []
    for f in dataclasses.fields(ref):
        a, b = getattr(new, f.name), getattr(ref, f.name)
        if f.name == "iterations" and iterations_tol:
            if abs(a - b) > iterations_tol:
                bad.append(f"{f.name}: {a!r} != {b!r} (by more than {iterations_tol})")
        elif isinstance(b, np.ndarray | float) and not isinstance(b, bool):
            xa, xb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            if xa.shape != xb.shape or not np.array_equal(np.isnan(xa), np.isnan(xb)):
                bad.append(f"{f.name}: shape or NaNs differ")
            elif np.any(np.abs(xa - xb) > REL_TOL * np.maximum(1.0, np.abs(xb))):
                bad.append(f"{f.name}: max |diff| {np.nanmax(np.abs(xa - xb)):.3g}")
        elif a != b:
            bad.append(f"{f.name}: {a!r} != {b!r}")
    return bad


def _solve_batch(store: dict[str, Any], key: str, **changes: Any) -> batch.BatchSolution:
    data = unflatten(store, f"{key}.in.data")
    settings = dataclasses.replace(unflatten(store, f"{key}.in.settings"), **changes)
    return batch.solve_batch(data, settings, _rng(store, key))


def test_the_reference_covers_the_paths_of_the_lm(store: dict[str, Any]) -> None:
    """The stored cases take the old loops through every branch the core has to reproduce."""
    refs = [unflatten(store, f"{k}.out") for k in _cases(store, "batch")]
    assert len(refs) >= 14 + 3
    assert any(not r.converged for r in refs)  # no chi-square consistent minimum in the restarts
    assert any(r.restarts > 8 for r in refs)  # several chunks
    mags = [unflatten(store, f"{k}.out") for k in _cases(store, "mag_hci")]
    assert len(mags) >= 14 and any(m.crossings_rejected for m in mags)


def test_gps_batches_equal_the_loop_of_before(store: dict[str, Any]) -> None:
    bad = {}
    for key in _cases(store, "batch"):
        diff = _differences(_solve_batch(store, key), unflatten(store, f"{key}.out"))
        if diff:
            bad[key] = diff
    assert bad == {}


def test_mag_hci_batches_equal_the_loop_of_before(store: dict[str, Any]) -> None:
    bad = {}
    for key in _cases(store, "mag_hci"):
        new = mag_hci.solve_mag_hci(unflatten(store, f"{key}.in.mag"), unflatten(store, f"{key}.in.hci"),
                                    unflatten(store, f"{key}.in.settings"), _rng(store, key))
        diff = _differences(new, unflatten(store, f"{key}.out"), iterations_tol=MAG_ITERATIONS_TOL)
        if diff:
            bad[key] = diff
    assert bad == {}


def test_the_comparison_sees_a_change_of_the_stopping_rule(store: dict[str, Any]) -> None:
    """The check can fail: a flight batch (4 steps in the reference) stopped after 3 steps."""
    assert _differences(_solve_batch(store, "batch0", max_iterations=3), unflatten(store, "batch0.out")) != []


def test_one_start_and_lock_step_share_the_marquardt_rule() -> None:
    """The smoother's single-start driver and the lock-step driver with the same Marquardt rule
    and stopping reach the same minimum of a curve fit in the same number of kept steps."""
    t = np.linspace(0.0, 3.0, 40)
    y = 2.0 * np.exp(-0.7 * t) + 0.3

    def residual_jacobian(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f = x[..., 0, None] * np.exp(-x[..., 1, None] * t) + x[..., 2, None]
        jac = np.stack([np.exp(-x[..., 1, None] * t), -x[..., 0, None] * t * np.exp(-x[..., 1, None] * t),
                        np.ones_like(f)], axis=-1)
        return (y - f) / 1e-3, jac / 1e-3

    settings = solver.LMSettings(max_iterations=50, cost_tolerance=1e-12)
    one = solver.levenberg_marquardt(lambda x: solver.Linearization(*residual_jacobian(x)), lambda x, d: x + d,
                                     np.array([1.0, 0.2, 0.0]), settings)
    stepped = solver.lock_step_lm(lambda x: solver.GaussNewton.whitened(*residual_jacobian(x)), lambda x, d: x + d,
                                  np.array([[1.0, 0.2, 0.0], [3.0, 1.5, 1.0]]), settings.damping, settings.stopping)
    assert one.converged
    np.testing.assert_allclose(one.x, [2.0, 0.7, 0.3], atol=1e-9)
    np.testing.assert_allclose(stepped.x, [[2.0, 0.7, 0.3]] * 2, atol=1e-9)
    assert stepped.iterations[0] >= one.iterations
