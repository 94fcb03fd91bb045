"""The attitude node in an in-process graph (replay -> attitude -> record) equals the stage offline."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")
from spin_att_nodes.io.bag import BagWriter
from spin_att_nodes.io.typestore import ros_stamp_ns, serialize, stamp_ns
from spin_att_nodes.pipeline.attitude import AttitudeConfig, AttitudeStage
from spin_att_nodes.scoring.attitude import noisy_diff_phase_from_truth, read_inputs
from stage_graph import SMALL_BAG, run_stage_graph

OUTPUTS = ["/attitude/batch", "/attitude/quaternion", "/attitude/angular_velocity"]


def test_node_matches_the_offline_stage(ros_graph: Any, tmp_path: Path) -> None:
    truth = read_inputs(SMALL_BAG).truth_diff_phase
    diff_phase = noisy_diff_phase_from_truth(truth, 0.002, np.random.default_rng(2))
    with BagWriter(tmp_path / "in") as writer:
        for m in diff_phase:
            writer.write("/gnss/diff_phase", "spin_att_msgs/msg/DiffPhase", m, ros_stamp_ns(m))
    stage = AttitudeStage(AttitudeConfig(seed=5))
    offline = [o for m in diff_phase for o in stage.on_message("/gnss/diff_phase", m, stamp_ns(m))] + stage.finish()
    assert sum(o.topic == "/attitude/batch" and o.msg.converged for o in offline) == 2

    _, recorded = run_stage_graph(ros_graph, AttitudeStage, AttitudeConfig, "attitude", tmp_path / "in",
                                  tmp_path / "out", OUTPUTS, seed=5)
    assert sorted(recorded) == sorted((o.topic, o.log_time_ns, serialize(o.msg, o.typename)) for o in offline)
