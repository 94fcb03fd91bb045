"""LMA discriminator: recovers injected offsets on an ideal bank; its covariance matches its scatter."""
from __future__ import annotations

import numpy as np
import pytest

from spin_att_nodes.gnss.correlators import code_autocorrelation, replica_gram
from spin_att_nodes.gnss.discriminator import lma_fit, model

P = 4
SUB_MID = (np.arange(P) + 0.5) * 0.25e-3 - 0.5e-3
TP = 0.25e-3
OFFS = np.array([-0.54, -0.18, 0.18, 0.54])
RHO = code_autocorrelation(7)


def _ideal(amp: float, phase_cycles: float, df: float, dtau: float) -> np.ndarray:
    a = amp * np.exp(2j * np.pi * phase_cycles)
    return model(np.array([a.real, a.imag, df, dtau]), SUB_MID, TP, OFFS, RHO)[0]


@pytest.mark.parametrize("df, dtau, phase", [(37.0, 0.05, 0.21), (-120.0, -0.12, -0.4), (5.0, 0.3, 0.49)])
def test_recovers_injected_offsets_on_ideal_bank(df: float, dtau: float, phase: float) -> None:
    bank = _ideal(9.0, phase, df, dtau)
    # Levenberg-Marquardt from the bank centre converges to the injected point
    r = lma_fit(bank, SUB_MID, TP, OFFS, RHO, 0.0, 0.0, iterations=20)
    assert r.doppler_offset_hz == pytest.approx(df, abs=1e-6)
    assert r.code_offset_chips == pytest.approx(dtau, abs=1e-9)
    assert (r.phase_cycles - phase + 0.5) % 1.0 - 0.5 == pytest.approx(0.0, abs=1e-9)
    assert r.amplitude == pytest.approx(9.0, rel=1e-9)
    # one Gauss-Newton step from a start 0.01 chip off (same linear piece of R) removes > 99 %
    # of the error (the model is bilinear in a and dtau, so one step is not exact)
    one = lma_fit(bank, SUB_MID, TP, OFFS, RHO, df, dtau + 0.01, iterations=1)
    assert abs(one.code_offset_chips - dtau) < 1e-4
    assert one.valid


def test_covariance_matches_monte_carlo_scatter() -> None:
    rng = np.random.default_rng(2)
    n = 4000
    bank = np.repeat(_ideal(4.5, 0.1, 20.0, 0.07)[None], n, axis=0)  # 40 dB-Hz in 1 ms
    # noise of S[p, :] has covariance G / P per real component, independent between sub-blocks
    chol = np.linalg.cholesky(replica_gram(OFFS, RHO) / P)
    noise = (rng.standard_normal((n, P, 4)) + 1j * rng.standard_normal((n, P, 4))) @ chol.T
    r = lma_fit(bank + noise, SUB_MID, TP, OFFS, RHO, np.full(n, 20.0), np.full(n, 0.07), iterations=1)
    err = np.stack([r.doppler_offset_hz - 20.0, r.code_offset_chips - 0.07,
                    (r.phase_cycles - 0.1 + 0.5) % 1.0 - 0.5, r.amplitude - 4.5], axis=-1)
    for i in range(4):
        nees = np.mean(err[:, i] ** 2 / r.covariance[:, i, i])
        assert 0.85 < nees < 1.2, (i, nees)
    # the start-point amplitude is unbiased in power: E|a|^2 = |A|^2 + its noise variance
    power = np.mean(np.abs(r.start_amplitude) ** 2 - r.start_noise_var)
    assert power == pytest.approx(4.5**2, rel=0.03)
