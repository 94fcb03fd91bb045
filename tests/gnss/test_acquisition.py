"""FFT acquisition: the peak is at the injected code phase and Doppler; the threshold is calibrated."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.gnss.acquisition import acquire, detection_threshold
from spin_att_nodes.gnss.codes import ca_code
from spin_att_nodes.gnss.correlators import baseband

FS = 5.714e6
F_IF = 1.405e6


def _signal(rng: np.random.Generator, prn: int, doppler_hz: float, code0_chips: float, cn0_dbhz: float,
            n: int) -> np.ndarray:
    """Real IF samples, unit noise, ``a d c cos(2 pi f_IF t + 2 pi phi)`` (docs/architecture.md)."""
    t = np.arange(n) / FS
    amp = np.sqrt(4.0 * 10 ** (cn0_dbhz / 10) / FS)
    chips = code0_chips + (1.023e6 + doppler_hz / 1540.0) * t
    carrier = np.cos(2 * np.pi * (F_IF * t + 0.3 + doppler_hz * t))
    return amp * ca_code(prn)[np.floor(chips).astype(int) % 1023] * carrier + rng.standard_normal(n)


@pytest.mark.parametrize("doppler_hz, code0", [(1234.0, 300.3), (-3871.0, 1000.9), (40.0, 0.2)])
def test_peak_at_injected_delay_and_doppler(doppler_hz: float, code0: float) -> None:
    rng = np.random.default_rng(11)
    n = int(0.0228 * FS)
    s = _signal(rng, 7, doppler_hz, code0, 44.0, n) + _signal(rng, 12, -900.0, 50.0, 44.0, n)
    z = baseband(s, FS, F_IF)
    res = acquire(z, FS, [7, 12, 30], np.zeros(3), np.full(3, 5000.0), 20)
    r7, r12, r30 = res
    assert abs(r7.doppler_hz - doppler_hz) < 60.0
    err = (r7.code_phase_chips - code0 + 511.5) % 1023 - 511.5
    assert abs(err) < 0.25
    assert abs(r12.doppler_hz + 900.0) < 60.0
    threshold = detection_threshold(1e-3, 20, r7.n_cells)
    assert r7.metric > 2 * threshold and r12.metric > 2 * threshold
    assert r30.metric < threshold  # PRN 30 is absent


def test_threshold_is_the_gamma_quantile() -> None:
    # one block, one cell: the normalised power is exponential, P(x > t) = exp(-t)
    assert detection_threshold(1e-3, 1, 1) == pytest.approx(-np.log(1e-3), rel=1e-9)
    # the union bound: n cells at p/n each
    assert detection_threshold(1e-3, 1, 10) == pytest.approx(-np.log(1e-4), rel=1e-9)
    assert detection_threshold(1e-3, 20, 4096) < detection_threshold(1e-3, 5, 4096)


def test_noise_only_false_alarm_rate_matches_threshold() -> None:
    rng = np.random.default_rng(3)
    n = int(0.011 * FS)
    metrics = []
    for _ in range(25):
        z = baseband(rng.standard_normal(n), FS, F_IF)
        metrics += [r.metric for r in acquire(z, FS, [1, 2, 3, 4], np.zeros(4), np.full(4, 500.0), 10)]
    cells = acquire(baseband(rng.standard_normal(n), FS, F_IF), FS, [1], np.zeros(1), np.full(1, 500.0), 10)[0].n_cells
    # 100 searches at a 10 % false-alarm threshold: a handful pass; at 1e-3 none should
    assert sum(m > detection_threshold(0.1, 10, cells) for m in metrics) <= 25
    assert sum(m > detection_threshold(1e-3, 10, cells) for m in metrics) == 0


def test_doppler_step_must_divide_one_khz() -> None:
    z = np.zeros(int(0.005 * FS), dtype=np.complex64)
    with pytest.raises(ValueError, match="doppler_step_hz"):
        acquire(z, FS, [1], np.zeros(1), np.full(1, 100.0), 2, doppler_step_hz=300.0)
