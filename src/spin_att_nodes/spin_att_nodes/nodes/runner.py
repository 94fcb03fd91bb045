"""Run several nodes in ONE process on one executor (:func:`.base.new_executor`, own rclpy context).

Used by ``spin-att graph --in-process`` and by the tests (``tests/conftest.py``)::

    with InProcessGraph(domain_id=42) as graph:
        record = graph.add(RecordNode(context=graph.context, parameter_overrides=[...]))
        replay = graph.add(ReplayNode(context=graph.context, parameter_overrides=[...]))
        ok = graph.spin_until_done(timeout_s=60)

A node takes part in "done" when it has ``done`` (``threading.Event``) and ``exit_on_end`` true
(StageNode, replay, record with ``expect_end_from``). Messages go through the rmw as between
processes (no intra-process shortcut), so the bytes are the ones DDS delivers.
"""
from __future__ import annotations

import time
from types import TracebackType
from typing import Any, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.node import Node

from spin_att_nodes.nodes.base import SPIN_SLICE_S, new_executor, spin_for

N = TypeVar("N", bound=Node)


class InProcessGraph:
    """An rclpy context + one executor holding the nodes of one graph."""

    def __init__(self, domain_id: int | None = None, args: list[str] | None = None):
        self.context = Context()
        rclpy.init(args=args, context=self.context, domain_id=domain_id)
        self.executor = new_executor(self.context)
        self.nodes: list[Node] = []

    def __enter__(self) -> InProcessGraph:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.shutdown()

    def add(self, node: N) -> N:
        """Add ``node`` (built with ``context=graph.context``) to the executor; returns it."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def finishing_nodes(self) -> list[Any]:
        """The nodes that end by themselves (``exit_on_end``)."""
        return [n for n in self.nodes if getattr(n, "exit_on_end", False) and hasattr(n, "done")]

    def spin_until(self, predicate: Any, timeout_s: float) -> bool:
        """Spin until ``predicate()`` is true (returns True) or ``timeout_s`` passed (False)."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not self.context.ok():
                return bool(predicate())
            spin_for(self.executor, min(remaining, SPIN_SLICE_S))
        return True

    def spin_until_done(self, timeout_s: float) -> bool:
        """Spin until every finishing node is done; False on timeout."""
        nodes = self.finishing_nodes()
        return self.spin_until(lambda: all(n.done.is_set() for n in nodes), timeout_s)

    def shutdown(self) -> None:
        """Close (``close()`` if present) and destroy every node, then shut the context down."""
        for node in reversed(self.nodes):
            close = getattr(node, "close", None)
            if close is not None:
                close()
            self.executor.remove_node(node)
            node.destroy_node()
        self.nodes.clear()
        self.executor.shutdown()
        if self.context.ok():
            rclpy.shutdown(context=self.context)
