"""The graph's floor (``nodes/graph_floor.py``, ``make bench``'s ``graph_floor``): the stages'
calls recorded in one process are what ``spin-att process`` writes, every floor process takes
every message it is owed, and a process whose consumers never come is named.

The floor runs go through the module's command (a fresh process): it forks, which this pytest
process, with the participants of other tests' graphs behind it, may not."""
from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.nodes import graph_floor
from spin_att_nodes.pipeline.process import run_process
from spin_att_nodes.pipeline.registry import default_params_file, stages_from_file

SMALL_BAG_PATH = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
STAGES = ["tracker", "diff_phase", "attitude"]
"""A subset that keeps the test short: the tracker, its consumer and a batch stage."""


def _floor(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "spin_att_nodes.nodes.graph_floor", str(SMALL_BAG_PATH), *args],
                          capture_output=True, text=True, timeout=240)


@pytest.fixture(scope="module")
def processed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, int]:
    """Message counts per topic of ``spin-att process`` (one process) over the small bag."""
    out = tmp_path_factory.mktemp("floor") / "processed"
    run_process(SMALL_BAG_PATH, out, stages_from_file(default_params_file(), STAGES), drop_raw=True)
    with BagReader(out) as reader:
        return {topic: n for topic, (_, n) in reader.topics.items()}


def test_the_recorded_calls_return_what_process_writes(processed: dict[str, int]) -> None:
    stages = stages_from_file(default_params_file(), STAGES)
    calls = graph_floor.record_calls(SMALL_BAG_PATH, stages)
    outputs: dict[str, int] = {}
    for name in STAGES:
        assert sum(c.cpu_s for c in calls[name]) > 0.0
        assert calls[name][-1].topic is None  # the finish comes last
        for call in calls[name]:
            for out in call.outputs:
                outputs[out.topic] = outputs.get(out.topic, 0) + 1
    produced = {t for s in stages for t in s.output_topics}
    assert outputs == {t: n for t, n in processed.items() if t in produced}
    with BagReader(SMALL_BAG_PATH) as reader:
        bursts = reader.topics["/rf/bursts"][1]
    assert sum(c.topic == "/rf/bursts" for c in calls["tracker"]) == bursts  # one call per message taken


@pytest.mark.parametrize("bare", [False, True])
def test_every_floor_process_takes_every_message_it_is_owed(processed: dict[str, int], tmp_path: Path, bare: bool) -> None:
    run = _floor("--stages", ",".join(STAGES), "--json", str(tmp_path / "floor.json"), *(["--bare"] if bare else []))
    assert run.returncode == 0, run.stderr
    result = json.loads((tmp_path / "floor.json").read_text())
    with BagReader(SMALL_BAG_PATH) as reader:
        bag = {topic: n for topic, (_, n) in reader.topics.items()}
    taken = result["taken"]
    assert taken["tracker"] == {t: bag[t] for t in ("/rf/bursts", "/gps/ephemeris", "/nav/receiver_state")}
    assert taken["diff_phase"] == {"/gnss/tracks": processed["/gnss/tracks"], "/gps/ephemeris": bag["/gps/ephemeris"],
                                   "/nav/receiver_state": bag["/nav/receiver_state"]}
    assert taken["attitude"] == {"/gnss/diff_phase": processed["/gnss/diff_phase"]}
    recorded = {t: n for t, n in processed.items() if t.startswith(("/gnss/", "/attitude/"))}
    assert taken["record"] == recorded  # the stage outputs; the input topics are copied from the bag
    assert result["deliveries"] == sum(sum(t.values()) for t in taken.values())
    for name in STAGES:  # each stand-in spent at least its stage's CPU (none in a bare run)
        assert result["node_cpu_s"][name] >= result["stage_cpu_s"][name]
        assert (result["stage_cpu_s"][name] == 0.0) if bare else (result["stage_cpu_s"][name] > 0.0)
    assert 0.0 < result["imports_s"] < result["total_s"] == pytest.approx(result["imports_s"] + result["after_fork_s"])
    assert result["after_fork_s"] == max(result["done_s"].values())
    # the codecs' share: none in a bare run; else some, and less than the stand-ins' CPU beyond their stages'
    extra_s = sum(result["node_cpu_s"][n] - result["stage_cpu_s"][n] for n in STAGES)
    assert (result["codec_cpu_s"] == 0.0) if bare else (0.0 < result["codec_cpu_s"] < extra_s)
    assert "graph floor: " in run.stdout


def test_a_process_whose_consumers_never_come_is_named() -> None:
    run = _floor("--stages", "tracker", "--leave-out", "record", "--wait-timeout-s", "2")
    assert run.returncode == 1
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr  # one line: the process, and what it waited for
    assert lines[0].startswith("graph_floor: tracker exited with status 1: ")
    assert "subscribers (matched of needed) after 2.0 s: {'/gnss/tracks': '1 of 2'}" in lines[0]


def test_a_bag_that_is_not_there_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert graph_floor.main([str(tmp_path / "missing")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("graph_floor: ") and str(tmp_path / "missing") in err and "\n" not in err


def test_it_will_not_fork_from_a_process_with_more_threads() -> None:
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    try:
        with pytest.raises(graph_floor.FloorError, match=r"threads .* run it in a fresh process"):
            graph_floor.run_floor(SMALL_BAG_PATH, stages=["tracker"])
    finally:
        stop.set()
        thread.join()
