"""``spin-att graph`` one OS process per node: each node is forked from the graph's process
(nodes/graph.py ``fork_node``) as its executable would run it, and the run over a bag gives
what the executables gave: exit statuses, logs, a failing node named with its log tail."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")

from spin_att_nodes.cli.process import ATTITUDE_TOPICS
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.nodes import graph
from spin_att_nodes.pipeline.causes import CauseLog
from spin_att_nodes.pipeline.process import count_batch, read_run_info

SMALL_BAG_PATH = Path(__file__).resolve().parents[2] / "bags" / "mica_small"


def _fork(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, main: object, nice: int = 0) -> tuple[graph.NodeProcess, Path]:
    monkeypatch.setattr(graph, "node_main", lambda name: main)
    log = tmp_path / "node.log"
    return graph.fork_node("some_node", ["--ros-args", "-p", "x:=1"], {"ONLY_THIS": "1"}, log, nice), log


def _report() -> int:
    print(f"argv={sys.argv} env={sorted(os.environ)} group={os.getpgid(0) == os.getpid()} "
          f"session={os.getsid(0) == os.getsid(os.getppid())} nice={os.nice(0)}")
    print("to stderr", file=sys.stderr)
    return 3


def test_a_forked_node_runs_its_main_as_its_executable_would(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    proc, log = _fork(monkeypatch, tmp_path, _report)
    assert proc.wait(30.0) == 3  # main's status is the process's
    assert proc.cpu_s is not None and proc.cpu_s >= 0.0
    text = log.read_text()
    # its own process group (a terminal's Ctrl-C reaches only the graph), in the graph's session
    assert (f"argv=['some_node', '--ros-args', '-p', 'x:=1'] env=['ONLY_THIS'] group=True session=True "
            f"nice={os.nice(0)}") in text
    assert "to stderr" in text


def test_a_forked_node_runs_at_the_niceness_it_is_given(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    proc, log = _fork(monkeypatch, tmp_path, _report, nice=3)
    assert proc.wait(30.0) == 3
    assert f"nice={min(os.nice(0) + 3, 19)}" in log.read_text()


def _raise() -> int:
    raise ValueError("broken node")


def test_a_forked_node_that_raises_exits_1_with_the_traceback_in_its_log(monkeypatch: pytest.MonkeyPatch,
                                                                        tmp_path: Path) -> None:
    proc, log = _fork(monkeypatch, tmp_path, _raise)
    assert proc.wait(30.0) == 1
    assert "Traceback" in log.read_text() and "ValueError: broken node" in log.read_text()


CRASHING_NODE = "import ctypes; from spin_att_nodes.nodes.base import run_node; run_node(lambda: ctypes.string_at(0), ['some_node'])"


def test_a_node_that_crashes_leaves_the_python_stack_on_its_stderr() -> None:
    """A segmentation fault (here: reading address 0 while the node is built) kills the process;
    what it wrote to stderr (its log under spin-att graph) says where. In a fresh interpreter: a
    fork of this test process, with the middleware's threads of earlier tests, could hang in rclpy.init."""
    run = subprocess.run([sys.executable, "-c", CRASHING_NODE], capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == -signal.SIGSEGV
    assert "Fatal Python error: Segmentation fault" in run.stderr and "string_at" in run.stderr and "<lambda>" in run.stderr


def test_a_node_killed_by_a_signal_is_reported_by_its_name() -> None:
    assert graph.exit_reason(2) == "exited with status 2"
    assert graph.exit_reason(-signal.SIGSEGV) == "was killed by SIGSEGV (Segmentation fault)"
    assert graph.exit_reason(-200) == "was killed by signal 200"


def _sleep() -> int:
    time.sleep(60)
    return 0


def test_a_forked_node_ends_on_the_graphs_ctrl_c_with_status_0(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    proc, _ = _fork(monkeypatch, tmp_path, _sleep)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)  # Ctrl-C as the graph sends it: Python's default handler
    assert proc.wait(30.0) == 0


def _graph(out: Path, domain_id: int, *extra: str, stages: tuple[str, ...] = ("--stages", "tracker")
           ) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "CI": "true", "SPIN_ATT_DOMAIN_ID": str(domain_id)}
    return subprocess.run([sys.executable, "-m", "spin_att_nodes.cli", "graph", str(SMALL_BAG_PATH), str(out),
                           *stages, "--drop-raw", *extra], env=env, capture_output=True, text=True, timeout=280)


def test_the_graph_in_processes_records_everything_and_reports_each_nodes_cpu(tmp_path: Path, domain_id: int) -> None:
    out, logs = tmp_path / "out", tmp_path / "logs"
    run = _graph(out, domain_id, "--log-dir", str(logs))
    assert run.returncode == 0, run.stderr[-3000:]
    # graph skips the interpreter's teardown (cli.EXIT_AT_ONCE): its summary is still whole on stdout
    assert f"{out}: " in run.stdout and run.stdout.splitlines()[-1].startswith("  /truth/tracks: ")
    with BagReader(out) as reader, BagReader(SMALL_BAG_PATH) as bag:
        counts, inputs = {t: n for t, (_, n) in reader.topics.items()}, bag.expected_counts
    assert counts["/gnss/tracks"] > 0
    assert {t: n for t, n in counts.items() if t != "/gnss/tracks"} == {
        t: n for t, n in inputs.items() if t not in ("/rf/bursts", "/gnss/tracks")}
    info = read_run_info(out)
    assert info is not None and info["command"] == "graph (processes)" and info["complete"]
    assert set(info["stage_cpu_s"]) == {"record", "tracker", "replay"} and min(info["stage_cpu_s"].values()) > 0
    for name in ("record", "tracker", "replay"):
        assert f"[{name}]: cpu: " in (logs / f"{name}.log").read_text()
    # the tracker (the critical path) keeps the graph's priority, the others give way to it
    nice = {name: int((logs / f"{name}.log").read_text().split("; nice ")[1].split()[0]) for name in info["stage_cpu_s"]}
    assert nice == {"tracker": os.nice(0), "record": min(os.nice(0) + graph.BACKGROUND_NICE, 19),
                    "replay": min(os.nice(0) + graph.BACKGROUND_NICE, 19)}


def test_the_graphs_own_process_gives_way_to_the_tracker_once_the_nodes_are_forked(tmp_path: Path, domain_id: int) -> None:
    """The monitoring process (the command's own) lowers its priority as the background nodes',
    after forking them at its own (the tracker's): polled from here while it runs."""
    env = {**os.environ, "CI": "true", "SPIN_ATT_DOMAIN_ID": str(domain_id)}
    proc = subprocess.Popen([sys.executable, "-m", "spin_att_nodes.cli", "graph", str(SMALL_BAG_PATH),
                             str(tmp_path / "out"), "--stages", "tracker", "--drop-raw"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen = set()
    with contextlib.suppress(ProcessLookupError):
        while proc.poll() is None:
            seen.add(os.getpriority(os.PRIO_PROCESS, proc.pid))
            time.sleep(0.02)
    _, err = proc.communicate(timeout=280)
    assert proc.returncode == 0, err[-3000:]
    assert seen <= {os.nice(0), min(os.nice(0) + graph.BACKGROUND_NICE, 19)}
    assert min(os.nice(0) + graph.BACKGROUND_NICE, 19) in seen


def test_the_converged_solutions_reported_are_the_recorded_ones(tmp_path: Path, domain_id: int) -> None:
    """The whole graph in processes: the run information's converged attitude solutions, which the
    monitor counts from its own copies (nodes/graph.py ``_Monitor``), are those of the bag."""
    out = tmp_path / "out"
    run = _graph(out, domain_id, stages=())
    assert run.returncode == 0, run.stderr[-3000:]
    converged: dict[str, int] = {}
    causes = CauseLog(lambda line: None)
    with BagReader(out) as reader:
        for topic, _, _, msg in reader.messages([t for t in reader.topics if t in ATTITUDE_TOPICS]):
            count_batch(topic, msg, converged, causes)
    info = read_run_info(out)
    assert info is not None and info["command"] == "graph (processes)" and info["complete"]
    assert converged["/attitude/batch"] > 0 and converged["/attitude/smoothed/solution"] == 1
    assert info["converged"] == converged
    assert all(line in info["causes"] for line in causes.summary())


def test_a_node_that_fails_in_its_process_is_named_with_its_log(tmp_path: Path, domain_id: int) -> None:
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"record": {"ros__parameters": {"end_timeout_s": -1.0}}}))
    out = tmp_path / "out"
    run = _graph(out, domain_id, "--params", str(params))
    assert run.returncode == 2
    assert "node record exited with status 2" in run.stderr and "end_timeout_s" in run.stderr
    assert not out.exists()


STALL = """
import sys, time
from pathlib import Path
from spin_att_nodes.nodes import graph
from spin_att_nodes.pipeline.registry import graph_specs, stages_from_file

bag, out, logs, domain = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
busy_s, waiting = float(sys.argv[5]), sys.argv[6].split(",")
graph.STALL_TIMEOUT_S = 1.0
names = ["tracker", "diff_phase"]
plan = graph.GraphPlan.make(bag, out, None, graph_specs(names), stages_from_file(None, names))

def fake_main(name):
    def main():  # replay and the tracker end at once; diff_phase works busy_s (CPU); the waiting ones wait
        t0 = time.process_time()
        while name == "diff_phase" and time.process_time() - t0 < busy_s:
            pass
        while name in waiting:
            time.sleep(0.05)  # idle, waiting for input that never comes (SIGINT ends it)
        return 0
    return main

graph.node_main = fake_main
t0 = time.monotonic()
try:
    graph.run_processes(plan, domain, logs)
except graph.GraphError as exc:
    print(f"{time.monotonic() - t0:.1f}", str(exc).splitlines()[0])
"""


@pytest.mark.parametrize(("busy_s", "waiting", "stalled", "upstream"), [
    (0.0, "diff_phase,record", "diff_phase", "replay, tracker"),
    (2.5, "diff_phase,record", "diff_phase", "replay, tracker"),
    (2.5, "record", "record", "replay, tracker, diff_phase")])
def test_a_node_idle_after_its_upstream_ended_stops_the_run_with_its_name(
        tmp_path: Path, domain_id: int, busy_s: float, waiting: str, stalled: str, upstream: str) -> None:
    """A node still waiting, idle, STALL_TIMEOUT_S after every node upstream of it exited can no
    longer get its input (lost in the middleware): the run stops with an error naming it instead
    of waiting for ever (seen once: frames never got its upstream's end markers and the graph
    waited 12 minutes). A node at work is left alone: diff_phase busy for 2.5 CPU s (the timeout
    here: 1 s) is named only once it has been idle 1 s after that; record, idle once diff_phase
    is gone, is named with its whole upstream."""
    run = subprocess.run([sys.executable, "-c", STALL, str(SMALL_BAG_PATH), str(tmp_path / "out"), str(tmp_path / "logs"),
                          str(domain_id), str(busy_s), waiting], capture_output=True, text=True, timeout=120,
                         check=False, env={**os.environ, "CI": "true"})
    assert run.returncode == 0, run.stderr[-2000:]
    took_s, line = run.stdout.strip().split(" ", 1)
    assert line.startswith(f"node {stalled} stalled: {upstream} ended ") and "idle since" in line, run.stdout
    assert 1.0 + busy_s <= float(took_s) < 30.0


@pytest.mark.parametrize("drop_raw", [True, False])
def test_record_copies_every_input_topic_from_the_bag_and_takes_the_stage_outputs(tmp_path: Path, drop_raw: bool) -> None:
    """The plan: record writes the input topics from the input bag (as ``spin-att process`` copies
    them, the same bytes at the same log times), so it takes none of replay's topics from DDS:
    replay waits for the stages alone, and record needs none of replay's log times."""
    from spin_att_nodes.pipeline.registry import graph_specs, stages_from_file

    plan = graph.GraphPlan.make(SMALL_BAG_PATH, tmp_path / "out", None, graph_specs(None), stages_from_file(None),
                                drop_raw=drop_raw)
    outputs = {t for s in plan.stages for t in s.output_topics}
    inputs = set(plan.bag_topics) - outputs - ({"/rf/bursts"} if drop_raw else set())
    assert set(plan.copied_topics()) == inputs and "/mag/field" in inputs and "/truth/attitude" in inputs
    assert ("/rf/bursts" in inputs) is not drop_raw
    assert set(plan.record_takes()) == outputs
    takers = {t: sum(t in s.input_topics for s in plan.stages) for t in plan.replayed_topics()}
    fed = sum(any(t in s.input_topics for t in takers) for s in plan.stages)
    assert plan.replay_waits_for() == [*(f"{t}={n}" for t, n in takers.items()), f"/replay/log_times={fed}"]
    record = plan.generated_params()["record"]["ros__parameters"]
    assert record["log_times_from"] == "" and set(record["copy_topics"]) == inputs
    assert set(record["topics"]) == outputs


@pytest.mark.parametrize("built", [False, True], ids=["jit", "built"])
def test_the_graphs_preload_loads_the_kernels_for_the_nodes_it_forks(built: bool) -> None:
    """registry.preload_shared (nodes/graph.py calls it before forking the nodes) calls a compiled
    kernel and imports the scipy modules the stages use, so that no forked node loads them again:
    on numba's JIT it imports numba and builds its contexts (~0.4 CPU s a node otherwise), with the
    kernels built ahead of time (spin_att_nodes.aot) it loads the build and never imports numba.
    In a fresh interpreter, where nothing has imported either yet."""
    from spin_att_nodes import aot

    if built and aot.build_status() != "current":
        pytest.skip(f"the ahead-of-time build is {aot.build_status()}")
    script = ("import sys; from spin_att_nodes.pipeline.registry import preload_shared; "
              "assert 'numba' not in sys.modules and 'scipy.linalg' not in sys.modules; preload_shared(); "
              "from spin_att_nodes import aot; "
              "print('numba' in sys.modules, aot._loaded() is not None, "
              "all(m in sys.modules for m in ('scipy.linalg', 'scipy.sparse.linalg', 'scipy.special')))")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=120,
                         env={**os.environ, aot.AOT_ENV: "1" if built else "0"})
    assert run.stdout.split() == ([str(not built), str(built), "True"])


PRELOAD_MAP = """
import inspect, os, sys
from spin_att_nodes.nodes import graph
from spin_att_nodes.pipeline.registry import graph_specs, stages_from_file

plan = graph.GraphPlan.make(sys.argv[1], sys.argv[2], None, graph_specs(None), stages_from_file(None))
assert not inspect.modulesbyfile
from spin_att_nodes.io.typestore import typestore
assert typestore.cache_info().currsize == 0  # opening a bag does not build it
from spin_att_nodes.nodes.topics import TOPIC_TYPES, ros_type
classes = [ros_type(t) for t in sorted(set(TOPIC_TYPES.values()))] + list(graph.NODE_INTERFACES)
assert not any(c._TYPE_SUPPORT for c in classes)  # the C type support: not loaded by an import
graph.preload_nodes(plan, ["record", "replay"])
files = [os.path.realpath(m.__file__) for m in list(sys.modules.values()) if getattr(m, "__file__", None)]
print(len(files) > 300, "scipy.linalg" in sys.modules, all(f in inspect.modulesbyfile for f in files),
      typestore.cache_info().currsize == 1, all(c._TYPE_SUPPORT for c in classes))
graph.preload_nodes(plan, plan.node_names)
nodes = [os.path.realpath(m.__file__) for n, m in list(sys.modules.items()) if n.startswith("spin_att_nodes.nodes.")]
logging = [f for f in nodes if "get_logger()" in open(f).read()]  # the callers of rclpy's logger
print(len(logging) >= 5, "scipy.linalg" in sys.modules, all(f in inspect.modulesbyfile for f in logging))
"""


def test_the_graphs_preload_maps_the_modules_that_rclpys_first_log_line_would_map_in_each_node(tmp_path: Path) -> None:
    """rclpy's logger reads its caller's source (inspect.getframeinfo), and a process's first
    lookup of a file not yet mapped maps every loaded module to its file; preload_nodes fills that map
    before the first fork, with the files of the node modules that call rclpy's logger, so a
    forked node's first log line does not walk the ~1000 modules again (56-64 CPU ms each).
    Record and replay, forked first, get none of the stages' shared imports (scipy.linalg: the
    stages' preload comes after their fork);
    every node gets the typestore it deserializes with, and the C type support of every topic's
    message and of every node's own parameter and type-description services (~0.1 CPU s a node)."""
    run = subprocess.run([sys.executable, "-c", PRELOAD_MAP, str(SMALL_BAG_PATH), str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split() == ["True", "False", "True", "True", "True", "True", "True", "True"]
