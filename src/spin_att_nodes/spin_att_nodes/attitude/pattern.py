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

import functools
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes import aot

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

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


def _columns(degree: int, min_degree: int) -> tuple[IntArray, IntArray, NDArray[np.bool_], Array]:
    """Degree ``l``, order ``|m|``, ``m >= 0`` and ``N_lm`` of each column of :func:`real_harmonics`."""
    lm = [(lv, m) for lv in range(min_degree, degree + 1) for m in range(-lv, lv + 1)]
    deg = np.array([lv for lv, _ in lm], dtype=np.int64)
    order = np.array([abs(m) for _, m in lm], dtype=np.int64)
    norm = np.array([math.sqrt((2 * lv + 1) * (1 if m == 0 else 2) * math.factorial(lv - abs(m)) / math.factorial(lv + abs(m)))
                     for lv, m in lm], dtype=float)
    return deg, order, np.array([m >= 0 for _, m in lm], dtype=bool), norm


_COLUMNS = functools.lru_cache(maxsize=8)(_columns)


def _harmonics(u: Array, deg: IntArray, order: IntArray, cosine: NDArray[np.bool_], norm: Array, coefficients_m: Array,
               y: Array, grad: Array, q: Array, re: Array, im: Array) -> None:
    """Fill ``y`` (N, n) with ``Y_lm`` at the unit rows ``u`` (N, 3) (the columns ``deg``,
    ``order = |m|``, ``cosine = m >= 0``, ``norm = N_lm``) and, when ``coefficients_m`` has n
    entries, ``grad`` (N, 3) with the gradient on the sphere of ``sum c_lm Y_lm``
    (:func:`pattern_rotation_gradient`); ``q`` (L + 1, L + 2), ``re``, ``im`` (L + 1,) are work space.

    Per row: ``Re w^m``, ``Im w^m`` of ``w = x + i y`` by ``w^m = w^(m-1) w``; ``q_lm`` by
    :func:`_legendre`'s recursion; ``Y = N_lm q_l|m| Re/Im w^|m|``. The gradient (of that extension
    off the sphere, less its radial part): ``d w^m / dx = m w^(m-1)``, ``d w^m / dy = i m w^(m-1)``,
    ``d q_lm / dz = q_l(m+1)`` (:func:`_legendre`). Compiled (:func:`_harmonics_kernel`): scalar
    loops, no array expressions."""
    n_deg = q.shape[0]
    with_grad = coefficients_m.size == deg.size
    for k in range(u.shape[0]):
        x, yy, z = u[k, 0], u[k, 1], u[k, 2]
        re[0], im[0] = 1.0, 0.0
        for m in range(1, n_deg):
            re[m] = re[m - 1] * x - im[m - 1] * yy
            im[m] = re[m - 1] * yy + im[m - 1] * x
        for lv in range(n_deg):
            for m in range(n_deg + 1):
                q[lv, m] = 0.0
        dfact = 1.0
        for m in range(n_deg):
            q[m, m] = dfact  # (2m - 1)!!
            dfact *= 2 * m + 1
            if m + 1 < n_deg:
                q[m + 1, m] = z * (2 * m + 1) * q[m, m]
            for lv in range(m + 2, n_deg):
                q[lv, m] = ((2 * lv - 1) * z * q[lv - 1, m] - (lv + m - 1) * q[lv - 2, m]) / (lv - m)
        g_x, g_y, g_z = 0.0, 0.0, 0.0
        for j in range(deg.size):
            lv, a = deg[j], order[j]
            trig = re[a] if cosine[j] else im[a]
            q_c = norm[j] * q[lv, a]
            y[k, j] = q_c * trig
            if with_grad:
                c = coefficients_m[j]
                g_z += c * norm[j] * q[lv, a + 1] * trig
                if a > 0:
                    g_x += c * q_c * a * (re[a - 1] if cosine[j] else im[a - 1])
                    g_y += c * q_c * a * (-im[a - 1] if cosine[j] else re[a - 1])
        if with_grad:
            radial = g_x * x + g_y * yy + g_z * z
            grad[k, 0], grad[k, 1], grad[k, 2] = g_x - radial * x, g_y - radial * yy, g_z - radial * z


@functools.cache
def _harmonics_kernel() -> Callable[..., None]:
    """:func:`_harmonics` compiled by numba's JIT on first use (cached on disk: later processes load
    it); :func:`_evaluate` calls it through :func:`spin_att_nodes.aot.entry` (built ahead of time
    where ``make setup`` built it)."""
    import numba  # here: only a process that evaluates harmonics on the JIT pays for the import

    return numba.njit(cache=True)(_harmonics)


def _evaluate(u_body: Array, degree: int, min_degree: int, coefficients_m: Array) -> tuple[Array, Array]:
    """:func:`_harmonics` on ``u_body`` (..., 3) made unit rows: ``Y`` (N, n) and the gradient (N, 3)."""
    u = np.asarray(u_body, dtype=float).reshape(-1, 3)
    u = np.ascontiguousarray(u / np.linalg.norm(u, axis=-1, keepdims=True))
    deg, order, cosine, norm = _COLUMNS(degree, min_degree)
    y = np.empty((u.shape[0], deg.size))
    grad = np.zeros((u.shape[0], 3))
    n = max(degree + 1, 1)
    aot.entry(__name__, "_harmonics")(u, deg, order, cosine, norm, np.ascontiguousarray(coefficients_m, dtype=float), y, grad,
                        np.empty((n, n + 1)), np.empty(n), np.empty(n))
    return y, grad


def real_harmonics(u_body: Array, degree: int, min_degree: int = MIN_DEGREE) -> Array:
    """``Y_lm(u)`` for unit vectors ``u_body`` (..., 3): (..., n) columns ordered by l, then m = -l..l."""
    y, _ = _evaluate(u_body, degree, min_degree, np.zeros(0))
    return y.reshape(*np.shape(u_body)[:-1], y.shape[1])


def pattern_rotation_gradient(coefficients_m: Array, u_body: Array, degree: int) -> tuple[Array, Array, Array]:
    """:func:`real_harmonics` ``Y`` (N, n) at ``u_body`` (N, 3), the pattern ``Y c`` (N,) and its
    derivative (N, 3) in a small rotation ``dtheta`` of the line of sight, ``u -> u + u x dtheta``
    (an attitude error in the body frame), m/rad: ``(grad Y c) x u`` with the gradient on the
    sphere analytic (:func:`_harmonics`), where the smoother took forward differences before."""
    c = np.asarray(coefficients_m, dtype=float)
    if c.size != n_coefficients(degree):
        raise ValueError(f"pattern_rotation_gradient: {c.size} coefficients for degree {degree} (want {n_coefficients(degree)})")
    y, grad = _evaluate(u_body, degree, MIN_DEGREE, c)
    return y, y @ c, np.cross(grad, np.asarray(u_body, dtype=float).reshape(-1, 3))


def evaluate(coefficients_m: Array, u_body: Array, degree: int) -> Array:
    """The pattern ``sum c_lm Y_lm(u)`` at ``u_body`` (..., 3), m."""
    return real_harmonics(u_body, degree) @ np.asarray(coefficients_m, dtype=float)
