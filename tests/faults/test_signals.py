"""Signals at seeded random times, and the graph's nodes when their parent is killed.

These need real processes. ``spin-att process`` gets SIGINT or SIGTERM once, twice (the second
20 ms after the first, as an impatient Ctrl-C) or three times, at a seeded random moment of
its run: it must end with status 130 (or 0 when the run was already over), its output bag
finalized (metadata.yaml, every CRC good, every message readable) and the last line naming
it. ``spin-att graph`` killed with SIGKILL must not leave its node processes running.
"""
from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from faultlib import SCALE, Faults

from spin_att_nodes.io.bag import BagReader, check_bag
from spin_att_nodes.pipeline.process import read_run_info

SIGNAL_CASES = 4 * SCALE
RUN_LIMIT_S = 120.0


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from spin_att_nodes.cli import main; sys.exit(main())", *args]


def _env() -> dict[str, str]:
    return {**os.environ, "CI": "true", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def _finalized(out: Path, faults: Faults) -> None:
    if not (out / "metadata.yaml").is_file():
        faults.fail("unfinalized", f"{out} has no metadata.yaml")
    problems, _ = check_bag(out)
    if problems:
        faults.fail("unfinalized", f"{out}: {problems[0]}")
    with BagReader(out) as reader:
        list(reader.raw_messages())


@pytest.mark.parametrize("case", range(SIGNAL_CASES))
def test_signals_at_random_times_leave_a_finalized_output(
    case: int, crc_bag: Path, tmp_path: Path, faults: Faults
) -> None:
    rng = random.Random(case)
    sig = rng.choice((signal.SIGINT, signal.SIGINT, signal.SIGTERM))
    gaps_s = [0.02] if case % 3 == 1 else [rng.uniform(0.0, 0.3) for _ in range(case % 3)]
    out = tmp_path / "out"
    proc = subprocess.Popen(_cli("process", str(crc_bag), str(out), "--stages", "tracker"), env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20.0
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)  # the run has begun (the output bag exists) ...
    time.sleep(rng.uniform(0.0, 2.0))  # ... then somewhere in it
    for gap in [0.0, *gaps_s]:
        time.sleep(gap)
        if proc.poll() is None:
            proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=RUN_LIMIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        faults.fail("hang", f"process did not end {RUN_LIMIT_S:.0f} s after {sig.name}")
    lines = err.strip().splitlines()
    if "Traceback" in err:
        faults.fail("traceback", err)
    # 130, or killed by the signal itself when a late one lands after the run's own handlers are
    # gone (the output is finalized and reported by then; a shell shows 130/143 either way)
    assert proc.returncode in (0, 130, -signal.SIGINT, -signal.SIGTERM), err
    _finalized(out, faults)
    # a late signal may end the process after the run went through: the bag's run information
    # then says complete and not aborted (stdout's report may be lost with a SIGTERM)
    info = read_run_info(out) or {}
    went_through = bool(info.get("complete")) and not info.get("aborted")
    if proc.returncode != 0 and not went_through:
        assert str(out) in lines[-1] and "finalized and readable" in lines[-1], err
        faults.clear_error(lines[-1])
    else:
        faults.complete()


def _children_of(parent: int) -> list[int]:
    """The node processes of ``spin-att graph`` ``parent``: its children (it forks every node)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == parent:
                    found.append(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    return found


def test_graph_nodes_die_with_their_killed_parent(crc_bag: Path, tmp_path: Path, faults: Faults) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(_cli("graph", str(crc_bag), str(out), "--stages", "tracker", "--log-dir",
                                 str(tmp_path / "logs")), env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90.0
    while len(_children_of(proc.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    nodes = _children_of(proc.pid)
    assert len(nodes) >= 2, "the graph's nodes did not start"
    proc.kill()  # before replay starts: record and tracker alone would wait for it forever
    proc.wait()
    deadline = time.monotonic() + 30.0
    while _alive(nodes) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = _alive(nodes)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    if left:
        faults.fail("hang", f"{len(left)} node processes outlived their killed parent")
    if (out / "metadata.yaml").is_file():  # record got SIGINT and finalized what it had
        _finalized(out, faults)
    faults.clear_error()


def _alive(pids: list[int]) -> list[int]:
    alive = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(pid)
    return alive


def test_graph_compares_the_recorded_counts_with_the_input_bag(
    crc_bag: Path, tmp_path: Path, faults: Faults
) -> None:
    import yaml

    bag = tmp_path / "overcounted"
    shutil.copytree(crc_bag, bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    for entry in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if entry["topic_metadata"]["name"] == "/mag/field":
            entry["message_count"] += 5
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    try:
        run = subprocess.run(_cli("graph", str(bag), str(tmp_path / "out"), "--stages", "diff_phase", "--in-process"),
                             env=_env(), capture_output=True, text=True, timeout=RUN_LIMIT_S)
    except subprocess.TimeoutExpired:
        faults.fail("hang", f"graph did not end within {RUN_LIMIT_S:.0f} s")
    last = run.stderr.strip().splitlines()[-1]
    assert run.returncode == 2 and "/mag/field" in last and "--allow-partial" in last, run.stderr
    _finalized(tmp_path / "out", faults)
    faults.clear_error(last)
