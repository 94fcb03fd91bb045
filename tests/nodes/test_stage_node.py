"""StageNode: parameters from a frozen config, raw CDR in/out, bad messages, end of stream."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")
from rclpy.parameter import Parameter

from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.io.samplebag import sample_messages
from spin_att_nodes.io.typestore import msg_type, ros_header
from spin_att_nodes.nodes.base import StageNode
from spin_att_nodes.nodes.params import NodeConfigError
from spin_att_nodes.nodes.record import RecordNode
from spin_att_nodes.nodes.replay import ReplayNode
from spin_att_nodes.pipeline.causes import CAUSE_PREFIX
from spin_att_nodes.pipeline.stage import Output

SCALED = "/test/scaled"
SUMMARY = "/test/summary"
VEC = "geometry_msgs/msg/Vector3Stamped"


@dataclass(frozen=True)
class ScaleConfig:
    gain: float = field(default=2.0, metadata={"description": "output = gain * magnetic field"})
    reject_above_t: float | None = None
    frame_ids: tuple[str, ...] = ("body",)
    verbose: bool = False

    def __post_init__(self) -> None:
        if not self.gain > 0:
            raise ValueError(f"gain must be > 0, got {self.gain}")


class ScaleStage:
    """Scales /mag/field; raises on fields above ``reject_above_t``; finish() sends the count."""

    name = "scale"
    input_topics = {"/mag/field": "sensor_msgs/msg/MagneticField"}
    output_topics = {SCALED: VEC, SUMMARY: VEC}

    def __init__(self, config: ScaleConfig) -> None:
        self.config = config
        self.seen = 0
        self.last_ns = 0
        self.log_times: list[int] = []

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        f = msg.magnetic_field
        if self.config.reject_above_t is not None and f.x > self.config.reject_above_t:
            raise ValueError("field too large")
        self.seen += 1
        self.last_ns = log_time_ns
        self.log_times.append(log_time_ns)
        v = msg_type("geometry_msgs/msg/Vector3")(x=self.config.gain * f.x, y=self.config.gain * f.y,
                                                  z=self.config.gain * f.z)
        return [Output(SCALED, VEC, msg_type(VEC)(header=msg.header, vector=v), log_time_ns)]

    def finish(self) -> list[Output]:
        v = msg_type("geometry_msgs/msg/Vector3")(x=float(self.seen), y=0.0, z=0.0)
        return [Output(SUMMARY, VEC, msg_type(VEC)(header=ros_header(self.last_ns, "body"), vector=v), self.last_ns)]


def _params(**values: Any) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def _run_graph(ros_graph: Any, sample_bag: Path, out: Path, **stage_params: Any) -> StageNode:
    record = ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), topics=[SCALED, SUMMARY], expect_end_from=["scale"])))
    node = ros_graph.add(StageNode(ScaleStage, ScaleConfig, "scale", context=ros_graph.context,
                                   parameter_overrides=_params(**stage_params)))
    # the test topics are not in the contract: record finds them by discovery; start replay after
    assert ros_graph.spin_until(lambda: record.subscribed == [SCALED, SUMMARY], timeout_s=30)
    ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(sample_bag), topics=["/mag/field"], wait_for_subscribers=["*"])))
    assert ros_graph.spin_until_done(timeout_s=60)
    return node


def _fields(bag: Path, topic: str) -> list[tuple[int, float, float, float]]:
    with BagReader(bag) as reader:
        out = []
        for _, _, t_ns, msg in reader.messages([topic]):
            f = getattr(msg, "magnetic_field", None) or msg.vector
            out.append((t_ns, f.x, f.y, f.z))
        return out


def test_stage_node_scales_and_finishes(ros_graph: Any, sample_bag: Path, tmp_path: Path) -> None:
    node = _run_graph(ros_graph, sample_bag, tmp_path / "out", gain=3)  # an integer for a float field
    assert node.config == ScaleConfig(gain=3.0)
    assert node.get_parameter("upstream").value == ["replay"]  # derived from /mag/field
    inputs = _fields(sample_bag, "/mag/field")
    assert len(inputs) == 20
    got = _fields(tmp_path / "out", SCALED)
    assert got == [(t, 3.0 * x, 3.0 * y, 3.0 * z) for t, x, y, z in inputs]
    (summary,) = _fields(tmp_path / "out", SUMMARY)
    assert summary == (inputs[-1][0], 20.0, 0.0, 0.0)
    assert node.published == {SCALED: 20, SUMMARY: 1}


def test_stage_gets_the_bag_log_times(ros_graph: Any, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    with BagWriter(bag) as writer:
        for topic, typename, t_ns, msg in sample_messages(100, seed=8):
            if topic == "/mag/field":
                msg.header.stamp.sec -= 3600  # stamps an hour before the log times
            writer.write(topic, typename, msg, t_ns)
    node = _run_graph(ros_graph, bag, tmp_path / "out")
    with BagReader(bag) as reader:
        want = [t_ns for _, _, t_ns, _ in reader.raw_messages(["/mag/field"])]
    assert len(want) == 10
    assert node.stage.log_times == want  # as `spin-att process` would pass them


def test_bad_messages_cost_one_log_line_per_cause_and_a_count(
    ros_graph: Any, sample_bag: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    inputs = _fields(sample_bag, "/mag/field")
    threshold = float(np.median([x for _, x, _, _ in inputs]))
    node = _run_graph(ros_graph, sample_bag, tmp_path / "out", reject_above_t=threshold)
    kept = [(t, 2.0 * x, 2.0 * y, 2.0 * z) for t, x, y, z in inputs if x <= threshold]
    assert 0 < len(kept) < 20
    assert _fields(tmp_path / "out", SCALED) == kept
    assert _fields(tmp_path / "out", SUMMARY)[0][1] == float(len(kept))  # finished after the errors
    assert node.done.is_set()
    dropped = [line for line in capfd.readouterr().err.splitlines() if "message dropped" in line]
    first = [line for line in dropped if CAUSE_PREFIX not in line]
    summary = [line for line in dropped if CAUSE_PREFIX in line]
    assert len(first) == 1 and "/mag/field: message dropped: ValueError: field too large" in first[0]
    assert len(summary) == 1 and f"{CAUSE_PREFIX}{20 - len(kept)} x /mag/field: message dropped" in summary[0]


def test_parameters_declared_with_descriptions(ros_graph: Any) -> None:
    node = StageNode(ScaleStage, ScaleConfig, "scale", context=ros_graph.context,
                     parameter_overrides=_params(frame_ids=["a", "b"], verbose=True, upstream=["x", "y"]))
    try:
        assert node.config == ScaleConfig(frame_ids=("a", "b"), verbose=True)
        assert node.describe_parameter("gain").description == "output = gain * magnetic field"
        assert node.get_parameter("reject_above_t").value is None
        assert node.get_parameter("upstream").value == ["x", "y"]
        assert node.get_parameter("exit_on_end").value is True
        result = node.set_parameters([Parameter("gain", value=5.0)])[0]
        assert not result.successful and "start-up" in result.reason
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    ("overrides", "pattern"),
    [
        ({"gain": -1.0}, r"node 'scale': gain must be > 0, got -1.0"),
        ({"gain": "big"}, r"node 'scale': parameter 'gain': expected a number, got 'big'"),
        ({"verbose": 1}, r"node 'scale': parameter 'verbose': expected true/false"),
        ({"frame_ids": "body"}, r"node 'scale': parameter 'frame_ids': expected a list"),
    ],
)
def test_bad_config_refuses_to_start(ros_graph: Any, overrides: dict[str, Any], pattern: str) -> None:
    with pytest.raises(NodeConfigError, match=pattern):
        StageNode(ScaleStage, ScaleConfig, "scale", context=ros_graph.context, parameter_overrides=_params(**overrides))



class WarmStage(ScaleStage):
    """A ScaleStage with the optional ``start()`` warm-up hook."""

    def __init__(self, config: ScaleConfig) -> None:
        super().__init__(config)
        self.started = 0

    def start(self) -> None:
        self.started += 1


def test_a_stage_s_optional_start_is_called_once_at_construction(ros_graph: Any) -> None:
    node = ros_graph.add(StageNode(WarmStage, ScaleConfig, "warm", context=ros_graph.context))
    assert isinstance(node.stage, WarmStage) and node.stage.started == 1 and node.stage.seen == 0
    plain = ros_graph.add(StageNode(ScaleStage, ScaleConfig, "plain", context=ros_graph.context))
    assert not hasattr(plain.stage, "start")  # a stage without the hook is built as before


def test_the_first_message_on_an_output_waits_until_its_subscribers_matched(ros_graph: Any) -> None:
    """wait_for_subscribers: a volatile topic's message reaches only the readers matched when it is
    sent, so the first one waits for them (here a subscriber that comes 0.3 s late) and is not lost."""
    import threading

    import rclpy

    from spin_att_nodes.nodes.qos import qos_for
    from spin_att_nodes.nodes.topics import ros_type

    node = ros_graph.add(StageNode(ScaleStage, ScaleConfig, "scale", context=ros_graph.context,
                                   parameter_overrides=_params(wait_for_subscribers=[f"{SCALED}=1"])))
    v = msg_type("geometry_msgs/msg/Vector3")(x=1.0, y=2.0, z=3.0)
    out = Output(SCALED, VEC, msg_type(VEC)(header=ros_header(5, "body"), vector=v), 5)
    sender = threading.Thread(target=node.publish, args=([out],))
    sender.start()
    sender.join(timeout=0.3)
    assert sender.is_alive() and node.published[SCALED] == 0  # nobody subscribed yet: it waits
    got: list[Any] = []
    listener = ros_graph.add(rclpy.create_node("listener", context=ros_graph.context))
    listener.create_subscription(ros_type(VEC), SCALED, got.append, qos_for(SCALED))
    assert ros_graph.spin_until(lambda: not sender.is_alive() and len(got) == 1, timeout_s=30)
    assert node.published[SCALED] == 1 and got[0].vector.z == 3.0


def test_an_output_whose_subscribers_never_match_is_one_error_line_and_goes_out(ros_graph: Any) -> None:
    errors: list[str] = []
    node = ros_graph.add(StageNode(ScaleStage, ScaleConfig, "scale", context=ros_graph.context,
                                   parameter_overrides=_params(wait_for_subscribers=[f"{SCALED}=2"],
                                                               wait_timeout_s=0.2)))
    node.get_logger().error = errors.append  # type: ignore[method-assign]
    v = msg_type("geometry_msgs/msg/Vector3")(x=1.0, y=2.0, z=3.0)
    node.publish([Output(SCALED, VEC, msg_type(VEC)(header=ros_header(5, "body"), vector=v), 5)] * 2)
    assert node.published[SCALED] == 2
    assert errors == [f"{SCALED}: 0 of 2 subscribers matched after 0.2 s; publishing to those"]


@pytest.mark.parametrize("entry", ["/test/scaled", "test/scaled=1", "/test/scaled=0"])
def test_a_bad_subscriber_wait_refuses_to_start(ros_graph: Any, entry: str) -> None:
    with pytest.raises(NodeConfigError, match=rf"'scale': parameter 'wait_for_subscribers': '{entry}' is not "
                                              r"'/topic=N' with N >= 1"):
        StageNode(ScaleStage, ScaleConfig, "scale", context=ros_graph.context,
                  parameter_overrides=_params(wait_for_subscribers=[entry]))


def _announce_more_than_sent(ros_graph: Any, sent: int, announced: int) -> None:
    """A fake upstream node 'fake': ``sent`` /mag/field messages, then an end marker announcing ``announced``."""
    import rclpy

    from spin_att_nodes.io.samplebag import random_message
    from spin_att_nodes.io.typestore import serialize
    from spin_att_nodes.nodes.end_of_stream import publish_end
    from spin_att_nodes.nodes.qos import qos_for
    from spin_att_nodes.nodes.topics import END_TYPE, end_topic, ros_type

    fake = ros_graph.add(rclpy.create_node("fake", context=ros_graph.context))
    data = fake.create_publisher(ros_type("sensor_msgs/msg/MagneticField"), "/mag/field", qos_for("/mag/field"))
    end = fake.create_publisher(ros_type(END_TYPE), end_topic("fake"), qos_for(end_topic("fake")))
    assert ros_graph.spin_until(lambda: data.get_subscription_count() >= 1 and end.get_subscription_count() >= 1,
                                timeout_s=30)
    rng = np.random.default_rng(3)
    for _ in range(sent):
        data.publish(serialize(random_message("sensor_msgs/msg/MagneticField", rng), "sensor_msgs/msg/MagneticField"))
    publish_end(fake, end, {"/mag/field": announced}, 0)


def test_a_stage_node_whose_announced_input_never_comes_fails_the_run(ros_graph: Any) -> None:
    """Announced by the upstream end marker and never arrived: after end_timeout_s the stage
    finishes on what came, and the node fails (run_node: exit status 1), never a silent success."""
    node = ros_graph.add(StageNode(ScaleStage, ScaleConfig, "scale", context=ros_graph.context,
                                   parameter_overrides=_params(upstream=["fake"], end_timeout_s=0.3)))
    _announce_more_than_sent(ros_graph, sent=2, announced=3)
    assert ros_graph.spin_until(node.done.is_set, timeout_s=30)
    assert node.stage.seen == 2 and node.failed == "input messages missing: {'/mag/field': 1}"
