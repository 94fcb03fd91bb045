"""Receiver (front-end) clock common to every antenna: bias, drift and oscillator noise.

Two-state clock model (e.g. Brown & Hwang, Sec. 9.3): ``b_dot = d + w_b``, ``d_dot = w_d`` with
white-frequency noise density ``q_b`` (s^2/s) and random-walk-frequency density ``q_d``
(s^2/s^3). It is sampled exactly on a 1 ms grid (discrete covariance
``[[q_b dt + q_d dt^3/3, q_d dt^2/2], [q_d dt^2/2, q_d dt]]``) and interpolated by a cubic
spline, so the bias is a smooth function of receiver time whose derivative is the drift.
``t_receiver = t_gps + bias``: the receiver's sample clock reads ``bias`` seconds ahead.

Flicker frequency noise (``S_y(f) = h_-1 / f``, Allan deviation ``sqrt(2 ln 2 h_-1)``) is added
to the drift as a sum of first-order Gauss-Markov processes, one per decade of time constant
from 10 ms to 1000 s, each of variance ``ln(10) h_-1``: the sum of their one-sided spectra
``4 sigma^2 tau / (1 + (2 pi f tau)^2)``, one process per decade, approximates ``h_-1 / f``
between the extreme corner frequencies (e.g. Kasdin 1995, Proc. IEEE 83(5), Sec. V).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.signal import lfilter

from spin_att_nodes.sim.scenario import ReceiverClock

Array = NDArray[np.float64]
GRID_STEP_S = 1e-3
FLICKER_TAUS_S = 10.0 ** np.arange(-2, 4)


def flicker_frequency(h_minus1: float, n: int, dt_s: float, rng: np.random.Generator) -> Array:
    """``n`` samples every ``dt_s`` of flicker fractional-frequency noise (module docstring)."""
    y = np.zeros(n)
    if h_minus1 <= 0.0:
        return y
    sigma = np.sqrt(np.log(10.0) * h_minus1)
    for tau in FLICKER_TAUS_S:
        a = np.exp(-dt_s / tau)
        w = rng.standard_normal(n)
        y += lfilter([sigma * np.sqrt(1.0 - a * a)], [1.0, -a], w, zi=[a * sigma * rng.standard_normal()])[0]
    return y


class ClockModel:
    """Bias and drift of the receiver clock over ``[t0_gps_s - 1, t1_gps_s + 1]``."""

    def __init__(self, cfg: ReceiverClock, t0_gps_s: float, t1_gps_s: float, rng: np.random.Generator,
                 h_minus1: float = 0.0) -> None:
        self.t0_gps_s = float(t0_gps_s) - 1.0
        n = int(np.ceil((t1_gps_s + 1.0 - self.t0_gps_s) / GRID_STEP_S)) + 1
        dt = GRID_STEP_S
        q_b, q_d = cfg.bias_noise_psd_s2_s, cfg.drift_noise_psd_s2_s3
        cov = np.array([[q_b * dt + q_d * dt**3 / 3.0, q_d * dt**2 / 2.0], [q_d * dt**2 / 2.0, q_d * dt]])
        chol = np.linalg.cholesky(cov + 1e-300 * np.eye(2)) if q_b + q_d > 0.0 else np.zeros((2, 2))
        w = rng.standard_normal((n - 1, 2)) @ chol.T
        drift = cfg.drift_s_s + np.concatenate([[0.0], np.cumsum(w[:, 1])]) + flicker_frequency(h_minus1, n, dt, rng)
        bias = cfg.bias_s + np.concatenate([[0.0], np.cumsum(drift[:-1] * dt + w[:, 0])])
        self._spline = CubicSpline(np.arange(n) * dt, bias)

    def bias_s(self, t_s: ArrayLike) -> Array:
        """Clock bias (s) at time ``t_s`` (receiver or GPS time alike: they differ by < 1 ms)."""
        return np.asarray(self._spline(np.asarray(t_s, dtype=float) - self.t0_gps_s))

    def drift_s_s(self, t_s: ArrayLike) -> Array:
        """Clock drift (s/s)."""
        return np.asarray(self._spline(np.asarray(t_s, dtype=float) - self.t0_gps_s, 1))
