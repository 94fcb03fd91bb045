"""gnss/workers.py: the receiver's worker threads (issue 14)."""
from __future__ import annotations

import os
import threading

import pytest

from spin_att_nodes.gnss import workers
from spin_att_nodes.gnss.workers import default_threads, resolve_threads, thread_map


@pytest.mark.parametrize("threads", [1, 2, 3, 7, 20])
@pytest.mark.parametrize("n_items", [0, 1, 2, 5, 11])
def test_results_in_item_order(threads: int, n_items: int) -> None:
    items = list(range(n_items))
    assert thread_map(lambda x: (x, x * x), items, threads) == [(x, x * x) for x in items]


def test_the_work_runs_on_several_threads_at_once() -> None:
    # both items wait for each other: with one thread the barrier would time out
    barrier = threading.Barrier(2, timeout=10.0)

    def meet(_: int) -> int:
        barrier.wait()
        return threading.get_ident()

    idents = thread_map(meet, [0, 1], 2)
    assert len(set(idents)) == 2
    assert threading.get_ident() in idents  # the caller computes a share itself


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_the_first_failing_item_is_raised(threads: int) -> None:
    done: list[int] = []

    def work(x: int) -> int:
        if x in (4, 5, 7):
            raise ValueError(f"item {x}")
        done.append(x)
        return x

    with pytest.raises(ValueError, match=r"^item 4$"):
        thread_map(work, list(range(10)), threads)
    assert set(range(4)) <= set(done)  # everything before it was computed


def test_thread_counts(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(workers.THREADS_ENV, raising=False)
    assert 1 <= default_threads() == min(workers.MAX_DEFAULT_THREADS, workers.available_cpus())
    assert workers.available_cpus() <= (os.cpu_count() or 1)
    assert resolve_threads(0) == default_threads()
    assert resolve_threads(3) == 3
    with pytest.raises(ValueError, match="threads: must be >= 0"):
        resolve_threads(-1)
    monkeypatch.setenv(workers.THREADS_ENV, "1")
    assert resolve_threads(0) == 1
    assert resolve_threads(4) == 4  # an explicit setting wins
    for bad in ("0", "two", "-1", "1.5"):
        monkeypatch.setenv(workers.THREADS_ENV, bad)
        with pytest.raises(ValueError, match=f"{workers.THREADS_ENV}: must be a whole number >= 1"):
            default_threads()


def test_no_thread_outlives_the_call() -> None:
    # pipeline.pipelined forks its worker only when no other thread runs
    before = set(threading.enumerate())
    assert thread_map(lambda x: x + 1, list(range(6)), 3) == [1, 2, 3, 4, 5, 6]

    def fail(x: int) -> int:
        raise ValueError(f"boom {x}")

    with pytest.raises(ValueError, match="boom 1"):
        thread_map(fail, [1, 2], 2)
    assert set(threading.enumerate()) == before
