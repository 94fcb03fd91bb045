"""Per-burst tracking: dynamics discretisation, bit edges, the data-bit test and a synthetic burst."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.constants import F_L1_HZ
from spin_att_nodes.gnss.codes import ca_code
from spin_att_nodes.gnss.correlators import baseband, code_noise_variance
from spin_att_nodes.gnss.tracking import (
    TrackingParams,
    TrackRequest,
    bit_edge_mask,
    coherent_cn0_dbhz,
    dynamics,
    track_burst,
)
from spin_att_nodes.scoring.attitude import TWO_BIT_LOSS_DB

FS = 5.714e6
F_IF = 1.405e6
N = int(0.0228 * FS)


def test_dynamics_matches_closed_form() -> None:
    p = TrackingParams(clock_phase_psd_cycles2_s=0.3, clock_freq_psd_hz2_s=2.0, jerk_psd_hz2_s3=50.0,
                       code_psd_chips2_s=1e-4, amplitude_psd_1_s=7.0)
    dt = 1e-3
    f, q = dynamics(dt, p)
    k = 1.0 / 1540.0
    np.testing.assert_allclose(f[0], [1, dt, dt**2 / 2, 0, 0], atol=1e-15)
    np.testing.assert_allclose(f[3], [0, k * dt, k * dt**2 / 2, 1, 0], atol=1e-15)
    qa, qf, qp = 50.0, 2.0, 0.3
    # triple integrator driven by jerk, frequency and phase noise (filterpy-style closed forms)
    assert q[0, 0] == pytest.approx(qp * dt + qf * dt**3 / 3 + qa * dt**5 / 20, rel=1e-9)
    assert q[0, 1] == pytest.approx(qf * dt**2 / 2 + qa * dt**4 / 8, rel=1e-9)
    assert q[1, 1] == pytest.approx(qf * dt + qa * dt**3 / 3, rel=1e-9)
    assert q[2, 2] == pytest.approx(qa * dt, rel=1e-9)
    assert q[4, 4] == pytest.approx(7.0 * dt, rel=1e-9)
    # code follows the carrier: its noise is kappa times the phase noise plus its own
    assert q[0, 3] == pytest.approx(k * q[0, 0], rel=1e-6)
    assert q[3, 3] == pytest.approx(k**2 * q[0, 0] + 1e-4 * dt, rel=1e-6)


def test_bit_edge_mask_from_sv_time() -> None:
    t = np.arange(22) * 1e-3
    # SV time 7 ms past a bit edge at the first interval: the next edge is 13 intervals later
    mask = bit_edge_mask(12.007, t, 0.0, F_L1_HZ)
    assert list(np.flatnonzero(mask)) == [13]
    # unknown SV time: every interval but the first is a candidate
    assert bit_edge_mask(np.nan, t, 0.0, F_L1_HZ).sum() == 21


def _burst(rng: np.random.Generator, specs: list[tuple[int, float, float, float, float, float | None]]):
    """Real IF burst: specs of (prn, Doppler Hz, code phase at t=0, phase cycles, C/N0, bit flip time)."""
    t = np.arange(N) / FS
    s = rng.standard_normal(N)
    truth = []
    for prn, f_d, tau0, phi0, cn0, flip_t in specs:
        amp = np.sqrt(4.0 * 10 ** (cn0 / 10) / FS)
        phase = phi0 + f_d * t
        chips = tau0 + 1.023e6 * t + f_d * t / 1540.0
        bits = np.ones(N) if flip_t is None else np.where(t < flip_t, 1.0, -1.0)
        s += amp * bits * ca_code(prn)[np.floor(chips).astype(int) % 1023] * np.cos(2 * np.pi * (F_IF * t + phase))
        truth.append((phase, chips))
    q = np.sign(s) * np.where(np.abs(s) > 1.0, 3, 1)  # 2-bit quantiser
    return baseband(q, FS, F_IF), t, truth


def test_synthetic_burst_with_a_bit_flip() -> None:
    rng = np.random.default_rng(5)
    first_epoch = (1023 - 100.3) / 1.023e6  # code epoch times are where the bits may flip
    flip_t = first_epoch + 9e-3
    specs = [(3, 1500.0, 100.3, 0.1, 45.0, flip_t), (9, -2200.0, 800.7, 0.7, 42.0, None)]
    z, t, truth = _burst(rng, specs)
    reqs = [
        # PRN 3: SV time known (bit edge at the 10th code epoch); PRN 9: unknown (every epoch a candidate)
        TrackRequest(0, 3, 1510.0, 100.35, 20.0, 0.2, 0.0, 10.0, 0.011 - first_epoch),
        TrackRequest(0, 9, -2190.0, 800.6, 20.0, 0.2, 0.0, 10.0, np.nan),
    ]
    out = track_burst([z], [code_noise_variance(z, FS)], FS, F_L1_HZ, reqs, TrackingParams())
    for r, (phase, chips), spec in zip(out, truth, specs, strict=True):
        inside = r.t_rel_s <= t[-1]
        err = r.state[inside, 0] - np.interp(r.t_rel_s[inside], t, phase)
        err -= 0.5 * np.round(2 * np.median(err))
        assert np.all(np.abs(err) < 5 * r.sigma[inside, 0] + 1e-3)  # no half-cycle slip
        assert np.all(np.abs(r.state[:, 1] - spec[1]) < 5 * r.sigma[:, 1])
        code_err = (r.state[inside, 3] - np.interp(r.t_rel_s[inside], t, chips) + 511.5) % 1023 - 511.5
        assert np.all(np.abs(code_err) < 5 * r.sigma[inside, 3] + 1e-3)
        assert r.cn0_dbhz == pytest.approx(spec[4], abs=2.0)  # 2-bit loss is ~0.6 dB
    bits3, bits9 = out[0].data_bits, out[1].data_bits
    assert np.all(bits9 == 1)
    flips = np.flatnonzero(np.diff(bits3.astype(int)))
    assert list(flips) == [8]  # the bit of interval 9 (starting at the 10th epoch) is the first -1
    # the phase history stays continuous across the flip: it advances at the Doppler
    slope = np.diff(out[0].state[:, 0]) / np.diff(out[0].t_rel_s)
    assert np.all(np.abs(slope - 1500.0) < 30.0)


def test_deterministic() -> None:
    z, _, _ = _burst(np.random.default_rng(9), [(4, 700.0, 10.0, 0.0, 40.0, None)])
    req = [TrackRequest(0, 4, 690.0, 10.1, 30.0, 0.3, 0.0, 10.0, np.nan)]
    a = track_burst([z], [code_noise_variance(z, FS)], FS, F_L1_HZ, req, TrackingParams())[0]
    b = track_burst([z], [code_noise_variance(z, FS)], FS, F_L1_HZ, req, TrackingParams())[0]
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.sigma, b.sigma)


@pytest.mark.parametrize("threads", [2, 3, 7])
def test_any_thread_count_gives_the_one_thread_results_bit_for_bit(threads: int) -> None:
    rng = np.random.default_rng(21)
    specs = [(prn, 400.0 * prn - 2000.0, 97.3 * prn, 0.1 * prn, 38.0 + prn % 5, None) for prn in (2, 5, 11, 17, 23)]
    za, _, _ = _burst(rng, specs)
    zb, _, _ = _burst(rng, specs)
    # both antennas; code phases near an epoch and far from it: tracks of 21 and 22 intervals
    reqs = [TrackRequest(ai, prn, f + 7.0, (tau + 0.05) % 1023, 20.0, 0.2, 0.0, 10.0, np.nan if prn % 2 else 0.004)
            for ai in (0, 1) for prn, f, tau, *_ in specs]
    reqs.append(TrackRequest(1, 29, 300.0, 1022.9, 20.0, 0.2, 0.0, 10.0, np.nan))
    zs, nv = [za, zb], [code_noise_variance(za, FS), code_noise_variance(zb, FS)]
    one = track_burst(zs, nv, FS, F_L1_HZ, reqs, TrackingParams(), threads=1)
    many = track_burst(zs, nv, FS, F_L1_HZ, reqs, TrackingParams(), threads=threads)
    assert len({r.t_rel_s.size for r in one}) == 2
    for a, b in zip(one, many, strict=True):
        assert a.request == b.request
        for x, y in zip(a[1:], b[1:], strict=True):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()


def test_a_burst_too_short_is_refused_on_threads_too() -> None:
    z = baseband(np.sign(np.random.default_rng(3).standard_normal(int(0.0025 * FS))), FS, F_IF)
    reqs = [TrackRequest(0, prn, 0.0, 10.0, 20.0, 0.2, 0.0, 10.0, np.nan) for prn in (1, 2, 3)]
    with pytest.raises(ValueError, match="shorter than two accumulation intervals"):
        track_burst([z], [code_noise_variance(z, FS)], FS, F_L1_HZ, reqs, TrackingParams(), threads=2)


def test_coherent_cn0_signal_and_noise() -> None:
    rng = np.random.default_rng(12)
    k = 22
    phase = 0.3 + 0.01 * np.arange(k)
    bits = np.where(np.arange(k) < 9, 1, -1).astype(np.int8)
    amp = np.sqrt(2 * 10 ** 3.8 * 1e-3)  # 38 dB-Hz in 1 ms
    estimates, noise_only = [], []
    for _ in range(400):
        noise = (rng.standard_normal(k) + 1j * rng.standard_normal(k)) / np.sqrt(2)
        a = amp * bits * np.exp(2j * np.pi * phase) + noise
        estimates.append(10 ** (coherent_cn0_dbhz(a, phase, bits, np.ones(k), 1e-3) / 10))
        noise_only.append(coherent_cn0_dbhz(noise, phase, bits, np.ones(k), 1e-3))
    assert 10 * np.log10(np.mean(estimates)) == pytest.approx(38.0, abs=0.3)  # unbiased in power
    assert np.max(noise_only) < 30.0


TWO_BIT_LOSS = 10 ** (-TWO_BIT_LOSS_DB / 10)  # {-3,-1,1,3} at 1 sigma, test_sim_ifgen.two_bit_loss_db


def _burst_mean_phase_error_over_crb(others: int, n_bursts: int, cn0: float = 42.0) -> float:
    """RMS over bursts of the burst-mean smoothed phase error of PRN 4, divided by the Cramér-Rao
    bound ``1 / (2 pi sqrt(2 L C/N0 T))`` cycles (T: the intervals tracked), with ``others``
    more satellites (38-46 dB-Hz, random Doppler and code phase) in the same samples."""
    rng = np.random.default_rng(11)
    ratios = []
    for _ in range(n_bursts):
        f, tau0 = rng.uniform(-3000, 3000), rng.uniform(0, 1023)
        specs = [(4, f, tau0, rng.uniform(), cn0, None)]
        specs += [(prn, rng.uniform(-3000, 3000), rng.uniform(0, 1023), rng.uniform(), rng.uniform(38, 46), None)
                  for prn in (7, 9, 12, 17, 21, 28, 30)[:others]]
        z, t, truth = _burst(rng, specs)
        # aided: SV time known, so one candidate bit edge (19.5 ms in; the bit does not flip)
        req = TrackRequest(0, 4, f + rng.normal(0, 3), tau0 + rng.normal(0, 0.05), 5.0, 0.1, 0.0, 5.0, 0.0005)
        r = track_burst([z], [code_noise_variance(z, FS)], FS, F_L1_HZ, [req], TrackingParams())[0]
        inside = r.t_rel_s <= t[-1]
        err = r.state[inside, 0] - np.interp(r.t_rel_s[inside], t, truth[0][0])
        err -= 0.5 * np.round(2 * np.median(err))
        crb = 1 / (2 * np.pi * np.sqrt(2 * TWO_BIT_LOSS * 10 ** (cn0 / 10) * (r.t_rel_s[-1] - r.t_rel_s[0])))
        ratios.append(np.mean(err) / crb)
    return float(np.sqrt(np.mean(np.square(ratios))))


def test_burst_mean_phase_reaches_the_cramer_rao_bound_on_one_satellite() -> None:
    """The per-burst tracker is close to efficient: 1.18x the bound on these 120 bursts at
    42 dB-Hz, 1.12x over 600 (the RMS of n normalised errors scatters by ~1/sqrt(2n)). The
    default bank's taps at +-0.18 and +-0.54 chip straddle the peak and see 0.82 of the
    information a tap on it would: 1 / sqrt(0.82) = 1.10."""
    assert 0.9 < _burst_mean_phase_error_over_crb(0, 120) < 1.3


def test_other_satellites_in_the_samples_cost_little() -> None:
    """With 7 more satellites (38-46 dB-Hz) in the same samples: 1.21x the thermal bound on these
    80 bursts, 1.21x over 600 against 1.12x alone; C/A cross-correlation adds at most ~8%."""
    assert _burst_mean_phase_error_over_crb(7, 80) < 1.45
