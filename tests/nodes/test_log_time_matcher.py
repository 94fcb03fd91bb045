"""LogTimeMatcher: pairing replayed messages with announced log times, whatever the arrival order."""
from __future__ import annotations

import pytest

pytest.importorskip("rclpy")
from spin_att_nodes.nodes.log_time_matching import LogTimeMatcher


def test_data_before_topic_list_is_held_then_paired_in_order() -> None:
    m = LogTimeMatcher()
    assert m.data("/a", "a0") == []
    assert m.data("/out", "o0") == []
    assert m.log_time("/a", 10) == []
    assert m.topics(["/a", "/b"]) == [("/a", "a0", 10), ("/out", "o0", None)]


def test_log_time_before_or_after_data() -> None:
    m = LogTimeMatcher()
    m.topics(["/a", "/b"])
    assert m.data("/a", "a0") == []
    assert m.log_time("/b", 5) == []
    assert m.log_time("/a", 7) == [("/a", "a0", 7)]
    assert m.data("/b", "b0") == [("/b", "b0", 5)]
    assert m.log_time("/a", 8) == []
    assert m.log_time("/a", 9) == []
    assert m.data("/a", "a1") == [("/a", "a1", 8)]
    assert m.data("/a", "a2") == [("/a", "a2", 9)]
    assert m.data("/other", "x") == [("/other", "x", None)]


def test_drain_returns_what_never_got_a_time() -> None:
    m = LogTimeMatcher()
    m.data("/a", "early")
    assert m.drain() == [("/a", "early", None)]
    m.topics(["/a"])
    m.data("/a", "a0")
    m.data("/a", "a1")
    m.log_time("/a", 3)
    assert m.drain() == [("/a", "a1", None)]
    assert m.drain() == []
