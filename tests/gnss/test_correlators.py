"""Correlator bank against a direct per-sample sum; code replica and autocorrelation."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.gnss.codes import ca_code
from spin_att_nodes.gnss.correlators import (
    baseband,
    code_autocorrelation,
    code_noise_variance,
    code_rate_chips_s,
    code_replica,
    correlator_bank,
    correlator_banks,
    first_code_epoch_sample,
    interp_autocorrelation,
    replica_gram,
)

FS = 5.714e6


def test_bank_equals_direct_sum() -> None:
    rng = np.random.default_rng(1)
    n = 20000
    z = (rng.standard_normal(n) + 1j * rng.standard_normal(n)).astype(np.complex64)
    code = ca_code(5)
    f_c, tau0, n0, spi, sub = 1234.5, 17.3, 40, 5714, 4
    offs = np.array([-4.5, -1.5, 1.5, 4.5])
    bank, geom = correlator_bank(z, 2.0, code, FS, f_c, tau0, n0, 3, spi, sub, offs)
    lp = spi // sub
    rate = code_rate_chips_s(f_c)
    for k in range(3):
        for p in range(sub):
            idx = n0 + k * spi + p * lp + np.arange(lp)
            t = idx / FS
            for m, o in enumerate(offs):
                rep = code[np.floor(tau0 + rate * (idx + o) / FS).astype(int) % 1023]
                direct = np.sum(z[idx].astype(np.complex128) * np.exp(-2j * np.pi * f_c * t) * rep)
                np.testing.assert_allclose(bank[k, p, m], direct / np.sqrt(2.0 * sub * lp), rtol=2e-4, atol=2e-4)
    np.testing.assert_allclose(geom.offsets_chips, offs * rate / FS)
    np.testing.assert_allclose(geom.t_start_s, (n0 + spi * np.arange(3)) / FS)



def test_banks_of_one_call_are_each_signals_own_bank_bit_for_bit() -> None:
    """Signals on two antennas (noise variances of their own), interleaved, with different interval
    counts and first samples: each bank of the call is that signal's :func:`correlator_bank`, bit for
    bit, and zero past its own intervals; with numpy's wipe-off (five taps) as with the one pass."""
    rng = np.random.default_rng(7)
    n = 60000
    zs = [(rng.standard_normal(n) + 1j * rng.standard_normal(n)).astype(np.complex64) * 3 for _ in range(2)]
    noise = [1.3, 2.9]
    antennas = np.array([1, 0, 1, 1, 0])
    prns = np.array([3, 7, 11, 19, 30])
    dop = np.array([-3210.5, 812.25, 4020.0, -17.75, 2500.0])
    tau = np.array([0.4, 511.7, 1022.9, 300.0, 77.3])
    first = np.array([40, 1003, 7, 2500, 5713])
    n_iv = np.array([9, 3, 10, 1, 8])
    codes = np.stack([ca_code(int(p)) for p in prns])
    for offs in (np.array([-3.0, -1.0, 1.0, 3.0]), np.array([-4.0, -2.0, 0.0, 2.0, 4.0])):
        banks = correlator_banks(zs, noise, antennas, codes, FS, dop, tau, first, n_iv, 5714, 4, offs)
        assert banks.shape == (5, 10, 4, offs.size)
        for r in range(5):
            own, _ = correlator_bank(zs[antennas[r]], noise[antennas[r]], codes[r], FS, float(dop[r]), float(tau[r]),
                                     int(first[r]), int(n_iv[r]), 5714, 4, offs)
            assert np.array_equal(banks[r, : n_iv[r]].view(np.uint64), own.view(np.uint64))
            assert not banks[r, n_iv[r]:].any()
    with pytest.raises(ValueError, match=r"bank needs samples \[2500, 59638\), burst has 50000"):
        correlator_banks([zs[0], zs[1][:50000]], noise, antennas, codes, FS, dop, tau, first,
                         np.array([8, 3, 8, 10, 8]), 5714, 4, np.array([-3.0, -1.0, 1.0, 3.0]))


@pytest.mark.parametrize("fs", [2.048e6, 4.092e6, 5.714e6, 8.184e6, 16.368e6])
def test_compiled_noise_sums_are_np_matmuls_bit_for_bit_where_the_check_says_so(
        fs: float, monkeypatch: pytest.MonkeyPatch) -> None:
    """The code-noise estimate's block sums: compiled (kernels.noise_code_sums) where the once-per-length
    check finds them equal to np.matmul's, bit for bit on other samples too; np.matmul where it does not."""
    from spin_att_nodes.gnss import correlators

    n = round(0.0228 * fs)
    block = round(correlators.NOISE_BLOCK_S * fs)
    rng = np.random.default_rng(int(fs))
    z = ((rng.standard_normal(n) + 1j * rng.standard_normal(n)) * 2.5).astype(np.complex64)
    matmul = correlators._noise_sums_matmul(z, fs, block)
    if correlators._compiled_noise_sums_are_matmuls(n, fs):
        compiled = correlators._noise_sums_compiled(z, fs, block)
        assert np.array_equal(compiled.view(np.uint32), matmul.view(np.uint32))
    variance = code_noise_variance(z, fs)
    monkeypatch.setattr(correlators, "_compiled_noise_sums_are_matmuls", lambda n, fs: False)
    monkeypatch.setattr(correlators, "_noise_sums_compiled", lambda *a: pytest.fail("compiled sums used"))
    assert code_noise_variance(z, fs) == variance
    assert variance == float(np.mean(matmul.astype(np.float64) ** 2) / block)


def test_bank_refuses_bad_offsets_and_intervals_past_the_samples() -> None:
    """Offsets must differ by whole samples (one replica serves every tap); the intervals must lie in the burst."""
    z = np.ones(20000, dtype=np.complex64)
    with pytest.raises(ValueError, match="whole samples"):
        correlator_bank(z, 1.0, ca_code(5), FS, 0.0, 0.0, 40, 2, 5714, 4, np.array([-1.5, 0.0, 1.5]))
    with pytest.raises(ValueError, match="bank needs samples"):
        correlator_bank(z, 1.0, ca_code(5), FS, 0.0, 0.0, 40, 4, 5714, 4, np.array([-1.5, -0.5, 0.5, 1.5]))

def test_code_replica_matches_floor_formula() -> None:
    code = ca_code(9)
    rep = code_replica(code, 1022.7, 1.023e6 + 2.0, FS, -3, 6000)
    n = np.arange(-3, 6000)
    expect = code[np.floor(1022.7 + (1.023e6 + 2.0) * n / FS).astype(int) % 1023]
    np.testing.assert_array_equal(rep, expect.astype(np.float32))


def test_first_code_epoch() -> None:
    n0 = first_code_epoch_sample(1000.0, 0.0, FS)
    # 23 chips to the epoch at 1.023 Mchip/s
    assert n0 == int(np.ceil(23 / 1.023e6 * FS))


def test_autocorrelation_of_ca_codes() -> None:
    for prn in (1, 7, 19, 32):
        rho = code_autocorrelation(prn)
        assert rho[3] == 1.0
        assert {round(v * 1023) for v in rho[[2, 4]]} <= {-1, -65, 63}
    rho = code_autocorrelation(7)
    # the fractional-offset correlation of the finely sampled code is the interpolation
    fine = 64
    c = np.repeat(ca_code(7).astype(float), fine)
    for d in (0.25, -0.6, 1.3):
        shift = round(d * fine)
        direct = np.mean(c * np.roll(c, -shift))
        r, _ = interp_autocorrelation(rho, np.array([shift / fine]))
        assert r[0] == pytest.approx(direct, abs=1e-9)
    gram = replica_gram(np.array([-0.5, 0.0, 0.5]), rho)
    assert gram.shape == (3, 3) and np.allclose(gram, gram.T) and np.allclose(np.diag(gram), 1.0)


def test_baseband_removes_the_if() -> None:
    n = 1000
    t = np.arange(n) / FS
    z = baseband(np.cos(2 * np.pi * (1.405e6 * t + 0.2)), FS, 1.405e6)
    # the tone at the IF becomes 0.5 exp(j 2 pi 0.2) plus an image that averages out
    assert np.mean(z) == pytest.approx(0.5 * np.exp(2j * np.pi * 0.2), abs=2e-3)



def test_code_noise_variance_white_and_coloured() -> None:
    rng = np.random.default_rng(4)
    n = int(0.0228 * FS)
    white = (2.0 * (rng.standard_normal(n) + 1j * rng.standard_normal(n))).astype(np.complex64)
    assert code_noise_variance(white, FS) == pytest.approx(4.0, rel=0.06)
    # two-tap low-pass noise: per component rho(0) = 2, rho(+-1) = 1; a chip-rate correlator sees
    # sum_k rho(k) R_code(k) = 2 + 2 * 1 * R_code(1 sample) per sample, not rho(0)
    x = rng.standard_normal(n + 1) + 1j * rng.standard_normal(n + 1)
    coloured = (x[1:] + x[:-1]).astype(np.complex64)
    r1 = 1.0 - 1.023e6 / FS  # code autocorrelation one sample apart
    assert code_noise_variance(coloured, FS) == pytest.approx(2.0 + 2 * 1.0 * r1, rel=0.06)
