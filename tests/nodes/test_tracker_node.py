"""The tracker node in an in-process graph (replay -> tracker -> record) equals the stage offline."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy")
from rclpy.parameter import Parameter  # noqa: E402

from spin_att_nodes.io.bag import BagReader, BagWriter  # noqa: E402
from spin_att_nodes.io.typestore import serialize  # noqa: E402
from spin_att_nodes.nodes.base import StageNode  # noqa: E402
from spin_att_nodes.nodes.record import RecordNode  # noqa: E402
from spin_att_nodes.nodes.replay import ReplayNode  # noqa: E402
from spin_att_nodes.pipeline.tracker import STATUS_TRACKED, TrackerConfig, TrackerStage  # noqa: E402

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
INPUTS = ("/rf/bursts", "/gps/ephemeris", "/nav/receiver_state")


def _params(**values: Any) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def _input_bag(path: Path, n_bursts: int) -> list[tuple[str, str, int, Any]]:
    """The fixture's first bursts with its ephemerides and receiver states."""
    msgs = []
    with BagReader(SMALL_BAG) as reader:
        for topic, typename, t_ns, msg in reader.messages(list(INPUTS)):
            if topic == "/rf/bursts" and msg.burst_index >= n_bursts:
                continue
            msgs.append((topic, typename, t_ns, msg))
    last_burst = max(t for topic, _, t, _ in msgs if topic == "/rf/bursts")
    # keep the receiver states up to the first one after the last burst
    cut = min(t for topic, _, t, _ in msgs if topic == "/nav/receiver_state" and t > last_burst)
    msgs = [m for m in msgs if m[0] != "/nav/receiver_state" or m[2] <= cut]
    with BagWriter(path) as writer:
        for topic, typename, t_ns, msg in msgs:
            writer.write(topic, typename, msg, t_ns)
    return msgs


def test_node_matches_the_offline_stage(ros_graph: Any, tmp_path: Path) -> None:
    msgs = _input_bag(tmp_path / "in", n_bursts=3)
    stage = TrackerStage(TrackerConfig())
    offline = [o for topic, _, t_ns, msg in msgs for o in stage.on_message(topic, msg, t_ns)] + stage.finish()
    # every (burst, antenna, visible PRN) is reported; most are tracked
    assert len({(o.msg.burst_index, o.msg.antenna_id, o.msg.prn) for o in offline}) == len(offline)
    assert {o.msg.burst_index for o in offline} == {0, 1, 2}
    assert sum(o.msg.status == STATUS_TRACKED for o in offline) >= 3 * 2 * 8

    out = tmp_path / "out"
    ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), topics=["/gnss/tracks"], expect_end_from=["tracker"])))
    node = ros_graph.add(StageNode(TrackerStage, TrackerConfig, "tracker", context=ros_graph.context,
                                   parameter_overrides=_params(upstream=["replay"])))
    ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(tmp_path / "in"), topics=list(INPUTS), wait_for_subscribers=["*"])))
    assert ros_graph.spin_until_done(timeout_s=120)
    assert node.done.is_set()
    with BagReader(out) as reader:
        recorded = [(t_ns, bytes(raw)) for topic, _, t_ns, raw in reader.raw_messages(["/gnss/tracks"])]
    assert recorded == [(o.log_time_ns, serialize(o.msg, o.typename)) for o in offline]
