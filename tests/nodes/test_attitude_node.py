"""The attitude node in an in-process graph (replay -> attitude -> record) equals the stage offline."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")
from rclpy.parameter import Parameter  # noqa: E402

from spin_att_nodes.io.bag import BagReader, BagWriter  # noqa: E402
from spin_att_nodes.io.typestore import serialize, stamp_ns  # noqa: E402
from spin_att_nodes.nodes.base import StageNode  # noqa: E402
from spin_att_nodes.nodes.record import RecordNode  # noqa: E402
from spin_att_nodes.nodes.replay import ReplayNode  # noqa: E402
from spin_att_nodes.pipeline.attitude import AttitudeConfig, AttitudeStage  # noqa: E402
from spin_att_nodes.scoring.attitude import noisy_diff_phase_from_truth, read_inputs  # noqa: E402

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
OUTPUTS = ["/attitude/batch", "/attitude/quaternion", "/attitude/angular_velocity"]


def _params(**values: Any) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def test_node_matches_the_offline_stage(ros_graph: Any, tmp_path: Path) -> None:
    truth = read_inputs(SMALL_BAG).truth_diff_phase
    diff_phase = noisy_diff_phase_from_truth(truth, 0.002, np.random.default_rng(2))
    with BagWriter(tmp_path / "in") as writer:
        for m in diff_phase:
            writer.write("/gnss/diff_phase", "spin_att_msgs/msg/DiffPhase", m, stamp_ns(m))
    stage = AttitudeStage(AttitudeConfig(seed=5))
    offline = [o for m in diff_phase for o in stage.on_message("/gnss/diff_phase", m, stamp_ns(m))] + stage.finish()
    assert sum(o.topic == "/attitude/batch" and o.msg.converged for o in offline) == 2

    out = tmp_path / "out"
    ros_graph.add(RecordNode(context=ros_graph.context, parameter_overrides=_params(
        output=str(out), topics=OUTPUTS, expect_end_from=["attitude"])))
    ros_graph.add(StageNode(AttitudeStage, AttitudeConfig, "attitude", context=ros_graph.context,
                            parameter_overrides=_params(upstream=["replay"], seed=5)))
    ros_graph.add(ReplayNode(context=ros_graph.context, parameter_overrides=_params(
        bag=str(tmp_path / "in"), wait_for_subscribers=["*"])))
    assert ros_graph.spin_until_done(timeout_s=120)
    with BagReader(out) as reader:
        recorded = sorted((topic, t_ns, bytes(raw)) for topic, _, t_ns, raw in reader.raw_messages(OUTPUTS))
    assert recorded == sorted((o.topic, o.log_time_ns, serialize(o.msg, o.typename)) for o in offline)
