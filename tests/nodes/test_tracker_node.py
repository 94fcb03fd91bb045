"""The tracker node in an in-process graph (replay -> tracker -> record) equals the stage offline."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy")
from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.io.typestore import serialize
from spin_att_nodes.pipeline.tracker import STATUS_TRACKED, TrackerConfig, TrackerStage
from stage_graph import SMALL_BAG, run_stage_graph

INPUTS = ("/rf/bursts", "/gps/ephemeris", "/nav/receiver_state")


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

    node, recorded = run_stage_graph(ros_graph, TrackerStage, TrackerConfig, "tracker", tmp_path / "in",
                                     tmp_path / "out", ["/gnss/tracks"], replay_topics=list(INPUTS))
    assert node.done.is_set()
    assert recorded == [(o.topic, o.log_time_ns, serialize(o.msg, o.typename)) for o in offline]
