"""``spin-att process``: end to end on bags/mica_small, drop-raw, interruption, stage errors, the registry."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from scipy.stats import chi2

from conftest import SMALL_BAG
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.pipeline.config import ConfigError
from spin_att_nodes.pipeline.process import ProcessAborted, read_run_info, run_process
from spin_att_nodes.pipeline.registry import GRAPH, default_params_file, graph_specs, stages_from_file
from spin_att_nodes.pipeline.stage import Output

# Issue 5's figures hold for the default 60 s bag (14 batches). bags/mica_small has 10 s, so
# 2 batches: a statistic over n batches is scaled to the 99 % bound its sampling spread allows
# when the 60 s figure is met exactly. An RMS over n batches of k-component errors is a
# chi-distributed quantity: bound x sqrt(chi2.ppf(0.99, k n) / (k n)). The mean NEES of n
# batches (6 dof each) lies in [chi2.ppf(0.005, 6n), chi2.ppf(0.995, 6n)] / (6n) with 99 %,
# widened to at least issue 5's [0.5, 2.0].
ATT_RMS_DEG, RATE_RMS_DEG_S, NEES_RANGE = 0.2, 0.05, (0.5, 2.0)


def _scale(n: int, k: int) -> float:
    return float((chi2.ppf(0.99, k * n) / (k * n)) ** 0.5)


def test_small_bag_meets_the_attitude_figures_scaled_to_it(small_report: tuple[Path, dict[str, Any]]) -> None:
    _, s = small_report
    n = s["batches"]["total"]
    assert n == 2  # batches of 6 s every 4 s over 10 s
    assert s["batches"]["converged"] == n  # >= 98 % converge: with 2 batches, all
    lo = min(NEES_RANGE[0], chi2.ppf(0.005, 6 * n) / (6 * n))
    hi = max(NEES_RANGE[1], chi2.ppf(0.995, 6 * n) / (6 * n))
    assert lo <= s["nees"]["mean"] <= hi
    assert s["ambiguity"]["success_rate"] >= 0.99
    assert s["tracking"]["detection_rate"] >= 0.98  # issue 4's figures (per track: no scaling)
    assert 0.6 <= s["tracking"]["phase_nees_mean"] <= 1.6


def test_small_bag_meets_the_attitude_accuracy_figure_scaled_to_it(small_report: tuple[Path, dict[str, Any]]) -> None:
    _, s = small_report
    n = s["batches"]["total"]
    assert s["attitude_error_deg"]["rms_total"] <= ATT_RMS_DEG * _scale(n, 3)


@pytest.mark.xfail(strict=True, reason="issue 5's rate figure is not met by the pipeline: on the default bag 0.107 "
                                       "deg/s rate RMS (<= 0.05); the batch's own Cramer-Rao bound at the true state "
                                       "with the tracker's sigmas is 0.088 deg/s")
def test_small_bag_meets_the_rate_accuracy_figure_scaled_to_it(small_report: tuple[Path, dict[str, Any]]) -> None:
    _, s = small_report
    n = s["batches"]["total"]
    assert s["rate_error_deg_s"]["rms"] <= RATE_RMS_DEG_S * _scale(n, 3)


def test_output_holds_every_input_and_the_estimates(processed_small: Path) -> None:
    with BagReader(SMALL_BAG) as reader:
        inputs = {t: n for t, (_, n) in reader.topics.items()}
        raw_in = list(reader.raw_messages(["/rf/bursts", "/gps/ephemeris"]))
    with BagReader(processed_small) as reader:
        out = {t: n for t, (_, n) in reader.topics.items()}
        raw_out = list(reader.raw_messages(["/rf/bursts", "/gps/ephemeris"]))
    produced = {t for s in stages_from_file(default_params_file()) for t in s.output_topics}
    assert set(out) == set(inputs) | produced
    # every input topic copied, except those a stage produces (/tf: the frames stage redraws the
    # truth frame from /truth/attitude, with the estimates' frames)
    assert {t: out[t] for t in inputs if t not in produced} == {t: n for t, n in inputs.items() if t not in produced}
    assert set(inputs) & produced == {"/tf", "/tf_static"} and out["/tf_static"] == inputs["/tf_static"]
    assert raw_out == raw_in  # copied byte for byte, same log times
    # one track list per burst and antenna, and every strong true signal among them
    tracked: dict[tuple[int, str], set[int]] = {}
    strong: dict[tuple[int, str], set[int]] = {}
    with BagReader(processed_small) as reader:
        for topic, _, _, m in reader.messages(["/gnss/tracks", "/truth/tracks"]):
            key = (int(m.burst_index), str(m.antenna_id))
            if topic == "/gnss/tracks":
                tracked.setdefault(key, set()).add(int(m.prn))
            elif int(m.status) == 0 and m.cn0_dbhz >= 35.0:
                strong.setdefault(key, set()).add(int(m.prn))
    assert set(tracked) == {(k, a) for k in range(20) for a in ("A", "B")}
    assert all(prns <= tracked[key] for key, prns in strong.items()) and len(strong) == 40
    info = read_run_info(processed_small)
    assert info is not None and info["complete"] and info["aborted"] == ""
    assert info["flight_s"] == pytest.approx(10.0, abs=0.05)
    assert info["realtime_factor"] == pytest.approx(info["flight_s"] / info["wall_s"])
    assert 0.0 < info["startup_s"] < 600.0  # the pytest process's age at the first message
    assert info["counts"] == out


def test_seconds_since_process_start_is_the_age_of_a_fresh_process() -> None:
    import subprocess
    import sys
    import time

    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-c", "import time; time.sleep(0.3); "
                          "from spin_att_nodes.pipeline.process import seconds_since_process_start as f; print(f())"],
                         capture_output=True, text=True, check=True).stdout
    age_s = float(out)
    assert 0.29 <= age_s <= time.monotonic() - t0 + 0.01  # 10 ms: clock-tick resolution


def test_a_legacy_gps_stamp_bag_is_processed_like_its_ros_time_twin(processed_small: Path, ideal_params: Path,
                                                                    tmp_path: Path) -> None:
    # bags/mica_small_gps_stamps: the same simulation as bags/mica_small, written before the stamps
    # became ROS time; read through the conversion it gives the same output bag, every topic
    out = tmp_path / "legacy_processed"
    run_process(SMALL_BAG.parent / "mica_small_gps_stamps", out, stages_from_file(ideal_params))

    def raw(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
        got: dict[str, list[tuple[int, bytes]]] = {}
        with BagReader(bag) as reader:
            assert not reader.legacy_gps_stamps
            for topic, _, t_ns, data in reader.raw_messages():
                got.setdefault(topic, []).append((t_ns, data))
        return got

    legacy, current = raw(out), raw(processed_small)
    assert set(legacy) == set(current) and "/tf" in legacy
    for topic in current:
        assert legacy[topic] == current[topic], topic


def test_drop_raw_leaves_out_the_bursts_only(tmp_path: Path) -> None:
    result = run_process(SMALL_BAG, tmp_path / "out", [], drop_raw=True)
    with BagReader(SMALL_BAG) as reader:
        inputs = {t: n for t, (_, n) in reader.topics.items()}
    del inputs["/rf/bursts"]
    assert result.counts == inputs and result.complete


class _Fails:
    """A stage that raises on its n-th message (a bad message, as the nodes meet it)."""

    name = "fails"
    input_topics = {"/nav/receiver_state": "spin_att_msgs/msg/ReceiverState"}
    output_topics = {"/echo": "spin_att_msgs/msg/ReceiverState"}

    def __init__(self, n: int) -> None:
        self.n, self.seen = n, 0

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        self.seen += 1
        if self.seen == self.n:
            raise ValueError("bad receiver state")
        return [Output("/echo", "spin_att_msgs/msg/ReceiverState", msg, log_time_ns)]

    def finish(self) -> list[Output]:
        raise RuntimeError("cannot flush")


def test_a_stage_error_costs_the_message_and_one_line_like_the_node(tmp_path: Path) -> None:
    lines: list[str] = []
    result = run_process(SMALL_BAG, tmp_path / "out", [_Fails(3)], warn=lines.append)
    assert result.complete and result.dropped == 1
    assert result.counts["/echo"] == result.counts["/nav/receiver_state"] - 1 == 10
    assert lines == ["fails: /nav/receiver_state: message dropped: ValueError: bad receiver state",
                     "fails: finish failed: RuntimeError: cannot flush"]


def test_an_exception_leaves_a_finalized_readable_bag(tmp_path: Path) -> None:
    seen: list[int] = []

    def progress(t_ns: int, start_ns: int, end_ns: int) -> None:
        seen.append(t_ns)
        if len(seen) == 500:
            raise OSError("disk on fire")

    out = tmp_path / "out"
    with pytest.raises(ProcessAborted, match=r"OSError: disk on fire; .*out is finalized and readable with 500 "
                                             r"messages up to \d\.\d s of flight") as caught:
        run_process(SMALL_BAG, out, [], progress=progress)
    with BagReader(out) as reader:
        assert sum(n for _, n in reader.topics.values()) == 500
        assert [t for _, _, t, _ in reader.raw_messages()] == seen
    info = read_run_info(out)
    assert info is not None and not info["complete"] and info["aborted"] == "OSError: disk on fire"
    assert caught.value.result.counts == info["counts"]


def test_sigint_to_the_command_leaves_a_finalized_readable_bag(tmp_path: Path) -> None:
    out = tmp_path / "out"
    env = {**os.environ, "CI": "true"}
    proc = subprocess.Popen([sys.executable, "-m", "spin_att_nodes.cli", "process", str(SMALL_BAG), str(out),
                             "--stages", "tracker"], env=env, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    lines = []
    for line in proc.stderr:  # plain progress lines under CI=true, one per 10 % of the flight
        lines.append(line)
        if line.startswith("process: 2.0/10.0 s of flight"):
            proc.send_signal(signal.SIGINT)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=60) == 130, "".join(lines) + rest
    assert "spin-att: interrupted; " in rest and "is finalized and readable with" in rest
    with BagReader(out) as reader:
        counts = {t: n for t, (_, n) in reader.topics.items()}
    info = read_run_info(out)
    assert info is not None and info["aborted"] == "interrupted" and not info["complete"]
    assert info["counts"] == counts and 0 < counts["/rf/bursts"] < 20
    assert f"with {sum(counts.values())} messages" in rest


def test_the_shipped_parameters_build_every_stage_and_bad_ones_name_the_parameter(tmp_path: Path) -> None:
    shipped = default_params_file()
    assert shipped is not None and shipped.name == "params.yaml"
    names = [s.name for s in graph_specs()]
    assert names[:3] == ["tracker", "diff_phase", "attitude"] and names == [s.name for s in GRAPH if s.default
                                                                            and s.installed()]
    assert [s.name for s in stages_from_file(shipped)] == names
    bad = tmp_path / "bad.yaml"
    bad.write_text(json.dumps({"tracker": {"ros__parameters": {"detection_cn0_dbhz": "high"}}}))
    with pytest.raises(ConfigError, match=r"bad.yaml: tracker: parameter 'detection_cn0_dbhz' must be float"):
        stages_from_file(bad)
    with pytest.raises(ConfigError, match=r"unknown stage\(s\) trackr; the graph has tracker"):
        graph_specs(["trackr"])


@pytest.mark.parametrize(("groups", "names", "started"), [
    (["tracker"], None, ["tracker"]),
    (["tracker+mag_hci", "frames"], None, ["tracker+mag_hci", "frames"]),
    (["tracker", "mag_hci"], ["tracker", "diff_phase"], ["tracker"]),  # mag_hci not in this run
    (["tracker"], ["tracker"], []),  # every stage in a worker: run_process runs them all here
    (["tracker"], ["diff_phase", "attitude"], []),
    ([], None, []),
])
def test_process_starts_ahead_only_the_workers_the_run_will_use(groups: list[str], names: list[str] | None,
                                                                 started: list[str]) -> None:
    from spin_att_nodes.cli.process import groups_to_start

    assert groups_to_start(groups, names) == started


def test_process_forks_its_workers_before_the_bag_io_is_imported() -> None:
    """``spin-att process`` starts its workers before it imports the bag reading and writing
    (pipeline/process.py, io/bag.py, rosbags' rosbag2 package: 0.12-0.16 s), which the workers
    never use: so much earlier their one-off loading begins. In a fresh interpreter."""
    script = ("import sys; import spin_att_nodes.cli.process; "
              "print(sorted(m for m in ('spin_att_nodes.pipeline.process', 'spin_att_nodes.io.bag', 'rosbags.rosbag2') "
              "if m in sys.modules))")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert run.stdout.strip() == "[]"


def test_process_with_an_unknown_stage_is_one_line(tmp_path: Path) -> None:
    """The check that decides which workers start ahead names the unknown stage as the stages' construction would."""
    run = subprocess.run([sys.executable, "-m", "spin_att_nodes.cli", "process", str(SMALL_BAG), str(tmp_path / "out"),
                          "--stages", "trackr"], capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "spin-att: error: unknown stage(s) trackr; the graph has tracker, diff_phase, attitude, mag_hci, "
        "attitude_joint, attitude_smoother, frames"]
    assert not (tmp_path / "out").exists()
