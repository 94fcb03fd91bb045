"""GPS L1 C/A Gold codes (IS-GPS-200, Section 3.3.2.3 and Table 3-I).

Two 10-stage registers, G1 = 1 + x^3 + x^10 and G2 = 1 + x^2 + x^3 + x^6 + x^8 + x^9 + x^10,
both started at all ones. The C/A chip of PRN p is G1 XOR (G2 tap a XOR G2 tap b), with the
tap pair of Table 3-I. Chips are returned as +1/-1 with logic 0 -> +1 and logic 1 -> -1, so
that multiplying chips is XOR-ing bits.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes.constants import CA_CODE_LENGTH

# IS-GPS-200 Table 3-I: G2 register stages XOR-ed for PRN 1..32 (1-based stage numbers).
G2_TAPS: dict[int, tuple[int, int]] = {
    1: (2, 6), 2: (3, 7), 3: (4, 8), 4: (5, 9), 5: (1, 9), 6: (2, 10), 7: (1, 8), 8: (2, 9),
    9: (3, 10), 10: (2, 3), 11: (3, 4), 12: (5, 6), 13: (6, 7), 14: (7, 8), 15: (8, 9),
    16: (9, 10), 17: (1, 4), 18: (2, 5), 19: (3, 6), 20: (4, 7), 21: (5, 8), 22: (6, 9),
    23: (1, 3), 24: (4, 6), 25: (5, 7), 26: (6, 8), 27: (7, 9), 28: (8, 10), 29: (1, 6),
    30: (2, 7), 31: (3, 8), 32: (4, 9),
}
"""G2 phase-selector taps per PRN (IS-GPS-200 Table 3-I)."""


def _lfsr_outputs(feedback_stages: tuple[int, ...]) -> NDArray[np.uint8]:
    """All 10 register stages over one code period: array (1023, 10) of bits, all-ones start."""
    reg = np.ones(10, dtype=np.uint8)
    states = np.empty((CA_CODE_LENGTH, 10), dtype=np.uint8)
    fb_idx = [s - 1 for s in feedback_stages]
    for i in range(CA_CODE_LENGTH):
        states[i] = reg
        fb = np.bitwise_xor.reduce(reg[fb_idx])
        reg[1:] = reg[:-1].copy()
        reg[0] = fb
    return states


@lru_cache(maxsize=1)
def _registers() -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    g1 = _lfsr_outputs((3, 10))
    g2 = _lfsr_outputs((2, 3, 6, 8, 9, 10))
    return g1, g2


def ca_code(prn: int) -> NDArray[np.int8]:
    """The 1023-chip C/A code of ``prn`` (1..32) as +1/-1 int8 (logic 0 -> +1, 1 -> -1).

    Raises:
        ValueError: ``prn`` outside 1..32.
    """
    if isinstance(prn, bool) or int(prn) != prn or not 1 <= int(prn) <= 32:
        raise ValueError(f"prn: C/A code PRN must be an integer in 1..32, got {prn!r}")
    g1, g2 = _registers()
    a, b = G2_TAPS[int(prn)]
    bits = g1[:, 9] ^ g2[:, a - 1] ^ g2[:, b - 1]
    return (1 - 2 * bits.astype(np.int8)).astype(np.int8)


@lru_cache(maxsize=1)
def _table() -> NDArray[np.int8]:
    table = np.zeros((33, CA_CODE_LENGTH), dtype=np.int8)
    for prn in range(1, 33):
        table[prn] = ca_code(prn)
    table.setflags(write=False)
    return table


def ca_code_table() -> NDArray[np.int8]:
    """All C/A codes, shape (33, 1023): row p is ``ca_code(p)``, row 0 is zeros. Read-only, cached."""
    return _table()
