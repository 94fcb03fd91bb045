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
import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")

MAX_DEFAULT_THREADS = 1
"""Default thread count: this many, or fewer on a machine with fewer CPUs. One, as measured by
``make bench`` on the 2-core machine (main e4a7bb7, load 1.0-1.5, ``SPIN_ATT_WORKER_THREADS`` 1
against 2, two runs each): the second thread added 1.4-1.8 CPU s to the tracker (its many small
numpy calls hand the GIL back and forth) and the other core is busy with ``process``'s main
process, so the tracker stage took 4.43-4.50 s with one thread against 5.03-5.36 s with two, and
``process`` 7.04-7.16 s against 7.93-8.44 s. Two or more pay where cores sit idle: set
``worker_threads`` or ``$SPIN_ATT_WORKER_THREADS``."""
THREADS_ENV = "SPIN_ATT_WORKER_THREADS"
"""Environment variable that sets the default thread count (a campaign's Dask workers, one per
core already, set it to 1)."""


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one, else the CPU count)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def default_threads() -> int:
    """``$SPIN_ATT_WORKER_THREADS`` if set, else ``min(MAX_DEFAULT_THREADS, available CPUs)``:
    what a ``worker_threads: 0`` setting means.

    Raises:
        ValueError: the variable is not a whole number >= 1.
    """
    env = os.environ.get(THREADS_ENV, "").strip()
    if env:
        if not env.isdigit() or int(env) < 1:
            raise ValueError(f"{THREADS_ENV}: must be a whole number >= 1, got {env!r}")
        return int(env)
    return min(MAX_DEFAULT_THREADS, available_cpus())


def resolve_threads(threads: int) -> int:
    """The thread count to use for a ``threads`` setting (0 = :func:`default_threads`)."""
    if threads < 0:
        raise ValueError(f"threads: must be >= 0 (0 = {default_threads()} here), got {threads}")
    return threads or default_threads()


def thread_map(fn: Callable[[T], R], items: Sequence[T], threads: int) -> list[R]:
    """``[fn(x) for x in items]`` on up to ``threads`` threads (the caller's included).

    Item ``i`` goes to share ``i mod n`` (neighbouring items cost alike); the caller computes
    share 0 while helper threads compute the others, then the results are put back in item
    order. As in the loop, the exception of the first failing item (in item order) is raised.
    The helpers are started for the call and joined before it returns (~0.1 ms each, against
    the milliseconds of a share): no thread outlives it, so a process that forks later (the
    ``process`` worker, :mod:`pipeline.pipelined`) is not left with threads.
    """
    n = min(int(threads), len(items))
    if n <= 1:
        return [fn(x) for x in items]
    shares: list[tuple[list[R], Exception | None]] = [([], None)] * n

    def share(j: int) -> None:
        done: list[R] = []
        for x in items[j::n]:
            try:
                done.append(fn(x))
            except Exception as exc:  # re-raised by the caller, in item order
                shares[j] = done, exc
                return
        shares[j] = done, None

    helpers = [threading.Thread(target=share, args=(j,), name=f"spin_att_worker_{j}", daemon=True) for j in range(1, n)]
    for t in helpers:
        t.start()
    try:
        share(0)
    finally:
        for t in helpers:
            t.join()
    failed = [(j + n * len(done), exc) for j, (done, exc) in enumerate(shares) if exc is not None]
    if failed:
        raise min(failed, key=lambda f: f[0])[1]  # the first failing item, as the loop would stop at
    return [shares[i % n][0][i // n] for i in range(len(items))]
