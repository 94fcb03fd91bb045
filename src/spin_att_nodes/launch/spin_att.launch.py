"""The spin_att graph for a ROS 2 installation: replay -> tracker -> diff_phase -> attitude (-> mag_hci) -> frames -> record.

    ros2 launch spin_att_nodes spin_att.launch.py bag:=bags/mica_small output:=out/mica_small_graph

Arguments: ``bag`` (input bag, required), ``output`` (bag to create, required), ``params_file``
(default: the installed ``config/params.yaml``), ``drop_raw`` (``true``: do not record
``/rf/bursts``). The stages and their order come from ``spin_att_nodes.pipeline.registry`` and
the per-run replay/record parameters from ``spin_att_nodes.nodes.graph.GraphPlan``, exactly
as ``spin-att graph`` uses them. Replay waits until every topic of the run has its
subscribers in the ROS graph (the stages' outputs too: ``wait_for_graph``), whatever order the
nodes start in; the run ends by itself once record has finalized the bag (``/<node>/end`` markers), and the launch
shuts down when record exits.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import yaml
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchContext, LaunchDescription
from spin_att_nodes.nodes.graph import GraphPlan
from spin_att_nodes.nodes.qos import DDS_PROFILES_ENV, graph_dds_env
from spin_att_nodes.pipeline.registry import SINK, SOURCE, default_params_file, graph_specs, stages_from_file


def _nodes(context: LaunchContext) -> list[Node | SetEnvironmentVariable]:
    bag = LaunchConfiguration("bag").perform(context)
    output = LaunchConfiguration("output").perform(context)
    params = LaunchConfiguration("params_file").perform(context) or str(default_params_file() or "")
    drop_raw = LaunchConfiguration("drop_raw").perform(context).lower() == "true"
    params_file = params or None
    plan = GraphPlan.make(bag, output, params_file, graph_specs(), stages_from_file(params_file), drop_raw)
    generated = Path(tempfile.mkdtemp(prefix="spin_att_launch_")) / "graph_params.yaml"
    generated.write_text(yaml.safe_dump(plan.generated_params(), sort_keys=False))
    files = [f for f in (params_file, str(generated)) if f]
    record = Node(package="spin_att_nodes", executable=SINK, name=SINK, parameters=files, output="screen")
    stages = [Node(package="spin_att_nodes", executable=n, name=n, parameters=files, output="screen")
              for n in plan.node_names]
    replay = Node(package="spin_att_nodes", executable=SOURCE, name=SOURCE, parameters=files, output="screen")
    done = RegisterEventHandler(OnProcessExit(target_action=record, on_exit=[EmitEvent(event=Shutdown())]))
    dds = graph_dds_env(os.environ)  # 50 ms heartbeats unless the user names a profile file
    return [SetEnvironmentVariable(DDS_PROFILES_ENV, dds[DDS_PROFILES_ENV]), record, *stages, replay, done]


def generate_launch_description() -> LaunchDescription:
    """Launch arguments and the graph (built when the arguments are known)."""
    return LaunchDescription([
        DeclareLaunchArgument("bag", description="input rosbag2 bag"),
        DeclareLaunchArgument("output", description="output bag to create"),
        DeclareLaunchArgument("params_file", default_value="", description="parameter file (default: installed)"),
        DeclareLaunchArgument("drop_raw", default_value="false", description="do not record /rf/bursts"),
        OpaqueFunction(function=_nodes),
    ])
