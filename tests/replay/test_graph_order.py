"""``OrderedLogTimeMatcher``: a stage node's replayed inputs come out in the bag's order across topics."""
from __future__ import annotations

import pytest

pytest.importorskip("rclpy")
from spin_att_nodes.nodes.log_time_matching import OrderedLogTimeMatcher


def test_messages_leave_in_the_announced_order_whatever_order_they_arrive_in() -> None:
    m = OrderedLogTimeMatcher(wanted=["/a", "/b"])
    assert m.data("/a", "early") == []  # held until the topic list is known
    assert m.topics(["/a", "/b", "/c"]) == []
    for topic, t in [("/a", 1), ("/c", 2), ("/b", 3), ("/a", 4)]:
        assert m.log_time(topic, t) == ([("/a", "early", 1)] if t == 1 else [])  # /c is not wanted
    assert m.data("/a", "a2") == []  # /b at t=3 comes first
    assert m.data("/b", "b1") == [("/b", "b1", 3), ("/a", "a2", 4)]
    assert m.data("/x", "other") == [("/x", "other", None)]  # not replayed: straight through
    assert m.log_time("/b", 5) == []
    assert m.data("/a", "a3") == []  # waits for the /b announced at t=5
    assert m.drain() == [("/a", "a3", None)]  # end: what is left, without log time
