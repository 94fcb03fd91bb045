"""spin_att_nodes sets OpenBLAS to one thread unless the user has chosen (``spin_att_nodes/__init__``).

The probe asks numpy's own OpenBLAS how many threads it runs (its exported
``*_get_num_threads*`` symbol), so the test sees what the library does, not only the variable.
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

PROBE = """
import ctypes
import spin_att_nodes
import numpy
path = next(line.split()[-1] for line in open('/proc/self/maps') if 'openblas' in line.lower())
lib = ctypes.CDLL(path)
name = next(n for n in ('scipy_openblas_get_num_threads64_', 'openblas_get_num_threads64_',
                        'openblas_get_num_threads') if hasattr(lib, n))
print(getattr(lib, name)())
"""


@pytest.mark.parametrize(("given", "expected"), [(None, "1"), ("2", "2")])
def test_openblas_threads_default_and_user_choice(given: str | None, expected: str) -> None:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == expected
