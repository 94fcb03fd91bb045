"""Worker threads for the receiver's independent per-signal work (issue 14: both cores).

A software receiver's channels are independent within a burst: each signal's correlator bank,
each PRN's acquisition search, each antenna's noise estimate reads shared samples and writes
only its own result. :func:`thread_map` runs such work on a few threads and returns the results
in the order of the items, so the output is the one-thread output bit for bit: every item is
computed by the same code on the same inputs, only on another thread. The heavy parts release
the GIL (numpy's loops and OpenBLAS, pocketfft, the ``nogil`` numba kernels); BLAS itself stays
single-threaded (``OPENBLAS_NUM_THREADS=1``, :mod:`spin_att_nodes`), the threads are Python's.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")

MAX_DEFAULT_THREADS = 2
"""Default thread count: this many, or fewer on a machine with fewer CPUs."""

_pools: dict[tuple[int, int], ThreadPoolExecutor] = {}


def default_threads() -> int:
    """``min(MAX_DEFAULT_THREADS, os.cpu_count())``: the tracker's ``worker_threads: 0``."""
    return max(1, min(MAX_DEFAULT_THREADS, os.cpu_count() or 1))


def resolve_threads(threads: int) -> int:
    """The thread count to use for a ``threads`` setting (0 = :func:`default_threads`)."""
    if threads < 0:
        raise ValueError(f"threads: must be >= 0 (0 = {default_threads()} on this machine), got {threads}")
    return threads or default_threads()


def _pool(helpers: int) -> ThreadPoolExecutor:
    """A pool of ``helpers`` threads of this process (per pid: a forked child makes its own)."""
    key = (os.getpid(), helpers)
    pool = _pools.get(key)
    if pool is None:
        pool = _pools[key] = ThreadPoolExecutor(max_workers=helpers, thread_name_prefix="spin_att_worker")
    return pool


def thread_map(fn: Callable[[T], R], items: Sequence[T], threads: int) -> list[R]:
    """``[fn(x) for x in items]`` on up to ``threads`` threads (the caller's included).

    Item ``i`` goes to share ``i mod n`` (neighbouring items cost alike); the caller computes
    share 0 while the helpers compute the others, then the results are put back in item order.
    As in the loop, the exception of the first failing item (in item order) is raised, once
    every share has stopped.
    """
    n = min(int(threads), len(items))
    if n <= 1:
        return [fn(x) for x in items]

    def share(j: int) -> tuple[list[R], Exception | None]:
        done: list[R] = []
        for x in items[j::n]:
            try:
                done.append(fn(x))
            except Exception as exc:  # re-raised by the caller, in item order
                return done, exc
        return done, None

    futures: list[Future[tuple[list[R], Exception | None]]] = [_pool(n - 1).submit(share, j) for j in range(1, n)]
    shares = [share(0)] + [fut.result() for fut in futures]
    failed = [(j + n * len(done), exc) for j, (done, exc) in enumerate(shares) if exc is not None]
    if failed:
        raise min(failed, key=lambda f: f[0])[1]  # the first failing item, as the loop would stop at
    return [shares[i % n][0][i // n] for i in range(len(items))]
