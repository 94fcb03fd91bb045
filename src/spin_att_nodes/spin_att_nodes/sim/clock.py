"""Receiver (front-end) clock common to every antenna: bias, drift and oscillator noise.

Two-state clock model (e.g. Brown & Hwang, Sec. 9.3): ``b_dot = d + w_b``, ``d_dot = w_d`` with
white-frequency noise density ``q_b`` (s^2/s) and random-walk-frequency density ``q_d``
(s^2/s^3). It is sampled exactly on a 1 ms grid (discrete covariance
``[[q_b dt + q_d dt^3/3, q_d dt^2/2], [q_d dt^2/2, q_d dt]]``) and interpolated by a cubic
spline, so the bias is a smooth function of receiver time whose derivative is the drift.
``t_receiver = t_gps + bias``: the receiver's sample clock reads ``bias`` seconds ahead.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from spin_att_nodes.sim.scenario import ReceiverClock

Array = NDArray[np.float64]
GRID_STEP_S = 1e-3


class ClockModel:
    """Bias and drift of the receiver clock over ``[t0_gps_s - 1, t1_gps_s + 1]``."""

    def __init__(self, cfg: ReceiverClock, t0_gps_s: float, t1_gps_s: float, rng: np.random.Generator) -> None:
        self.t0_gps_s = float(t0_gps_s) - 1.0
        n = int(np.ceil((t1_gps_s + 1.0 - self.t0_gps_s) / GRID_STEP_S)) + 1
        dt = GRID_STEP_S
        q_b, q_d = cfg.bias_noise_psd_s2_s, cfg.drift_noise_psd_s2_s3
        cov = np.array([[q_b * dt + q_d * dt**3 / 3.0, q_d * dt**2 / 2.0], [q_d * dt**2 / 2.0, q_d * dt]])
        chol = np.linalg.cholesky(cov + 1e-300 * np.eye(2)) if q_b + q_d > 0.0 else np.zeros((2, 2))
        w = rng.standard_normal((n - 1, 2)) @ chol.T
        drift = cfg.drift_s_s + np.concatenate([[0.0], np.cumsum(w[:, 1])])
        bias = cfg.bias_s + np.concatenate([[0.0], np.cumsum(drift[:-1] * dt + w[:, 0])])
        self._spline = CubicSpline(np.arange(n) * dt, bias)

    def bias_s(self, t_s: ArrayLike) -> Array:
        """Clock bias (s) at time ``t_s`` (receiver or GPS time alike: they differ by < 1 ms)."""
        return np.asarray(self._spline(np.asarray(t_s, dtype=float) - self.t0_gps_s))

    def drift_s_s(self, t_s: ArrayLike) -> Array:
        """Clock drift (s/s)."""
        return np.asarray(self._spline(np.asarray(t_s, dtype=float) - self.t0_gps_s, 1))
