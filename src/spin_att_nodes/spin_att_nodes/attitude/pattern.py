"""Real spherical harmonics on the body-frame line of sight: the differential phase pattern.

The smoother (:mod:`.smoother`) models what the two antennas' phase patterns and the vehicle's
multipath add to a single difference as a function of the line of sight in body coordinates,
``u = A(q) los_eci``:

    pattern(u) = sum_{l=2..L} sum_{m=-l..l} c_lm Y_lm(u)

with 4-pi-normalised real harmonics (the geodesists' convention: the mean of ``Y_lm^2`` over the
sphere is 1, so the pattern's RMS over the whole sky is ``sqrt(sum c_lm^2)``), no Condon-Shortley
phase, colatitude from body +z (the boresight) and longitude from body +x:

    Y_lm = N_lm P_l^|m|(cos theta) cos(m phi)   (m >= 0),   N_lm P_l^|m|(cos theta) sin(|m| phi)   (m < 0)
    N_lm = sqrt((2l + 1) (2 - delta_m0) (l - |m|)! / (l + |m|)!)

Degree 0 is a constant, the line bias; degree 1 is ``c . u``, a baseline error ``db . u``
(Eq. 9's own term), which the attitude and baseline absorb: both are left out of the pattern.

Evaluated without angles: ``sin^m(theta) e^{i m phi} = (u_x + i u_y)^m``, and the Legendre
recursion runs on ``P_l^m / sin^m(theta)``, finite at the poles.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

MIN_DEGREE = 2
"""Lowest degree of the pattern (module docstring: 0 is the line bias, 1 a baseline error)."""


def n_coefficients(degree: int, min_degree: int = MIN_DEGREE) -> int:
    """Number of harmonics of degrees ``min_degree..degree``: ``(L + 1)^2 - min_degree^2``."""
    return max(0, (degree + 1) ** 2 - min_degree**2)


def degree_rms_m(rms_m: float, top_degree: int) -> float:
    """RMS over the sky of each degree ``l`` of a pattern of RMS ``rms_m`` whose power is spread
    evenly over the degrees ``2..top_degree`` (equal power per degree, band-limited), m.

    The physics: a reflection whose path excess is ``delta(e) = 2 h (e . n)`` (a surface at
    distance ``h``, :mod:`..sim.reflections`' image method) adds a phase ``~ Gamma sin(k delta)``,
    the imaginary part of a plane wave ``exp(i 2 k h e . n)``; its expansion
    ``sum_l (2l + 1) i^l j_l(2kh) P_l(e . n)`` spreads the reflection's power evenly over the
    ``~(2kh)^2`` harmonics of degrees up to ``2kh`` (``j_l(x)^2`` averages ``1 / (2 x^2)`` for
    ``l < x``) and falls off steeply above. Surfaces at distances spread evenly up to ``h_max``
    (the deck, a mast, fittings) then give each harmonic of degree ``l`` a variance
    ``~ 1/l - 1/L`` (``L = 2 k h_max``), a power per degree ``~ (2l + 1)(1/l - 1/L)``: about 2
    at the low degrees, falling towards ``L``; this spectrum takes it as equal up to ``L``, a
    round form that errs towards the high degrees. The patch antennas' PCV lies in the lowest
    degrees, inside that band. ``top_degree`` is that ``L``. Degrees 0 and 1 are not in the pattern (module docstring): the
    line bias and the baseline error (with its own knowledge prior) are."""
    return rms_m / math.sqrt(max(top_degree - MIN_DEGREE + 1, 1))


def coefficient_sigmas_m(rms_m: float, top_degree: int, degree: int, min_degree: int = MIN_DEGREE) -> Array:
    """(n,) prior 1-sigma of each harmonic of degrees ``min_degree..degree`` (the order of
    :func:`real_harmonics`) under :func:`degree_rms_m`'s spectrum: ``degree_rms / sqrt(2l + 1)``, m."""
    return np.array([degree_rms_m(rms_m, top_degree) / math.sqrt(2 * lv + 1)
                     for lv in range(min_degree, degree + 1) for _ in range(2 * lv + 1)], dtype=float)


def harmonic_names(degree: int, min_degree: int = MIN_DEGREE) -> list[str]:
    """``pattern_l{l}_m{m}`` in the order of :func:`real_harmonics`' columns."""
    return [f"pattern_l{lv}_m{m}" for lv in range(min_degree, degree + 1) for m in range(-lv, lv + 1)]


def real_harmonics(u_body: Array, degree: int, min_degree: int = MIN_DEGREE) -> Array:
    """``Y_lm(u)`` for unit vectors ``u_body`` (..., 3): (..., n) columns ordered by l, then m = -l..l."""
    u = np.asarray(u_body, dtype=float)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    x, y, z = u[..., 0], u[..., 1], u[..., 2]
    xy = (x + 1j * y)[..., None] ** np.arange(degree + 1)  # sin^m theta e^{i m phi}
    # q[l][m] = P_l^m(z) / sin^m(theta), unnormalised, no Condon-Shortley phase.
    q: list[list[Array]] = [[np.zeros_like(z)] * (degree + 1) for _ in range(degree + 1)]
    for m in range(degree + 1):
        q[m][m] = np.full_like(z, float(math.prod(range(1, 2 * m, 2))))  # (2m - 1)!!
        if m + 1 <= degree:
            q[m + 1][m] = z * (2 * m + 1) * q[m][m]
        for lv in range(m + 2, degree + 1):
            q[lv][m] = ((2 * lv - 1) * z * q[lv - 1][m] - (lv + m - 1) * q[lv - 2][m]) / (lv - m)
    cols = []
    for lv in range(min_degree, degree + 1):
        for m in range(-lv, lv + 1):
            a = abs(m)
            norm = math.sqrt((2 * lv + 1) * (1 if a == 0 else 2) * math.factorial(lv - a) / math.factorial(lv + a))
            trig = xy[..., a].real if m >= 0 else xy[..., a].imag
            cols.append(norm * q[lv][a] * trig)
    return np.stack(cols, axis=-1) if cols else np.zeros((*z.shape, 0))


def evaluate(coefficients_m: Array, u_body: Array, degree: int) -> Array:
    """The pattern ``sum c_lm Y_lm(u)`` at ``u_body`` (..., 3), m."""
    return real_harmonics(u_body, degree) @ np.asarray(coefficients_m, dtype=float)
