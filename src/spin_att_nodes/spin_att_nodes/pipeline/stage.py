"""The streaming-stage contract shared by ``spin-att process`` and the ROS nodes.

A stage consumes typestore messages (``io.typestore``) in arrival order and returns the
messages it produces. Its output must depend only on the content and per-topic order of its
inputs, never on how topics interleave, so the DDS graph and offline processing agree:
stages buffer and decide from message stamps, and ``finish()`` flushes at end of stream.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from spin_att_nodes.io.typestore import ros_stamp_ns


@dataclass(frozen=True)
class Output:
    """One produced message: topic, typestore message, and bag log time in int ns (ROS time:
    UTC since 1970-01-01, as the bag and ``header.stamp`` hold it; ``io/gpstime.py``)."""

    topic: str
    typename: str
    msg: Any
    log_time_ns: int

    @classmethod
    def stamped(cls, topic: str, typename: str, msg: Any) -> Output:
        """``msg`` logged at its ``header.stamp``, as ``record`` logs a stage output."""
        return cls(topic, typename, msg, ros_stamp_ns(msg))


class Stage(Protocol):
    """A pipeline stage. ``input_topics`` maps topic -> typename, as does ``output_topics``."""

    name: str
    input_topics: dict[str, str]
    output_topics: dict[str, str]

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        """Consume one input message; return whatever is ready to publish."""
        ...

    def finish(self) -> list[Output]:
        """End of stream: flush everything still buffered."""
        ...
