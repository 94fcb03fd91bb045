"""The tracker stage over bags/mica_small: figures against the simulator's truth, bad input."""
from __future__ import annotations

import copy
import os
import pickle
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.pipeline import tracker as tracker_module
from spin_att_nodes.pipeline.tracker import (
    STATUS_BAD_INPUT,
    STATUS_TRACKED,
    TrackerConfig,
    TrackerStage,
    _Last,
)
from spin_att_nodes.scoring.tracks import read_tracks, score_tracks

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
INPUTS = ("/rf/bursts", "/gps/ephemeris", "/nav/receiver_state")


@pytest.fixture(scope="module")
def inputs() -> list[tuple[str, Any, int]]:
    with BagReader(SMALL_BAG) as reader:
        return [(topic, msg, t_ns) for topic, _, t_ns, msg in reader.messages(list(INPUTS))]


def _run(stage: TrackerStage, msgs: list[tuple[str, Any, int]]) -> list[Any]:
    out = [o for topic, msg, t in msgs for o in stage.on_message(topic, msg, t)] + stage.finish()
    return [o.msg for o in out]


def test_figures_on_the_small_bag(inputs: list) -> None:
    tracks = {(int(m.burst_index), str(m.antenna_id), int(m.prn)): m for m in _run(TrackerStage(), inputs)}
    f = score_tracks(tracks, read_tracks(SMALL_BAG, "/truth/tracks"))
    # issue 4's figures, with tolerances widened for 20 bursts instead of 120
    assert f["n_truth_strong"] > 300
    assert f["detection_rate"] >= 0.97
    assert f["false_track_fraction"] <= 0.01
    assert 0.5 <= f["phase_nees_mean"] <= 2.0
    assert f["phase_mean_error_ratio_rms"] <= 1.7
    assert f["slip_fraction"] <= 0.02
    assert 0.4 <= f["doppler_nees_mean"] <= 2.5
    assert 0.4 <= f["code_nees_mean"] <= 2.5


def test_interleaving_does_not_change_the_output(inputs: list) -> None:
    first = [m for m in inputs if m[0] != "/rf/bursts" or m[1].burst_index < 3]
    # all bursts first, then the receiver states: same tracks as in log-time order
    bursts_first = sorted(first, key=lambda m: (m[0] != "/gps/ephemeris", m[0] != "/rf/bursts", m[2]))
    a = _run(TrackerStage(), first)
    b = _run(TrackerStage(), bursts_first)
    assert len(a) == len(b) > 0
    for x, y in zip(sorted(a, key=lambda m: (m.burst_index, m.antenna_id, m.prn)),
                    sorted(b, key=lambda m: (m.burst_index, m.antenna_id, m.prn)), strict=True):
        assert (x.burst_index, x.antenna_id, x.prn, x.status) == (y.burst_index, y.antenna_id, y.prn, y.status)
        np.testing.assert_array_equal(x.carrier_phase_cycles, y.carrier_phase_cycles)


def _with_burst(inputs: list, change: Any, last: int = 1) -> list:
    """Bursts 0..``last`` (and everything else), burst 1 modified by ``change``."""
    out = []
    for topic, msg, t in inputs:
        if topic == "/rf/bursts":
            if msg.burst_index > last:
                continue
            if msg.burst_index == 1:
                msg = copy.deepcopy(msg)
                change(msg)
        out.append((topic, msg, t))
    return out


def _short(msg: Any) -> None:
    msg.samples = msg.samples[: len(msg.samples) // 2]


def _saturated(msg: Any) -> None:
    msg.samples = np.full_like(msg.samples, 3)


def _unknown_encoding(msg: Any) -> None:
    msg.encoding = 7


def _one_antenna(msg: Any) -> None:
    n = int(msg.samples_per_antenna)
    msg.samples = msg.samples[:n]
    msg.antenna_ids = ["A"]
    msg.antenna_positions_body_m = msg.antenna_positions_body_m[:3]


def _out_of_range(msg: Any) -> None:
    msg.samples = msg.samples.copy()
    msg.samples[: int(msg.samples_per_antenna)] = -128  # antenna A: not a 2-bit value (e.g. a NaN marker)


def _a_day_later(msg: Any) -> None:
    msg.header.stamp.sec += 86400  # outside the ephemerides: no cold unaided search of every PRN (~15 s)


def _a_minute_later(msg: Any) -> None:
    msg.header.stamp.sec += 60  # the ephemerides still cover it, but 50 s after the last receiver state


@pytest.mark.parametrize(
    "change, antennas, reason",
    [
        (_short, {"A", "B"}, "declared"),
        (_saturated, {"A", "B"}, "saturated"),
        (_unknown_encoding, {"A", "B"}, "unknown encoding"),
        (_one_antenna, {"B"}, "antenna B missing"),
        (_out_of_range, {"A"}, "exceed the 2-bit range"),
        (_a_day_later, {"A", "B"}, "outside the broadcast ephemerides"),
        (_a_minute_later, {"A", "B"}, "after the last receiver state (limit receiver_state_max_gap_s"),
    ],
    ids=["short", "saturated", "encoding", "antenna-missing", "out-of-range", "stamp-a-day-later",
         "stamp-a-minute-later"],
)
def test_bad_input_gives_a_status_and_the_stage_keeps_running(inputs: list, change: Any, antennas: set,
                                                              reason: str) -> None:
    msgs = _run(TrackerStage(TrackerConfig()), _with_burst(inputs, change))
    bad = [m for m in msgs if m.burst_index == 1 and m.status == STATUS_BAD_INPUT]
    assert {m.antenna_id for m in bad} == antennas
    assert all(reason in m.status_reason for m in bad)
    # the first burst is tracked normally, and on the second every good antenna still is
    assert sum(m.status == STATUS_TRACKED for m in msgs if m.burst_index == 0) >= 16
    good = {"A", "B"} - antennas
    assert {m.antenna_id for m in msgs if m.burst_index == 1 and m.status == STATUS_TRACKED} == good


def test_a_signal_lost_for_a_burst_is_tracked_again_from_its_last_state(inputs: list) -> None:
    """Antenna A's samples of burst 1 replaced by noise: every signal there is lost. In burst 2 they
    are predicted from their burst-0 states and tracked at once (an FFT search found nothing in
    burst 1, and would otherwise only be repeated after reacquisition_interval_s)."""
    def noise_on_a(msg: Any) -> None:
        n = int(msg.samples_per_antenna)
        msg.samples = msg.samples.copy()
        msg.samples[:n] = np.random.default_rng(7).choice(np.array([-3, -1, 1, 3], dtype=np.int8), n)

    out = _run(TrackerStage(TrackerConfig()), _with_burst(inputs, noise_on_a, last=2))

    def tracked(burst: int, antenna: str) -> set[int]:
        return {int(m.prn) for m in out if m.burst_index == burst and m.antenna_id == antenna and m.status == STATUS_TRACKED}

    assert len(tracked(0, "A")) >= 8
    assert tracked(1, "A") == set()
    assert tracked(2, "A") >= tracked(0, "A")


@pytest.mark.parametrize(("gap_s", "predicted"), [(4.9, True), (5.1, False)])
def test_a_lost_signal_coasts_for_five_seconds(inputs: list, gap_s: float, predicted: bool) -> None:
    """Within PREDICT_MAX_GAP_S of its last tracked state a lost signal is predicted; after it, it is
    searched (and its state forgotten)."""
    burst = next(m for topic, m, _ in inputs if topic == "/rf/bursts")
    stage = TrackerStage(TrackerConfig(aiding=False))
    stage._last[("A", 7)] = _Last(stamp_ns(burst) - round(gap_s * 1e9), 0.0, 1000.0, 0.0, 500.0, 5.0, 20.0, 0.01,
                                  coasting=True)
    plan, to_acquire, _ = stage._plan(burst, 0.0, ["A"], [7], None)
    assert [r.prn for r in plan] == ([7] if predicted else [])
    assert to_acquire == ([] if predicted else [(0, 7)])
    assert (("A", 7) in stage._last) == predicted


def _field_bytes(msg: Any) -> list[tuple[str, bytes]]:
    """Every field of a SatTrack as bytes (arrays with dtype and shape; floats by their bits)."""
    out = []
    for name in msg.__dataclass_fields__:
        v = getattr(msg, name)
        if isinstance(v, np.ndarray):
            out.append((name, f"{v.dtype}{v.shape}".encode() + v.tobytes()))
        elif isinstance(v, float):
            out.append((name, np.float64(v).tobytes()))
        else:
            out.append((name, repr(v).encode()))
    return out


def test_worker_threads_do_not_change_the_output(inputs: list) -> None:
    # the first 8 bursts: the first burst's cold acquisition of every PRN with the coarse clock
    # search, predicted tracks, re-searches; 3 threads split 2-track and 20-track bursts unevenly
    first = [m for m in inputs if m[0] != "/rf/bursts" or m[1].burst_index < 8]
    one = _run(TrackerStage(TrackerConfig(worker_threads=1)), first)
    three = _run(TrackerStage(TrackerConfig(worker_threads=3)), first)
    assert sum(m.status == STATUS_TRACKED for m in one) > 100
    assert len(one) == len(three)
    for a, b in zip(one, three, strict=True):
        assert _field_bytes(a) == _field_bytes(b)


@pytest.mark.parametrize("threads", [-1, 65])
def test_worker_threads_out_of_range(threads: int) -> None:
    with pytest.raises(ValueError, match=r"worker_threads: must be in 0\.\.64"):
        TrackerConfig(worker_threads=threads)


WARM_UP_CHECK = """
import sys
from spin_att_nodes.gnss import kernels
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.pipeline.tracker import TrackerStage, warm_up

used = ("banks_sums", "noise_code_sums", "cmul32_pairs", "block_power", "shifted_products", "srif_bit_filter", "rts_backward")
assert all(not getattr(kernels, k).signatures for k in used)
warm_up()
loaded = {k: list(getattr(kernels, k).signatures) for k in used}
stage = TrackerStage()
out = []
with BagReader(sys.argv[1]) as reader:
    for topic, _, t_ns, msg in reader.messages(["/rf/bursts", "/gps/ephemeris", "/nav/receiver_state"]):
        if topic != "/rf/bursts" or msg.burst_index < 3:
            out += stage.on_message(topic, msg, t_ns)
assert len(out + stage.finish()) > 0
after = {k: list(getattr(kernels, k).signatures) for k in used}
print(all(len(v) == 1 for v in loaded.values()), after == loaded)
"""


def test_warm_up_loads_every_kernel_the_bursts_use() -> None:
    # a fresh interpreter: each kernel loaded once by the warm-up, and the bursts add no signature
    # on numba's JIT (its dispatchers count the signatures); the build: tests/test_aot.py (no numba at all)
    run = subprocess.run([sys.executable, "-c", WARM_UP_CHECK, str(SMALL_BAG)], capture_output=True, text=True,
                         timeout=300, check=False, env={**os.environ, "SPIN_ATT_AOT": "0"})
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split() == ["True", "True"]


def test_start_is_idempotent_and_the_first_burst_joins_it(inputs: list) -> None:
    stage = TrackerStage()
    stage.start()
    thread = stage._warm_up
    stage.start()
    assert stage._warm_up is thread is not None
    first = [m for m in inputs if m[0] != "/rf/bursts" or m[1].burst_index < 1]
    assert _run(stage, first)
    assert not thread.is_alive()
    assert pickle.loads(pickle.dumps(stage))._warm_up is None  # a spawned worker starts its own


def test_finish_joins_a_warm_up_no_burst_waited_for(inputs: list) -> None:
    stage = TrackerStage()
    ephemerides = [m for m in inputs if m[0] == "/gps/ephemeris"]
    assert _run(stage, ephemerides) == []
    assert stage._warm_up is not None and not stage._warm_up.is_alive()


def test_a_failed_warm_up_is_one_cause_and_the_bursts_are_tracked(inputs: list, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken() -> None:
        raise RuntimeError("no kernels today")

    monkeypatch.setattr(tracker_module, "warm_up", broken)
    stage = TrackerStage()
    first = [m for m in inputs if m[0] != "/rf/bursts" or m[1].burst_index < 2]
    out = _run(stage, first)
    assert sum(m.status == STATUS_TRACKED for m in out) > 20
    assert [c for c in stage.causes if "warm-up" in c] == [
        "tracker: kernel warm-up failed (RuntimeError: no kernels today); the bursts load what they need"]


PRELOAD_CHECK = """
from spin_att_nodes.gnss import kernels
from spin_att_nodes.pipeline import tracker
from spin_att_nodes.pipeline.registry import preload_stages

used = ("banks_sums", "noise_code_sums", "cmul32_pairs", "block_power", "shifted_products", "srif_bit_filter", "rts_backward")
preload_stages(["tracker", "frames", "no_such_stage"])
print(all(getattr(kernels, k).signatures for k in used), tracker._load.cache_info().misses)
tracker.warm_up()  # the stage's own start() after the preload: nothing loads again
print(tracker._load.cache_info().misses, tracker._load.cache_info().hits)
"""


def test_the_preload_of_a_worker_started_ahead_loads_the_kernels_once() -> None:
    # a fresh interpreter: registry.preload_stages runs TrackerStage.preload (a worker started
    # before its stages, pipeline.pipelined.Pipelined.ahead); frames has none, the unknown name is passed over
    # on numba's JIT, whose dispatchers say what loaded (the build: tests/test_aot.py)
    run = subprocess.run([sys.executable, "-c", PRELOAD_CHECK], capture_output=True, text=True, timeout=300, check=False,
                         env={**os.environ, "SPIN_ATT_AOT": "0"})
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split() == ["True", "1", "1", "1"]


def test_a_preload_that_fails_is_passed_over_for_the_stage_to_report(monkeypatch: pytest.MonkeyPatch) -> None:
    from spin_att_nodes.pipeline.registry import preload_stages

    calls: list[str] = []

    def broken() -> None:
        calls.append("preload")
        raise RuntimeError("no kernels today")

    monkeypatch.setattr(TrackerStage, "preload", staticmethod(broken))
    preload_stages(["tracker"])  # no exception: the stage's start() reports it (test above)
    assert calls == ["preload"]
