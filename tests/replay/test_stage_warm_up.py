"""pipeline/warm_up.WarmUp: the stages' one-off loading thread (its users' tests:
tests/attitude/test_warm_up.py, tests/replay/test_tracking_small_bag.py)."""
from __future__ import annotations

import threading

from spin_att_nodes.pipeline.warm_up import WarmUp


def test_the_load_runs_on_its_named_thread_and_join_waits_for_it() -> None:
    release, names = threading.Event(), []

    def load() -> None:
        names.append(threading.current_thread().name)
        release.wait(5.0)

    warm = WarmUp(load, "x-warm-up")
    assert warm.is_alive()
    release.set()
    assert warm.join() is None
    assert not warm.is_alive() and names == ["x-warm-up"]


def test_a_failure_is_handed_over_once() -> None:
    def load() -> None:
        raise OSError("cache unreadable")

    warm = WarmUp(load, "x-warm-up")
    error = warm.join()
    assert isinstance(error, OSError) and str(error) == "cache unreadable"
    assert warm.join() is None  # reported once; the stage then loads what it needs itself
