"""Node processes die with the ``spin-att graph`` that started them.

``spin-att graph`` starts every node in its own process group (so a terminal's Ctrl-C reaches only the
parent, which then stops the nodes in order). If the parent itself is killed (SIGKILL, OOM), the
nodes would run on until the bag ends. The parent puts its pid in ``$SPIN_ATT_GRAPH_PARENT``;
a node that finds it asks the kernel for SIGINT when its parent dies (Linux ``PR_SET_PDEATHSIG``),
which stops it as Ctrl-C does (record finalizes its bag).
"""
from __future__ import annotations

import ctypes
import os
import signal

PARENT_ENV = "SPIN_ATT_GRAPH_PARENT"
PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Arm SIGINT-on-parent-death when started by ``spin-att graph``; if the parent is already gone, stop now."""
    parent = os.environ.get(PARENT_ENV)
    if not parent:
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGINT), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: no such guarantee
        return
    if os.getppid() != int(parent):  # died before prctl took effect
        os.kill(os.getpid(), signal.SIGINT)
