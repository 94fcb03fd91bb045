"""GPS antennas on the spinning body: gain pattern, blockage and RHCP carrier-phase wind-up.

* Gain: ``G(theta) = -rolloff (theta / 90 deg)^2`` dB at off-boresight angle ``theta`` (a patch
  antenna: about -4 dB at 60 deg and -10 dB at 90 deg for ``rolloff = 10``), and no signal at
  all beyond ``blockage_cutoff_deg`` (the rocket body blocks the line of sight).
* Wind-up (Wu et al. 1993, Manuscripta Geodaetica 18; the RTKLIB ``windupcorr`` form): with
  ``k`` the unit vector satellite -> receiver, satellite dipoles ``x_s, y_s`` and receiver
  dipoles ``x_r, y_r`` (body x and y for a boresight along body z),
  ``D_s = x_s - k (k . x_s) - k x y_s``, ``D_r = x_r - k (k . x_r) + k x y_r`` and
  ``dphi = sign(k . (D_s x D_r)) acos(D_s . D_r / (|D_s| |D_r|))``. RTKLIB adds ``dphi / 2 pi``
  cycles to the range-like phase ``L = rho / lambda``; in the project's convention
  ``phi = -rho / lambda`` the wind-up therefore enters as ``-dphi / 2 pi``. The satellite body
  frame is the nominal GPS attitude without yaw steering: z to the Earth's centre, y along
  ``z x v`` (orbit normal), x completing the triad. A spin of the body about ``k`` by one turn
  changes the wind-up by one cycle; for two antennas with the same orientation it is common
  mode and cancels in the single difference.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def off_boresight_rad(los_body: ArrayLike, boresight_body: ArrayLike) -> Array:
    """Angle between the line of sight (antenna -> satellite) and the boresight, rad."""
    los = np.asarray(los_body, dtype=float)
    bore = np.asarray(boresight_body, dtype=float)
    cos = np.sum(los * bore, axis=-1) / (np.linalg.norm(los, axis=-1) * np.linalg.norm(bore))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def gain_db(off_boresight: ArrayLike, rolloff_db_at_90_deg: float) -> Array:
    """Antenna gain relative to boresight, dB."""
    return -rolloff_db_at_90_deg * (np.asarray(off_boresight, dtype=float) / (0.5 * np.pi)) ** 2


def _unit(v: Array) -> Array:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def windup_rad(
    k_sat_to_rx: ArrayLike, rx_x: ArrayLike, rx_y: ArrayLike, sat_pos_m: ArrayLike, sat_vel_m_s: ArrayLike
) -> Array:
    """Wu et al. wind-up angle ``dphi`` in (-pi, pi] (all vectors in one frame, shape (N, 3)), rad.

    Unwrap along time (``numpy.unwrap``) to follow the spin continuously.
    """
    k = _unit(np.asarray(k_sat_to_rx, dtype=float))
    z_s = -_unit(np.asarray(sat_pos_m, dtype=float))
    y_s = _unit(np.cross(z_s, np.asarray(sat_vel_m_s, dtype=float)))
    x_s = np.cross(y_s, z_s)
    x_r = np.asarray(rx_x, dtype=float)
    y_r = np.asarray(rx_y, dtype=float)
    d_s = x_s - k * np.sum(k * x_s, axis=-1, keepdims=True) - np.cross(k, y_s)
    d_r = x_r - k * np.sum(k * x_r, axis=-1, keepdims=True) + np.cross(k, y_r)
    cos = np.sum(d_s * d_r, axis=-1) / (np.linalg.norm(d_s, axis=-1) * np.linalg.norm(d_r, axis=-1))
    sign = np.where(np.sum(k * np.cross(d_s, d_r), axis=-1) < 0.0, -1.0, 1.0)
    return sign * np.arccos(np.clip(cos, -1.0, 1.0))
