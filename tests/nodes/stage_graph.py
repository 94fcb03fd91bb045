"""Shared harness of the node-level tests: replay -> one StageNode -> record, in process."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from rclpy.parameter import Parameter

from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.nodes.base import StageNode
from spin_att_nodes.nodes.record import RecordNode
from spin_att_nodes.nodes.replay import ReplayNode

SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"


def params(**values: Any) -> list[Parameter]:
    """ROS parameter overrides from keyword arguments."""
    return [Parameter(k, value=v) for k, v in values.items()]


def run_stage_graph(
    ros_graph: Any,
    stage_cls: type,
    config_cls: type,
    name: str,
    in_bag: Path,
    out_bag: Path,
    outputs: list[str],
    replay_topics: list[str] | None = None,
    **node_params: Any,
) -> tuple[StageNode, list[tuple[str, int, bytes]]]:
    """Replay ``in_bag`` through the stage node ``name`` and record ``outputs`` to ``out_bag``.

    Returns the node and the recorded ``(topic, log_time_ns, cdr_bytes)`` in bag order.
    """
    ctx = ros_graph.context
    ros_graph.add(RecordNode(context=ctx, parameter_overrides=params(
        output=str(out_bag), topics=outputs, expect_end_from=[name])))
    node = ros_graph.add(StageNode(stage_cls, config_cls, name, context=ctx,
                                   parameter_overrides=params(upstream=["replay"], **node_params)))
    replay = {"bag": str(in_bag), "wait_for_subscribers": ["*"]}
    if replay_topics is not None:
        replay["topics"] = replay_topics
    ros_graph.add(ReplayNode(context=ctx, parameter_overrides=params(**replay)))
    assert ros_graph.spin_until_done(timeout_s=120)
    with BagReader(out_bag) as reader:
        recorded = [(topic, t_ns, bytes(raw)) for topic, _, t_ns, raw in reader.raw_messages(outputs)]
    return node, recorded
