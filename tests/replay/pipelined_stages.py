"""A stage for ``test_pipelined.py`` that the worker process unpickles by this module's name.

It lives apart from the test module so that the spawned worker, importing it, does not import
``conftest``: in the worker the first ``conftest`` on ``sys.path`` may be another directory's.
"""

from __future__ import annotations

import os
from typing import Any

from spin_att_nodes.pipeline.stage import Output


class BurstCounter:
    """A first stage on the bursts: one output per burst (its count, then ``started`` when
    :meth:`start` ran before it), raising on burst ``bad`` (or, with ``die``, killing its process
    there); its ``start`` raises with ``start_error``."""

    name = "burst_counter"
    input_topics = {"/rf/bursts": "spin_att_msgs/msg/RfBurst"}
    output_topics = {"/burst_counter/count": "std_msgs/msg/String"}

    def __init__(self, bad: int, die: bool = False, start_error: bool = False) -> None:
        self.bad, self.die, self.seen = bad, die, 0
        self.start_error, self.started = start_error, False
        self.causes: list[str] = []

    def start(self) -> None:
        if self.start_error:
            raise RuntimeError("no warm-up")
        self.started = True

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        from spin_att_nodes.io.typestore import msg_type

        self.seen += 1
        if self.seen == self.bad:
            if self.die:
                os._exit(3)
            raise ValueError(f"burst {self.seen} is bad")
        self.causes.append(f"burst {self.seen} seen")
        return [Output("/burst_counter/count", "std_msgs/msg/String",
                       msg_type("std_msgs/msg/String")(data=f"{self.seen} {'started' if self.started else ''}"),
                       log_time_ns)]

    def finish(self) -> list[Output]:
        return []

