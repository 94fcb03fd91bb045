"""Offline bag-to-bag reprocessing: the graph's stages chained in one process, no DDS.

Messages stream from the input bag through every stage whose inputs include their topic;
stage outputs cascade to downstream stages and are written to the output bag as produced.
Memory does not grow with the bag: only what the stages buffer (a few bursts) is held. The
output bag is finalized whatever happens (normal end, Ctrl-C, exception).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.io.typestore import deserialize
from spin_att_nodes.pipeline.stage import Output, Stage

RAW_TOPIC = "/rf/bursts"


@dataclass
class ProcessResult:
    """What a run wrote: message counts per topic, and whether it ran to the end."""

    counts: dict[str, int] = field(default_factory=dict)
    complete: bool = False
    flight_s: float = 0.0


def _cascade(stages: Sequence[Stage], start: int, outputs: list[Output], sink: Callable[[Output], None]) -> None:
    """Write ``outputs`` and feed them to the stages after index ``start`` that consume them."""
    for out in outputs:
        sink(out)
        for j in range(start + 1, len(stages)):
            if out.topic in stages[j].input_topics:
                _cascade(stages, j, stages[j].on_message(out.topic, out.msg, out.log_time_ns), sink)


def run_process(
    in_bag: str | Path,
    out_bag: str | Path,
    stages: Sequence[Stage],
    drop_raw: bool = False,
    progress: Callable[[int], Any] | None = None,
) -> ProcessResult:
    """Run ``stages`` (in graph order) over ``in_bag`` and write everything to ``out_bag``.

    ``progress`` is called with the log time (ns) of each input message. Input topics that
    a stage produces itself (e.g. old estimates in a reprocessed bag) are not copied, so the
    output holds one version of each.
    """
    result = ProcessResult()
    produced = {topic for stage in stages for topic in stage.output_topics}
    with BagReader(in_bag) as reader, BagWriter(out_bag) as writer:
        start_ns = reader.start_ns

        def sink(out: Output) -> None:
            writer.write(out.topic, out.typename, out.msg, out.log_time_ns)

        last_ns = start_ns
        for topic, typename, t_ns, raw in reader.raw_messages():
            if topic in produced:
                continue
            if not (drop_raw and topic == RAW_TOPIC):
                writer.write_raw(topic, typename, raw, t_ns)
            consumers = [i for i, s in enumerate(stages) if topic in s.input_topics]
            if consumers:
                msg = deserialize(raw, typename)
                for i in consumers:
                    _cascade(stages, i, stages[i].on_message(topic, msg, t_ns), sink)
            last_ns = t_ns
            if progress is not None:
                progress(t_ns)
        for i, stage in enumerate(stages):
            _cascade(stages, i, stage.finish(), sink)
        result.complete = True
        result.flight_s = (last_ns - start_ns) * 1e-9
        result.counts = dict(writer.counts)
    return result
