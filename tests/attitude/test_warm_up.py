"""The batch's warm-up (attitude/batch.warm_up) and the stage's thread that runs it
(pipeline/warm_up.WarmUp, started by pipeline/attitude.AttitudeStage)."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.attitude.batch import EstimatorSettings
from spin_att_nodes.pipeline import attitude as stage_module
from spin_att_nodes.pipeline.attitude import AttitudeStage
from spin_att_nodes.scoring.attitude import noisy_diff_phase_from_truth, read_inputs

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"

# In a fresh interpreter: warm_up, then one real batch (tests/attitude/synthetic.py); the batch
# must find every kernel it runs loaded (no new overload: same argument types as the warm-up's).
FRESH_PROCESS = """
import sys
import numpy as np
import numba
from numba.core.dispatcher import Dispatcher
sys.path.insert(0, sys.argv[1])
from synthetic import INERTIA, SPIN_PERIOD_S, make_batch, true_state
from spin_att_nodes.attitude import batch, dynamics, kernels

def loaded():
    out = {name: len(d.overloads) for name, d in vars(kernels).items() if isinstance(d, Dispatcher)}
    out["_rk4"] = len(dynamics._rk4_kernel().overloads)
    return out

assert "scipy.special" not in sys.modules and not any(loaded().values())
settings = batch.EstimatorSettings(inertia_kg_m2=INERTIA, spin_period_s=SPIN_PERIOD_S)
batch.warm_up(settings)
after_warm_up = loaded()
assert "scipy.special" in sys.modules
rng = np.random.default_rng(5)
data, _ = make_batch(rng, *true_state(rng))
solution = batch.solve_batch(data, settings, np.random.default_rng(1))
assert solution.converged, solution.status_reason
print(sorted(k for k, v in after_warm_up.items() if v), loaded() == after_warm_up)
"""


def test_warm_up_loads_every_kernel_a_real_batch_runs() -> None:
    """On numba's JIT (``SPIN_ATT_AOT=0``): the warm-up compiles or loads every overload a real
    batch calls (the ahead-of-time build: tests/test_aot.py)."""
    run = subprocess.run([sys.executable, "-c", FRESH_PROCESS, str(Path(__file__).parent)], capture_output=True, text=True,
                         timeout=300, env={**os.environ, "SPIN_ATT_AOT": "0"})
    assert run.returncode == 0, run.stderr[-2000:]
    names, same = run.stdout.strip().rsplit(" ", 1)
    assert same == "True", f"a real batch after the warm-up loaded more kernels: {run.stdout}"
    for kernel in ("fix_rows", "screen_costs", "screen_refine", "lambda_ltdl", "lambda_reduce", "lambda_search", "_rk4"):
        assert f"'{kernel}'" in names


@pytest.fixture(scope="module")
def diff_phase() -> list[Any]:
    inputs = read_inputs(SMALL_BAG)
    return list(noisy_diff_phase_from_truth(inputs.truth_diff_phase, 0.002, np.random.default_rng(3)))


def _feed(stage: AttitudeStage, msgs: list[Any]) -> list[Any]:
    outs = []
    for m in msgs:
        outs += stage.on_message("/gnss/diff_phase", m, m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
    return outs + stage.finish()


def test_the_stage_warms_up_in_a_thread_from_its_first_arc(diff_phase: list[Any], monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    monkeypatch.setattr(stage_module, "warm_up", lambda settings: calls.append(threading.current_thread().name))
    stage = AttitudeStage()
    assert calls == []  # not at construction: spin-att process forks its worker after it
    outs = _feed(stage, diff_phase)
    assert calls == ["attitude-warm-up"]
    assert sum(o.topic == "/attitude/batch" for o in outs) == 2


def test_results_do_not_depend_on_the_warm_up(diff_phase: list[Any], monkeypatch: pytest.MonkeyPatch) -> None:
    warmed = _feed(AttitudeStage(), diff_phase)
    monkeypatch.setattr(stage_module, "warm_up", lambda settings: None)
    cold = _feed(AttitudeStage(), diff_phase)
    assert [(o.topic, o.log_time_ns, repr(o.msg)) for o in warmed] == [(o.topic, o.log_time_ns, repr(o.msg)) for o in cold]


def test_a_failed_warm_up_raises_at_the_first_batch(diff_phase: list[Any], monkeypatch: pytest.MonkeyPatch) -> None:
    def fails(settings: EstimatorSettings) -> None:
        raise OSError("numba cache unreadable")

    monkeypatch.setattr(stage_module, "warm_up", fails)
    stage, outs, raised = AttitudeStage(), [], []
    for m in diff_phase:  # as a node does: it logs the error and takes the next message
        try:
            outs += stage.on_message("/gnss/diff_phase", m, m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
        except RuntimeError as exc:
            raised.append(str(exc))
    outs += stage.finish()
    assert raised == ["attitude: loading the batch's compiled kernels failed: numba cache unreadable"]
    assert sum(o.topic == "/attitude/batch" for o in outs) == 2  # raised once; both batches solved after it


def test_a_stream_without_a_batch_joins_the_warm_up_at_finish(diff_phase: list[Any], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(stage_module, "warm_up", lambda settings: time.sleep(1.0))
    stage = AttitudeStage()
    assert stage.on_message("/gnss/diff_phase", diff_phase[0], 0) == []
    threads = [t for t in threading.enumerate() if t.name == "attitude-warm-up"]
    assert len(threads) == 1 and threads[0].is_alive()
    stage.finish()  # the stream ended inside its first window: no batch, and the thread is joined
    assert not threads[0].is_alive()


def test_start_begins_the_warm_up_ahead_of_the_stream_once(diff_phase: list[Any], monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    monkeypatch.setattr(stage_module, "warm_up", lambda settings: calls.append(threading.current_thread().name))
    stage = AttitudeStage()
    stage.start()
    stage.start()
    outs = _feed(stage, diff_phase)  # the first arc does not start a second one
    assert calls == ["attitude-warm-up"]
    assert sum(o.topic == "/attitude/batch" for o in outs) == 2
    idle = AttitudeStage()
    monkeypatch.setattr(stage_module, "warm_up", lambda settings: time.sleep(1.0))
    idle.start()
    thread = next(t for t in threading.enumerate() if t.name == "attitude-warm-up")
    assert idle.finish() == [] and not thread.is_alive()  # no message at all: joined at finish
