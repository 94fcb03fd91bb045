"""Vehicle multipath: specular reflections of each satellite's signal from body-fixed flat surfaces.

Image method (e.g. Kaplan & Hegarty, Sec. 6.3): for a flat reflector through point ``p`` with
unit normal ``n`` (toward the antenna side), an antenna at ``r`` at height ``h = (r - p) . n > 0``
and a plane wave from the unit direction ``e`` (antenna -> satellite, ``e . n > 0``), the
reflected ray reaches the antenna as if received at the image point ``r' = r - 2 h n``. It travels
``delta = 2 h (e . n)`` further (``2 h sin(elevation above the plane)``, the two-ray formula), it
arrives from the mirrored direction ``e_r = e - 2 (e . n) n``, and it reflects at the specular
point ``s = r - h n + h (e_t / (e . n))``, ``e_t = e - (e . n) n``: a reflection exists only if ``s``
lies on the surface (within ``radius_m`` of ``p``). Its amplitude relative to the direct ray is
``Gamma g(e_r) / g(e)`` (``g`` the antenna's amplitude gain, :func:`.antennas.gain_db`), and its
carrier is ``delta / lambda`` cycles later plus half a cycle (a conductor's phase reversal).
Everything is in the body frame, so the error repeats with the spin and differs between antennas.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes.sim import antennas as ant
from spin_att_nodes.sim.scenario import Reflector

Array = NDArray[np.float64]
REFLECTION_PHASE_CYCLES = 0.5


@dataclass(frozen=True)
class Reflection:
    """One reflector's ray at the given times: relative amplitude (0 where none) and excess path, m."""

    relative_amplitude: Array
    excess_path_m: Array


def reflect(antenna_body_m: ArrayLike, los_body: ArrayLike, reflector: Reflector, coefficient: float,
            boresight_body: ArrayLike, rolloff_db_at_90_deg: float) -> Reflection:
    """The ray of one flat reflector for an antenna at ``antenna_body_m`` and unit lines of sight
    ``los_body`` (N, 3) (module docstring)."""
    e = np.asarray(los_body, dtype=float)
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    n = np.asarray(reflector.normal_body, dtype=float)
    n = n / np.linalg.norm(n)
    r = np.asarray(antenna_body_m, dtype=float)
    h = float((r - np.asarray(reflector.point_body_m, dtype=float)) @ n)
    en = e @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        spec = (r - h * n) + h * (e - en[:, None] * n) / en[:, None]
    on_surface = np.linalg.norm(spec - np.asarray(reflector.point_body_m, dtype=float), axis=-1) <= reflector.radius_m
    seen = (h > 0.0) & (en > 0.0) & on_surface
    e_r = e - 2.0 * en[:, None] * n
    gain = ant.gain_db(ant.off_boresight_rad(e_r, boresight_body), rolloff_db_at_90_deg) - ant.gain_db(
        ant.off_boresight_rad(e, boresight_body), rolloff_db_at_90_deg)
    amp = np.where(seen, coefficient * 10.0 ** (gain / 20.0), 0.0)
    return Reflection(amp, np.where(seen, 2.0 * h * en, 0.0))
