"""pipeline/stream.py: overlapping batch histories become one stream, each stamp once."""
from __future__ import annotations

from spin_att_nodes.pipeline.stage import Output
from spin_att_nodes.pipeline.stream import BatchStream

S = 1_000_000_000
STEP = S // 20  # 20 Hz


def _samples(k: int, start_ns: int, length_s: int = 6) -> list[tuple[int, list[Output]]]:
    """Batch k's history over its window: one Output per stamp whose msg says which batch it is."""
    return [(start_ns + i * STEP, [Output("/q", "t", k, start_ns + i * STEP)]) for i in range(length_s * 20)]


def _run(converged: list[bool]) -> list[tuple[int, int]]:
    stream, out = BatchStream(4.0), []
    for k, ok in enumerate(converged):
        start = k * 4 * S
        out += stream.batch(start, start + 6 * S, _samples(k, start) if ok else None)
    out += stream.finish()
    return [(o.log_time_ns, o.msg) for o in out]


def test_each_stamp_comes_from_the_batch_whose_window_middle_is_nearest() -> None:
    got = _run([True, True, True])  # windows [0, 6], [4, 10], [8, 14] s; middles 3, 7, 11 s
    stamps = [t for t, _ in got]
    assert stamps == list(range(0, 14 * S, STEP))  # 0 .. 13.95 s: increasing, no gap, no duplicate
    owner = dict(got)
    assert {owner[t] for t in range(0, 5 * S, STEP)} == {0}  # the first batch from its window start
    assert {owner[t] for t in range(5 * S, 9 * S, STEP)} == {1}  # the middle 4 s of the 6 s window
    assert {owner[t] for t in range(9 * S, 14 * S, STEP)} == {2}  # the last to its window end


def test_a_batch_that_did_not_converge_is_covered_by_its_neighbours() -> None:
    got = _run([True, False, True])
    owner = dict(got)
    assert [t for t, _ in got] == sorted(owner) and len(owner) == len(got)  # each stamp once
    assert {owner[t] for t in range(0, 6 * S, STEP)} == {0}  # batch 0 keeps its whole window
    assert all(t not in owner for t in range(6 * S, 8 * S, STEP))  # nobody covers 6 .. 8 s
    assert {owner[t] for t in range(8 * S, 14 * S, STEP)} == {2}  # batch 2 from its window start


def test_nothing_is_held_back_at_the_end() -> None:
    stream = BatchStream(4.0)
    first = stream.batch(0, 6 * S, _samples(0, 0))
    assert [o.log_time_ns for o in first] == list(range(0, 5 * S, STEP))  # 5 .. 6 s waits for batch 1
    assert [o.log_time_ns for o in stream.finish()] == list(range(5 * S, 6 * S, STEP))
    assert stream.finish() == []
