"""The end-of-stream bookkeeping (nodes/end_of_stream.py ``EndTracker``): complete once every
upstream marker arrived and every announced message was received; never without upstream."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("rclpy")

from spin_att_nodes.nodes.end_of_stream import EndTracker


def _marker(node: str, **counts: int) -> SimpleNamespace:
    return SimpleNamespace(node=node, topics=[f"/{t}" for t in counts], counts=list(counts.values()))


def test_complete_needs_every_marker_and_every_announced_message() -> None:
    tracker = EndTracker(["replay", "tracker"], topics=["/a", "/b"])
    tracker.count("/a")
    assert not tracker.markers_in() and not tracker.complete()
    tracker.marker(_marker("replay", a=2, c=7))  # /c is not an input here: not waited for
    assert not tracker.markers_in() and not tracker.complete()
    tracker.marker(_marker("tracker", b=1))
    assert tracker.markers_in() and tracker.missing() == {"/a": 1, "/b": 1} and not tracker.complete()
    tracker.count("/a")
    tracker.count("/b")
    assert tracker.complete() and tracker.missing() == {}
    tracker.marker(_marker("tracker", b=2))  # a later marker counts again
    assert tracker.markers_in() and tracker.missing() == {"/b": 1}


def test_without_upstream_the_input_never_ends() -> None:
    tracker = EndTracker([], topics=None)
    tracker.marker(_marker("someone", a=0))
    assert not tracker.markers_in() and not tracker.complete()
