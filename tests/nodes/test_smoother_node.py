"""The attitude_smoother node in an in-process graph (replay -> attitude_smoother -> record) equals
the stage offline, byte for byte, on the bag's own message order."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")
from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.io.typestore import ros_stamp_ns, serialize
from spin_att_nodes.pipeline.attitude import AttitudeConfig, AttitudeStage
from spin_att_nodes.pipeline.smoother import SmootherConfig, SmootherStage
from spin_att_nodes.scoring.attitude import noisy_diff_phase_from_truth, read_inputs
from stage_graph import SMALL_BAG, run_stage_graph

OUTPUTS = ["/attitude/smoothed/solution", "/attitude/smoothed/quaternion", "/attitude/smoothed/angular_velocity"]


def test_node_matches_the_offline_stage(ros_graph: Any, tmp_path: Path) -> None:
    truth = read_inputs(SMALL_BAG).truth_diff_phase
    diff_phase = noisy_diff_phase_from_truth(truth, 0.002, np.random.default_rng(2))
    attitude = AttitudeStage(AttitudeConfig(seed=5))
    with BagWriter(tmp_path / "in") as writer:  # arcs, and each batch when the stage gives it, as process writes them
        for m in diff_phase:
            writer.write("/gnss/diff_phase", "spin_att_msgs/msg/DiffPhase", m, ros_stamp_ns(m))
            for o in attitude.on_message("/gnss/diff_phase", m, ros_stamp_ns(m)):
                if o.topic == "/attitude/batch":
                    writer.write(o.topic, o.typename, o.msg, ros_stamp_ns(m))
        for o in attitude.finish():
            if o.topic == "/attitude/batch":
                writer.write(o.topic, o.typename, o.msg, ros_stamp_ns(diff_phase[-1]))
    stage = SmootherStage(SmootherConfig())
    with BagReader(tmp_path / "in") as reader:
        offline = [o for topic, _, t_ns, msg in reader.messages(["/gnss/diff_phase", "/attitude/batch"])
                   for o in stage.on_message(topic, msg, t_ns)] + stage.finish()
    assert sum(o.topic == "/attitude/smoothed/solution" and o.msg.converged for o in offline) == 1

    _, recorded = run_stage_graph(ros_graph, SmootherStage, SmootherConfig, "attitude_smoother", tmp_path / "in",
                                  tmp_path / "out", OUTPUTS)
    assert len(recorded) > 300
    assert sorted(recorded) == sorted((o.topic, o.log_time_ns, serialize(o.msg, o.typename)) for o in offline)
