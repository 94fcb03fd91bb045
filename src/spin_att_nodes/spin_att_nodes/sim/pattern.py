"""Parametric L1 phase-centre model of a patch antenna, per unit (the simulator's default truth).

With ``z = theta / 90 deg`` (``theta`` the off-boresight angle, the ANTEX zenith angle) and ``az``
the antenna-frame azimuth (:func:`spin_att_nodes.gnss.antex.antenna_axes`):

    PCV(theta, az) = p_low z^2 + z^2 (c1 cos az + c2 sin az + c3 cos 2 az + c4 sin 2 az),

zero at boresight; ``p_low`` (``errors.phase_centre.pcv_low_elevation_m``) is the mean pattern of
the antenna type and ``c1..c4`` (drawn per unit, :data:`spin_att_nodes.sim.world.World.pcv_terms_m`)
its unit-to-unit differences, so two antennas of one type differ by a few mm near the horizon
and the pattern does not cancel in the single difference. The PCO is the type's up offset plus a
drawn horizontal part. :func:`pattern_grid` samples the model on an ANTEX grid (5 deg) so that it
can be written with :func:`spin_att_nodes.gnss.antex.write_antex` and used as a correction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.gnss.antex import AntennaPattern

Array = NDArray[np.float64]
GRID_STEP_DEG = 5.0


@dataclass(frozen=True)
class PatchPattern:
    """One unit: PCO (N, E, U) m, mean low-elevation PCV m, and its own terms ``c1..c4`` m
    (:func:`spin_att_nodes.gnss.antex.range_error_m` gives its range error)."""

    pco_neu_m: Array
    pcv_low_elevation_m: float
    terms_m: Array

    def pcv_at_m(self, zenith_deg: ArrayLike, azimuth_deg: ArrayLike) -> Array:
        z2 = (np.asarray(zenith_deg, dtype=float) / 90.0) ** 2
        az = np.radians(np.asarray(azimuth_deg, dtype=float))
        c = self.terms_m
        return z2 * (self.pcv_low_elevation_m + c[0] * np.cos(az) + c[1] * np.sin(az) + c[2] * np.cos(2 * az)
                     + c[3] * np.sin(2 * az))



def pattern_grid(pattern: PatchPattern, antenna_type: str, step_deg: float = GRID_STEP_DEG) -> AntennaPattern:
    """The model on the ANTEX grid: zenith 0..90 deg, azimuth 0..360 deg, both every ``step_deg``."""
    zen = np.arange(0.0, 90.0 + 0.5 * step_deg, step_deg)
    az = np.arange(0.0, 360.0 + 0.5 * step_deg, step_deg)
    return AntennaPattern(antenna_type, np.asarray(pattern.pco_neu_m, dtype=float), zen, az,
                          pattern.pcv_at_m(zen[None, :], az[:, None]))
