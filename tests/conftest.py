"""Shared test fixtures: sample bags and an in-process ROS graph with its own context.

* ``sample_bag``: a 200-message bag over every graph message type (session-wide, read only).
* ``ros_graph``: an :class:`~spin_att_nodes.nodes.runner.InProcessGraph` (own rclpy Context,
  unique ROS_DOMAIN_ID, one EventsExecutor); build nodes with ``context=ros_graph.context``,
  ``ros_graph.add(node)``, then ``ros_graph.spin_until_done(timeout_s)`` (events, no sleeps).
* ``domain_id``: a ROS_DOMAIN_ID for tests that start their own processes.

rclpy is imported only by the fixtures that need it, so core tests stay ROS-free.
"""
from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.fixture
def domain_id() -> Iterator[int]:
    """A ROS_DOMAIN_ID that no other spin_att run or test on this machine holds meanwhile."""
    from spin_att_nodes.rosenv import reserve_domain_id

    domain, lock = reserve_domain_id()
    try:
        yield domain
    finally:
        lock.close()


@pytest.fixture(scope="session")
def sample_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 200-message MCAP bag (10 topics, every graph type), compressed; do not modify."""
    from spin_att_nodes.io.samplebag import write_sample_bag

    return write_sample_bag(tmp_path_factory.mktemp("sample") / "bag", n_messages=200, seed=1)


@pytest.fixture
def ros_graph(domain_id: int) -> Iterator[Any]:
    """An in-process graph on its own rclpy context; shut down after the test."""
    from spin_att_nodes.nodes.runner import InProcessGraph

    graph = InProcessGraph(domain_id=domain_id)
    try:
        yield graph
    finally:
        graph.shutdown()
