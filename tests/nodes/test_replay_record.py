"""replay -> record: in-process (own context and executor) and as separate OS processes."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

pytest.importorskip("rclpy")
from rclpy.parameter import Parameter

from spin_att_nodes.io.bag import BagError, BagReader, BagWriter
from spin_att_nodes.io.gpstime import gps_to_ros_ns
from spin_att_nodes.io.samplebag import GPS_T0_NS, random_message, sample_messages
from spin_att_nodes.io.typestore import msg_type
from spin_att_nodes.nodes.params import NodeConfigError
from spin_att_nodes.nodes.qos import qos_for
from spin_att_nodes.nodes.record import RecordNode
from spin_att_nodes.nodes.replay import ReplayNode
from spin_att_nodes.nodes.topics import ros_type
from spin_att_nodes.rosenv import ros_env, workspace_install

EXE_DIR = workspace_install() / "spin_att_nodes" / "lib" / "spin_att_nodes"


def _params(**values: Any) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def _read(bag: Path) -> list[tuple[str, str, int, bytes]]:
    with BagReader(bag) as reader:
        return list(reader.raw_messages())


def test_in_process_round_trip_200_messages_byte_for_byte(ros_graph: Any, sample_bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    record = ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), expect_end_from=["replay"])))
    ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(sample_bag), wait_for_subscribers=["*"])))
    assert ros_graph.spin_until_done(timeout_s=60)
    original, recorded = _read(sample_bag), _read(out)
    assert len(original) == 200
    assert recorded == original  # same topics, types, log times, bytes and order
    assert sum(record.counts.values()) == 200
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (info["version"], info["storage_identifier"], info["message_count"]) == (9, "mcap", 200)
    (mcap_file,) = out.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) == 200


def test_log_times_that_are_not_header_stamps_survive(ros_graph: Any, tmp_path: Path) -> None:
    # like the simulator's bags: ephemerides logged before the data (their stamp is toe, hours
    # away), and a header-less std_msgs/Float64
    bag, out = tmp_path / "bag", tmp_path / "out"
    with BagWriter(bag) as writer:
        for i, (topic, typename, t_ns, msg) in enumerate(sample_messages(60, seed=4)):
            if topic == "/gps/ephemeris":
                msg.header.stamp.sec += 7200
                t_ns -= 1_000_000_000 + i  # before everything else, distinct times
            writer.write(topic, typename, msg, t_ns)
        float64 = msg_type("std_msgs/msg/Float64")(data=0.25)
        writer.write("/truth/line_bias", "std_msgs/msg/Float64", float64, gps_to_ros_ns(GPS_T0_NS + 5_500_000))
    ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), expect_end_from=["replay"])))
    ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(bag), wait_for_subscribers=["*"])))
    assert ros_graph.spin_until_done(timeout_s=60)
    original = _read(bag)
    assert original[0][0] == "/gps/ephemeris" and len(original) == 61
    assert _read(out) == original


def test_replay_window_topics_and_clock(ros_graph: Any, sample_bag: Path, tmp_path: Path) -> None:
    clock_ns: list[int] = []
    listener = ros_graph.add(__import__("rclpy").create_node("listener", context=ros_graph.context))
    listener.create_subscription(ros_type("rosgraph_msgs/msg/Clock"), "/clock",
                                 lambda m: clock_ns.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec),
                                 qos_for("/clock"))
    out = tmp_path / "out"
    ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), topics=["/rf/bursts", "/gps/ephemeris"], expect_end_from=["replay"])))
    replay = ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(sample_bag), topics=["/rf/bursts", "/gps/ephemeris"], start_offset_s=0.050, duration_s=0.1,
        wait_for_subscribers=["/rf/bursts", "/gps/ephemeris", "/clock"])))
    assert ros_graph.spin_until_done(timeout_s=60)
    t0 = _read(sample_bag)[0][2]
    want = [m for m in _read(sample_bag)
            if m[0] in ("/rf/bursts", "/gps/ephemeris") and t0 + 50_000_000 <= m[2] < t0 + 150_000_000]
    assert [m[2] - t0 for m in want] == [t * 1_000_000 for t in (50, 51, 60, 61, 70, 71, 80, 81, 90, 91, 100, 101,
                                                                 110, 111, 120, 121, 130, 131, 140, 141)]
    assert _read(out) == want
    assert replay.counts == {"/rf/bursts": 10, "/gps/ephemeris": 10}
    assert ros_graph.spin_until(lambda: len(clock_ns) == len(want), timeout_s=10)
    assert clock_ns == [m[2] for m in want]


def test_a_legacy_gps_stamp_bag_replays_in_ros_time(ros_graph: Any, tmp_path: Path) -> None:
    # bags/mica_small_gps_stamps: GPS-time stamps, no time base record; replay converts, so the
    # messages and /clock go out as bags/mica_small (its ROS-time twin) holds them
    bags = Path(__file__).resolve().parents[2] / "bags"
    topics = ["/mag/field", "/hci/crossings", "/gps/ephemeris"]
    clock_ns: list[int] = []
    listener = ros_graph.add(__import__("rclpy").create_node("listener", context=ros_graph.context))
    listener.create_subscription(ros_type("rosgraph_msgs/msg/Clock"), "/clock",
                                 lambda m: clock_ns.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec),
                                 qos_for("/clock"))
    out = tmp_path / "out"
    ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), topics=topics, expect_end_from=["replay"])))
    ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(bags / "mica_small_gps_stamps"), topics=topics, duration_s=2.0,
        wait_for_subscribers=[*topics, "/clock"])))
    assert ros_graph.spin_until_done(timeout_s=60)
    with BagReader(bags / "mica_small") as reader:
        want = list(reader.raw_messages(topics, reader.start_ns, reader.start_ns + 2_000_000_000))
    assert len(want) == 29 + 200 + 1
    assert _read(out) == want  # bytes (stamps converted) and log times of the ROS-time bag
    assert ros_graph.spin_until(lambda: len(clock_ns) == len({m[2] for m in want}), timeout_s=10)
    assert clock_ns == sorted({m[2] for m in want})


def test_replay_at_rate_keeps_message_spacing(ros_graph: Any, sample_bag: Path, tmp_path: Path) -> None:
    arrivals: list[int] = []
    listener = ros_graph.add(__import__("rclpy").create_node("listener", context=ros_graph.context))
    listener.create_subscription(ros_type("spin_att_msgs/msg/RfBurst"), "/rf/bursts",
                                 lambda m: arrivals.append(listener.get_clock().now().nanoseconds),
                                 qos_for("/rf/bursts"))
    start_ns = listener.get_clock().now().nanoseconds
    replay = ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(sample_bag), topics=["/rf/bursts"], rate=0.5, wait_for_subscribers=["*"])))
    assert ros_graph.spin_until_done(timeout_s=60)
    assert ros_graph.spin_until(lambda: len(arrivals) == 20, timeout_s=10)
    # bursts are 10 ms apart in the bag (190 ms first to last): at rate 0.5 the last one cannot
    # arrive before 380 ms (as fast as possible takes a few ms); delivery jitter only adds
    span_s = (arrivals[-1] - start_ns) * 1e-9
    assert 0.38 <= span_s < 0.38 + 1.5
    assert replay.failed == ""


def test_replay_waits_for_the_graphs_subscribers_of_a_topic_it_does_not_publish(ros_graph: Any, sample_bag: Path,
                                                                                 tmp_path: Path) -> None:
    """``wait_for_graph``: replay starts only once a (stage's) output topic has its subscriber, so a
    stage cannot publish before its consumer exists; here the consumer comes 0.5 s late."""
    out = tmp_path / "out"
    record = ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), expect_end_from=["replay"])))
    replay = ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(sample_bag), wait_for_subscribers=["*"], wait_for_graph=["/stage/output=1"])))
    assert not ros_graph.spin_until(lambda: bool(record.counts), timeout_s=0.5)
    assert not replay.counts and not replay.done.is_set()
    consumer = ros_graph.add(__import__("rclpy").create_node("consumer", context=ros_graph.context))
    consumer.create_subscription(ros_type("std_msgs/msg/String"), "/stage/output", lambda m: None,
                                 qos_for("/stage/output"))
    assert ros_graph.spin_until_done(timeout_s=60)
    assert not replay.failed and _read(out) == _read(sample_bag)


def test_bad_parameters_refuse_to_start(ros_graph: Any, tmp_path: Path, sample_bag: Path) -> None:
    with pytest.raises(NodeConfigError, match=r"'replay'.*parameter 'bag'.*nope"):
        ReplayNode(context=ros_graph.context, parameter_overrides=_params(bag=str(tmp_path / "nope")))
    with pytest.raises(NodeConfigError, match=r"parameter 'rate' must be >= 0"):
        ReplayNode(context=ros_graph.context, parameter_overrides=_params(bag=str(sample_bag), rate=-1.0))
    with pytest.raises(NodeConfigError, match=r"parameter 'rate': expected a number"):
        ReplayNode(context=ros_graph.context, parameter_overrides=_params(bag=str(sample_bag), rate="fast"))
    with pytest.raises(NodeConfigError, match=r"'topics': not in the bag: \['/nope'\]"):
        ReplayNode(context=ros_graph.context, parameter_overrides=_params(bag=str(sample_bag), topics=["/nope"]))
    for entry in ("/stage/output", "stage/output=1", "/stage/output=0", "/stage/output=two"):
        with pytest.raises(NodeConfigError, match=rf"parameter 'wait_for_graph': '{entry}' is not '/topic=N' with N >= 1"):
            ReplayNode(context=ros_graph.context, parameter_overrides=_params(bag=str(sample_bag), wait_for_graph=[entry]))
    with pytest.raises(NodeConfigError, match=r"'record'.*parameter 'output': .*already exists"):
        RecordNode(context=ros_graph.context, parameter_overrides=_params(output=str(sample_bag)))


# ---- separate OS processes: the executables colcon installed, real DDS between processes ----


def _proc_env(domain_id: int) -> dict[str, str]:
    env = ros_env()
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["CI"] = "true"
    return env


def _start(exe: str, params: dict[str, Any], domain_id: int, extra: tuple[str, ...] = ()) -> subprocess.Popen[str]:
    args = [str(EXE_DIR / exe), "--ros-args", *extra]
    for name, value in params.items():
        args += ["-p", f"{name}:={value}"]
    return subprocess.Popen(args, env=_proc_env(domain_id), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


class _Lines:
    """Collects a process's output lines; ``wait_for(text)`` blocks (with timeout) on an event."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._pump, args=(proc,), daemon=True)
        self._thread.start()

    def _pump(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()

    def wait_for(self, text: str, timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: any(text in line for line in self.lines), timeout=timeout_s)

    def text(self) -> str:
        self._thread.join(timeout=5)
        return "".join(self.lines)


def test_processes_round_trip_byte_for_byte(sample_bag: Path, tmp_path: Path, domain_id: int) -> None:
    out = tmp_path / "out"
    params = tmp_path / "record.yaml"  # --params-file, as a ROS user passes parameters
    params.write_text(yaml.safe_dump({"record": {"ros__parameters": {
        "output": str(out), "expect_end_from": ["replay"]}}}))
    record = _start("record", {}, domain_id, ("--params-file", str(params)))
    record_out = _Lines(record)
    replay = _start("replay", {"bag": sample_bag, "wait_for_subscribers": "['*']"}, domain_id)
    replay_out = _Lines(replay)
    try:
        assert replay.wait(timeout=60) == 0, replay_out.text()
        assert record.wait(timeout=60) == 0, record_out.text()
    finally:
        for proc in (replay, record):
            if proc.poll() is None:
                proc.kill()
    assert _read(out) == _read(sample_bag)
    assert "end of stream" in replay_out.text()


def test_replay_without_its_subscribers_exits_1_naming_the_topics(sample_bag: Path, domain_id: int) -> None:
    """Nobody subscribes: after wait_timeout_s replay logs one line naming the topics it waited
    for and exits with status 1, having published nothing (the README's parameter table)."""
    replay = _start("replay", {"bag": sample_bag, "wait_for_subscribers": "['*']", "wait_timeout_s": 0.5}, domain_id)
    lines = _Lines(replay)
    try:
        assert replay.wait(timeout=60) == 1, lines.text()
    finally:
        if replay.poll() is None:
            replay.kill()
    text = lines.text()
    assert "no subscribers after 0.5 s on [" in text and "/rf/bursts" in text, text
    assert "end of stream" not in text


def _burst_bag(path: Path, n: int) -> None:
    rng = np.random.default_rng(9)
    with BagWriter(path) as writer:
        for i in range(n):
            msg = random_message("spin_att_msgs/msg/RfBurst", rng, seq_len=2)
            msg.samples = rng.integers(-3, 4, size=300_000).astype(np.int8)
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1_400_000_000 + i, 0
            writer.write("/rf/bursts", "spin_att_msgs/msg/RfBurst", msg, (1_400_000_000 + i) * 1_000_000_000)


def test_killed_record_is_recoverable_and_sigint_finalizes(tmp_path: Path, domain_id: int) -> None:
    bag = tmp_path / "bursts"
    _burst_bag(bag, 26)  # ~8 MB of samples: ~1 MiB chunks of 4 bursts, the last 2 in an open chunk
    killed, interrupted = tmp_path / "killed", tmp_path / "interrupted"
    # nothing ever sends /never/end: both recorders keep running until signalled
    recorders = [_start("record", {"output": p, "expect_end_from": "[never]", "topics": "[/rf/bursts]"}, domain_id)
                 for p in (killed, interrupted)]
    outputs = [_Lines(p) for p in recorders]
    try:
        for lines in outputs:
            assert lines.wait_for("recording /rf/bursts", timeout_s=30), lines.text()
        replay = _start("replay", {"bag": bag, "wait_for_subscribers": "['*']", "min_subscribers": 2}, domain_id)
        assert replay.wait(timeout=60) == 0  # exits once both recorders acknowledged every burst
        recorders[0].send_signal(signal.SIGKILL)
        recorders[1].send_signal(signal.SIGINT)
        assert recorders[0].wait(timeout=30) == -signal.SIGKILL
        assert recorders[1].wait(timeout=30) == 0, outputs[1].text()
    finally:
        for proc in recorders:
            if proc.poll() is None:
                proc.kill()
    original = _read(bag)
    assert _read(interrupted) == original  # SIGINT: finalized, nothing lost

    with pytest.raises(BagError, match=r"killed: not a finalized bag: metadata.yaml is missing.*spin-att recover"):
        _read(killed)
    result = subprocess.run([sys.executable, "-m", "spin_att_nodes.cli", "recover", str(killed)],
                            capture_output=True, text=True, timeout=60, env={**os.environ, "CI": "true"})
    assert result.returncode == 0, result.stderr
    recovered = _read(tmp_path / "killed_recovered")
    # every complete chunk survives: a prefix of what was recorded, and at least one chunk of it
    assert 0 < len(recovered) < len(original)
    assert recovered == original[: len(recovered)]
    assert f"{len(recovered)} messages recovered" in result.stdout


def test_record_copies_topics_from_a_bag_byte_for_byte(ros_graph: Any, sample_bag: Path, tmp_path: Path) -> None:
    """copy_topics come from copy_from (same bytes, log times, per-topic order), the rest through DDS."""
    out = tmp_path / "out"
    original = _read(sample_bag)
    topics = sorted({t for t, _, _, _ in original})
    copied, replayed = topics[:1], topics[1:]
    record = ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), expect_end_from=["replay"], topics=replayed, copy_from=str(sample_bag),
        copy_topics=copied)))
    ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(sample_bag), topics=replayed, wait_for_subscribers=["*"])))
    assert ros_graph.spin_until_done(timeout_s=60)
    recorded = _read(out)
    assert sorted(recorded) == sorted(original)  # every message once, same bytes and log times
    for topic in topics:  # each topic in its own order
        assert [m for m in recorded if m[0] == topic] == [m for m in original if m[0] == topic]
    assert record.counts == {t: sum(m[0] == t for m in original) for t in topics}


@pytest.mark.parametrize("copy_from, topic, expected", [
    ("missing_bag", None, "parameter 'copy_from'"),
    (None, "/not/there", "parameter 'copy_topics': not in"),
])
def test_record_refuses_a_copy_it_cannot_make(ros_graph: Any, sample_bag: Path, tmp_path: Path,
                                              copy_from: str | None, topic: str | None, expected: str) -> None:
    source = str(tmp_path / copy_from) if copy_from else str(sample_bag)
    with pytest.raises(NodeConfigError, match=expected):
        RecordNode(context=ros_graph.context, parameter_overrides=_params(
            output=str(tmp_path / "out"), copy_from=source, copy_topics=[topic or "/gps/ephemeris"]))
    assert not (tmp_path / "out").exists()  # refused before any output was created


def test_record_finalizes_a_bag_an_end_marker_says_is_short_and_fails(ros_graph: Any, tmp_path: Path) -> None:
    """Messages an end marker announced that never came: record finalizes what it has after
    end_timeout_s and fails (run_node: exit status 1; the graph reports it), never a silent success."""
    import rclpy

    from spin_att_nodes.io.samplebag import random_message
    from spin_att_nodes.io.typestore import serialize
    from spin_att_nodes.nodes.end_of_stream import publish_end
    from spin_att_nodes.nodes.topics import END_TYPE, end_topic

    out = tmp_path / "out"
    record = ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), topics=["/mag/field"], expect_end_from=["fake"], end_timeout_s=0.3)))
    fake = ros_graph.add(rclpy.create_node("fake", context=ros_graph.context))
    data = fake.create_publisher(ros_type("sensor_msgs/msg/MagneticField"), "/mag/field", qos_for("/mag/field"))
    end = fake.create_publisher(ros_type(END_TYPE), end_topic("fake"), qos_for(end_topic("fake")))
    assert ros_graph.spin_until(lambda: data.get_subscription_count() >= 1 and end.get_subscription_count() >= 1,
                                timeout_s=30)
    data.publish(serialize(random_message("sensor_msgs/msg/MagneticField", np.random.default_rng(4)),
                           "sensor_msgs/msg/MagneticField"))
    publish_end(fake, end, {"/mag/field": 2}, 0)
    assert ros_graph.spin_until(record.done.is_set, timeout_s=30)
    assert record.failed == "messages missing: {'/mag/field': 1}"
    assert [t for t, _, _, _ in _read(out)] == ["/mag/field"]  # finalized, with what came
