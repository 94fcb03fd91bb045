"""IF synthesis: C/N0 calibration before and after 2-bit quantisation, the quantiser, pieces.

The replica in these tests is built from the analytic delay, not from the simulator's
polynomials, and C/N0 is estimated as ``|mean(s r*)|^2 f_s / var(s)`` (real samples: the
correlation with the unit replica is ``a / 2`` and ``C/N0 = a^2 f_s / (4 sigma^2)``).
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.stats import norm

from spin_att_nodes.constants import CA_CHIP_RATE_HZ, F_L1_HZ
from spin_att_nodes.gnss.codes import ca_code
from spin_att_nodes.sim.ifgen import (
    NavBits,
    amplitude_for_cn0,
    fit_piece,
    lobatto_nodes,
    piece_bounds,
    quantize,
    quantize_burst,
    synthesize,
)

FS = 5.714e6
F_IF = 1.405e6
N = 130279
PRN = 7
STAMP_MS = 1_325_030_400_010  # a whole millisecond of GPS time; bit edges fall inside the burst
TAU0_S, DOPPLER_HZ, RATE_HZ_S = 0.0712345678, 1234.5, -40.0


def _tau(t: np.ndarray) -> np.ndarray:
    """Analytic apparent delay: approaching satellite with a Doppler rate."""
    return TAU0_S - (DOPPLER_HZ * t + 0.5 * RATE_HZ_S * t**2) / F_L1_HZ


def _piece(cn0_dbhz: float, complex_samples: bool):  # type: ignore[no-untyped-def]
    x = lobatto_nodes()
    half = 0.5 * (N - 1) / FS
    t_nodes = half + half * x
    tau = _tau(t_nodes)
    amp = float(amplitude_for_cn0(cn0_dbhz, FS, complex_samples))
    return fit_piece(PRN, 0, 0, N, FS, x, tau, -F_L1_HZ * tau + 0.3, amp)


def _replica(nav: NavBits, complex_samples: bool) -> np.ndarray:
    t = np.arange(N) / FS
    tau = _tau(t)
    chips = CA_CHIP_RATE_HZ * (t - tau)
    code = ca_code(PRN)[np.floor(np.remainder(chips, 1023.0)).astype(int)]
    bit_number = np.floor((STAMP_MS * 1e-3 + (t - tau)) / 0.020).astype(np.int64)
    bits = nav.bits(PRN, bit_number)
    phase = 2.0 * np.pi * (F_IF * t - F_L1_HZ * tau + 0.3)
    assert len(np.unique(bit_number)) >= 2  # bit edges inside: data bits are really applied
    return code * bits * np.exp(-1j * phase)


def _cn0(samples: np.ndarray, replica: np.ndarray) -> float:
    var = np.var(samples.real) + (np.var(samples.imag) if np.iscomplexobj(samples) else 0.0)
    return float(10.0 * np.log10(np.abs(np.mean(samples * replica)) ** 2 * FS / var))


def two_bit_loss_db(threshold_sigma: float) -> float:
    """Correlation SNR loss of a {-3,-1,1,3} quantiser at ``T = k sigma`` for a weak signal in
    Gaussian noise: ``D = E[x Q(x)]^2 / (sigma^2 E[Q^2])`` (Van Vleck; Kaplan & Hegarty, 5.4)."""
    k = threshold_sigma
    e_xq = np.sqrt(2.0 / np.pi) * (1.0 + 2.0 * np.exp(-0.5 * k * k))
    e_q2 = 1.0 + 8.0 * 2.0 * norm.sf(k)
    return float(-10.0 * np.log10(e_xq**2 / e_q2))


def test_two_bit_loss_at_one_sigma_is_about_half_a_db() -> None:
    assert 0.5 < two_bit_loss_db(1.0) < 0.6


@pytest.mark.parametrize("complex_samples", [False, True])
def test_cn0_of_generated_samples_before_and_after_quantisation(complex_samples: bool) -> None:
    cn0 = 45.0
    nav = NavBits(3, STAMP_MS * 1e-3 - 1.0, STAMP_MS * 1e-3 + 1.0, [PRN])
    piece = _piece(cn0, complex_samples)
    replica = _replica(nav, complex_samples)
    raw_est, q_est = [], []
    for seed in range(6):
        raw = synthesize([piece], 1, N, FS, F_IF, STAMP_MS, nav, complex_samples, np.random.default_rng(seed))
        q = quantize_burst(raw, 2, 1.0)
        q = q[..., 0] + 1j * q[..., 1] if complex_samples else q
        raw_est.append(_cn0(raw[0], replica))
        q_est.append(_cn0(q[0].astype(complex if complex_samples else float), replica))
    assert abs(np.mean(raw_est) - cn0) < 0.5
    # quantisation costs the analytic loss (~0.55 dB at T = 1 sigma), no more, no less
    assert abs(np.mean(q_est) - (cn0 - two_bit_loss_db(1.0))) < 0.5
    assert abs(np.mean(q_est) - cn0) < 1.0


def test_quantiser_levels_and_agc_threshold() -> None:
    x = np.random.default_rng(1).standard_normal(200_000) * 7.3
    q = quantize(x, 2, 1.0)
    assert set(np.unique(q)) == {-3, -1, 1, 3}
    assert abs(np.mean(np.abs(q) == 3) - 2.0 * norm.sf(1.0)) < 0.005  # ~31.7 % magnitude bits
    assert np.all(np.sign(q) == np.sign(x))
    assert set(np.unique(quantize(x, 1, 1.0))) == {-1, 1}


def test_pieces_cover_a_long_burst_and_polynomials_reproduce_the_delay() -> None:
    bounds = piece_bounds(2_857_000, FS)
    assert bounds[0][0] == 0 and bounds[-1][1] == 2_857_000
    assert all(b[1] == a[0] for b, a in itertools.pairwise(bounds))
    assert max(b - a for a, b in bounds) <= 0.025 * FS + 1
    piece = _piece(45.0, False)
    t = np.linspace(0.0, (N - 1) / FS, 50)
    np.testing.assert_allclose(piece.chips(t), CA_CHIP_RATE_HZ * (t - _tau(t)), atol=1e-9)
    np.testing.assert_allclose(piece.carrier_phase_cycles(t), -F_L1_HZ * _tau(t) + 0.3, atol=1e-7)
    np.testing.assert_allclose(piece.doppler_hz(t), DOPPLER_HZ + RATE_HZ_S * t, atol=1e-6)
    np.testing.assert_allclose(piece.doppler_rate_hz_s(t), RATE_HZ_S, atol=5e-3)


def test_multipath_adds_one_delayed_weaker_ray() -> None:
    nav = NavBits(3, STAMP_MS * 1e-3 - 1.0, STAMP_MS * 1e-3 + 1.0, [PRN])
    piece = _piece(45.0, False)
    direct = synthesize([piece], 1, N, FS, F_IF, STAMP_MS, nav, False, np.random.default_rng(9))
    with_mp = synthesize([piece], 1, N, FS, F_IF, STAMP_MS, nav, False, np.random.default_rng(9), (0.5, 0.3))
    ray = with_mp[0] - direct[0]  # same noise draws: only the reflection is left
    t = np.arange(N) / FS
    tau = _tau(t) + 0.3 / CA_CHIP_RATE_HZ
    chips = CA_CHIP_RATE_HZ * (t - _tau(t)) - 0.3
    code = ca_code(PRN)[np.floor(np.remainder(chips, 1023.0)).astype(int)]
    bits = nav.bits(PRN, np.floor((STAMP_MS * 1e-3 + t - tau) / 0.020).astype(np.int64))
    corr = np.mean(ray * code * bits * np.exp(-2j * np.pi * (F_IF * t - F_L1_HZ * _tau(t))))
    assert abs(abs(corr) - 0.5 * piece.amplitude / 2.0) < 0.01 * piece.amplitude
