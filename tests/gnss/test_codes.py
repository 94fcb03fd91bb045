"""C/A Gold codes against IS-GPS-200 Table 3-I and the Gold-code correlation theory."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from spin_att_nodes.gnss.codes import ca_code, ca_code_table

TABLE = Path(__file__).resolve().parents[1] / "data" / "reference" / "IS-GPS-200D_table_3-I_CA_code_phase_assignments.csv"
GOLD_VALUES = {-65, -1, 63}


def _table_rows() -> list[dict[str, str]]:
    with open(TABLE, newline="") as fh:
        return [r for r in csv.DictReader(fh) if int(r["prn"]) <= 32]


def _bits(chips: np.ndarray) -> np.ndarray:
    return (chips < 0).astype(int)  # logic 1 <-> chip -1


def _lfsr(taps: tuple[int, ...]) -> np.ndarray:
    """Stage-10 output of a 10-stage Fibonacci LFSR from all ones, written independently as a bit list."""
    reg = [1] * 10
    out = []
    for _ in range(1023):
        out.append(reg[9])
        fb = 0
        for t in taps:
            fb ^= reg[t - 1]
        reg = [fb, *reg[:9]]
    return np.array(out)


def _circular_xcorr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """r[..., k] = sum_n a[n] b[n - k] (circular), by FFT, rounded to integers."""
    fa = np.fft.fft(a.astype(float), axis=-1)
    fb = np.fft.fft(b.astype(float), axis=-1)
    return np.rint(np.fft.ifft(fa * np.conj(fb), axis=-1).real).astype(int)


def test_length_values_and_balance() -> None:
    for prn in range(1, 33):
        code = ca_code(prn)
        assert code.shape == (1023,) and code.dtype == np.int8
        assert set(np.unique(code)) == {-1, 1}
        assert int(np.sum(code < 0)) == 512  # 512 logic ones, 511 zeros


@pytest.mark.parametrize("row", _table_rows(), ids=lambda r: f"PRN{r['prn']}")
def test_first_ten_chips_match_octal_table(row: dict[str, str]) -> None:
    octal = row["first_10_chips_octal"]
    expected = [int(octal[0])] + [int(b) for b in format(int(octal[1:], 8), "09b")]
    assert list(_bits(ca_code(int(row["prn"]))[:10])) == expected
    assert "".join(map(str, expected)) == row["first_10_chips_binary"]


def test_whole_code_equals_g1_xor_delayed_g2() -> None:
    """Table 3-I's delay form: chip i = G1_i XOR G2_(i - delay), from an independent LFSR."""
    g1 = _lfsr((3, 10))
    g2 = _lfsr((2, 3, 6, 8, 9, 10))
    for row in _table_rows():
        delay = int(row["ca_code_delay_chips"])
        expected = g1 ^ np.roll(g2, delay)
        assert np.array_equal(_bits(ca_code(int(row["prn"]))), expected), row["prn"]


def test_period_and_autocorrelation_sidelobes() -> None:
    codes = ca_code_table()[1:]
    auto = _circular_xcorr(codes, codes)
    assert np.all(auto[:, 0] == 1023)
    assert set(np.unique(auto[:, 1:])) <= GOLD_VALUES  # so no shift k in 1..1022 repeats the code


def test_cross_correlation_three_valued_all_pairs_all_lags() -> None:
    codes = ca_code_table()[1:]
    cross = _circular_xcorr(codes[:, None, :], codes[None, :, :])  # (32, 32, 1023)
    off_diag = ~np.eye(32, dtype=bool)
    assert set(np.unique(cross[off_diag])) == GOLD_VALUES


def test_fft_correlation_equals_direct_sum() -> None:
    a, b = ca_code(3).astype(int), ca_code(17).astype(int)
    fft = _circular_xcorr(a, b)
    for k in (0, 1, 500, 1022):
        assert fft[k] == int(np.sum(a * np.roll(b, k)))


def test_table_rows_and_read_only() -> None:
    table = ca_code_table()
    assert table.shape == (33, 1023) and table.dtype == np.int8
    assert not table[0].any()
    assert all(np.array_equal(table[p], ca_code(p)) for p in range(1, 33))
    with pytest.raises(ValueError):
        table[1, 0] = 0


@pytest.mark.parametrize("prn", [0, 33, -1, 1.5, True])
def test_bad_prn(prn: object) -> None:
    with pytest.raises(ValueError, match="prn"):
        ca_code(prn)  # type: ignore[arg-type]
