"""The diff_phase node in an in-process graph (replay -> diff_phase -> record) equals the stage offline."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")
from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.io.typestore import serialize
from spin_att_nodes.pipeline.diff_phase import DiffPhaseConfig, DiffPhaseStage
from stage_graph import SMALL_BAG, run_stage_graph

INPUTS = ("/gnss/tracks", "/gps/ephemeris", "/nav/receiver_state")


def _input_bag(path: Path) -> list[tuple[str, str, int, Any]]:
    """Six bursts of the fixture's true tracks with noise, sigmas and an integer per track."""
    rng = np.random.default_rng(8)
    msgs = []
    with BagReader(SMALL_BAG) as reader:
        for topic, typename, t_ns, msg in reader.messages(["/truth/tracks", "/gps/ephemeris", "/nav/receiver_state"]):
            if topic == "/truth/tracks":
                if msg.burst_index >= 6:
                    continue
                n = len(msg.t_rel_s)
                msg.carrier_phase_cycles = msg.carrier_phase_cycles + rng.integers(-9, 9) + 0.01 * rng.standard_normal(n)
                msg.carrier_phase_sigma_cycles = np.full(n, 0.01)
                topic, typename = "/gnss/tracks", "spin_att_msgs/msg/SatTrack"
            msgs.append((topic, typename, t_ns, msg))
    with BagWriter(path) as writer:
        for topic, typename, t_ns, msg in msgs:
            writer.write(topic, typename, msg, t_ns)
    return msgs


def test_node_matches_the_offline_stage(ros_graph: Any, tmp_path: Path) -> None:
    msgs = _input_bag(tmp_path / "in")
    stage = DiffPhaseStage(DiffPhaseConfig())
    offline = [o for topic, _, t_ns, msg in msgs for o in stage.on_message(topic, msg, t_ns)] + stage.finish()
    assert len(offline) == 66

    node, recorded = run_stage_graph(ros_graph, DiffPhaseStage, DiffPhaseConfig, "diff_phase", tmp_path / "in",
                                     tmp_path / "out", ["/gnss/diff_phase"], replay_topics=list(INPUTS))
    assert node.done.is_set()
    assert recorded == [(o.topic, o.log_time_ns, serialize(o.msg, o.typename)) for o in offline]
