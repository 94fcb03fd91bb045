"""The differential carrier-phase measurement model, Eq. (9), and its ambiguity structure.

    lambda dphi_AB = los_eci^T A^T(q(t)) b_AB + delta_rho0 + lambda dn_p + w

* :func:`predict_single_diff` evaluates the geometric term and its Jacobian with respect to the
  body-frame attitude error at t0 and the rate error at t0 (``dtheta0``, ``domega0``),
  through the dynamics sensitivities of :mod:`.dynamics`; with the antennas' calibrations
  (ANTEX, :class:`..gnss.antex.SingleDiffPhaseCentre`) it adds their differential phase-centre
  offset and variation along the body-frame line of sight, which only the batch knows.
* For fixed (q0, omega0) the residual is linear in (delta_rho0, dn): one real bias common to
  every arc and one integer per arc. :func:`fix_arc_integers` solves that integer least-squares
  problem exactly and vectorised over many candidates: an arc's samples enter only through
  their weighted mean (the within-arc scatter does not depend on the integers), and with
  ``x = delta_rho0 / lambda`` every integer is ``round(u_p - x)``, so the cost is a periodic
  piecewise quadratic in the single real ``x`` whose pieces are enumerated after one sort.
  It is the same ILS optimum LAMBDA finds (tests compare the two).
* :func:`best_sample`, :func:`reduce_arc`: the smoother's samples inside one burst share most
  of their data, so their errors are correlated; an arc is reduced to one measurement, its
  best sample (errors fully correlated) or the generalised-least-squares estimate of its value
  at the weighted mean time under an exponential correlation model.
* :func:`float_ambiguities` is the paper's QR step, eliminating delta_rho0 from
  ``R_a [A_drho0 A_n]`` (Eq. 14), done in closed form for this design: the float integers
  relative to the reference arc and their covariance, the input of LAMBDA.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spin_att_nodes import aot
from spin_att_nodes.attitude import dynamics
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.gnss.antex import SingleDiffPhaseCentre

kernels = aot.kernels("spin_att_nodes.attitude.kernels")
"""The compiled loops of :mod:`.attitude.kernels`: built ahead of time, or numba's JIT (:mod:`spin_att_nodes.aot`)."""

Array = NDArray[np.float64]


def best_sample(t_s: Array, z_m: Array, sigma_m: Array, correlation_time_s: float = math.inf) -> tuple[float, float, float]:
    """One measurement for one arc whose sample errors are (nearly) fully correlated: the sample
    with the smallest sigma, ``(t_i, z_i, sigma_i)`` (``correlation_time_s`` is not used).

    A smoother's errors within a short burst are close to a low-order polynomial of time, so
    the other samples add almost nothing to the arc's value; one sample is the honest choice.
    """
    i = int(np.argmin(sigma_m))
    return float(t_s[i]), float(z_m[i]), float(sigma_m[i])


def correlated_mean(t_s: Array, z_m: Array, sigma_m: Array, correlation_time_s: float = math.inf) -> tuple[float, float, float]:
    """One measurement for one arc whose sample errors are fully correlated (``e_i = sigma_i u``):
    the ``1/sigma^2``-weighted mean ``(t_w, z_w, sigma_w)`` (``correlation_time_s`` is not used).

    With weights ``w_i`` summing to 1 the mean's error is ``sum_i w_i sigma_i u``, so its honest
    sigma is ``sigma_w = sum_i w_i sigma_i`` (>= the smallest sigma: averaging fully correlated
    errors gains nothing on paper); where the errors are not quite fully correlated (a random
    slope across the burst, say) the mean still averages part of them out, and the sigma stays
    conservative. ``z_w`` estimates the arc's value at ``t_w`` exactly for a signal linear over
    the arc.
    """
    w = 1.0 / sigma_m**2
    w = w / w.sum()
    return float(w @ t_s), float(w @ z_m), float(w @ sigma_m)


def reduce_arc(t_s: Array, z_m: Array, sigma_m: Array, correlation_time_s: float) -> tuple[float, float, float]:
    """One measurement for one arc: ``(t_w, z_w, sigma_w)``.

    The errors of the samples (times increasing) are modelled as
    ``cov_ij = sigma_i sigma_j exp(-|t_i - t_j| / tau)`` (independent for tau = 0). With
    ``w = C^-1 1 / (1^T C^-1 1)``: ``z_w = w^T z`` estimates the arc's value at ``t_w = w^T t``
    (exactly for a signal linear over the arc; Eq. 9's curvature over a 23 ms burst is ~1e-4
    of the noise) and ``sigma_w^2 = 1 / (1^T C^-1 1)``.

    The correlation is Markov (``rho_i = exp(-(t_{i+1} - t_i) / tau)`` links neighbours), so
    ``C^-1 = D^-1 A^T A D^-1`` with the innovation rows ``A``: ``(A x)_0 = x_0``,
    ``(A x)_i = (x_i - rho_{i-1} x_{i-1}) / sqrt(1 - rho_{i-1}^2)``; no matrix is factored.
    """
    t = np.asarray(t_s, dtype=float)
    rho = np.exp(-np.diff(t) / correlation_time_s) if correlation_time_s > 0.0 else np.zeros(t.size - 1)
    s = np.sqrt(1.0 - rho**2)
    u = 1.0 / sigma_m  # D^-1 1
    g = np.concatenate([u[:1], (u[1:] - rho * u[:-1]) / s])  # A D^-1 1
    lam_u = g / np.concatenate([[1.0], s])  # A^T g, diagonal part
    lam_u[:-1] -= rho / s * g[1:]  # A^T g, sub-diagonal part
    c_inv_1 = lam_u * u
    var = 1.0 / c_inv_1.sum()
    w = c_inv_1 * var
    return float(w @ t), float(w @ z_m), math.sqrt(var)


def geometric_term(los_body: Array, baseline_body_m: Array,
                   phase_centre: SingleDiffPhaseCentre | None = None) -> tuple[Array, Array]:
    """Eq. (9)'s geometric term at body-frame lines of sight ``e = A(q(t)) los`` (..., 3):
    ``h = e . b_AB`` plus, with the antennas' calibrations (ANTEX), their differential PCO and
    PCV along ``e`` (:meth:`..gnss.antex.SingleDiffPhaseCentre.single_diff_m`); and ``dh /
    ddtheta(t)`` (..., 3) for a body-frame rotation error (``e -> e + e x dtheta``):
    ``b x e`` plus the calibration's gradient. The batch (:func:`predict_single_diff`) and the
    smoother (:mod:`.smoother`) both predict through it."""
    h = np.sum(los_body * baseline_body_m, axis=-1)
    g = np.cross(baseline_body_m, los_body)
    if phase_centre is not None:
        h = h + phase_centre.single_diff_m(los_body)
        g = g + phase_centre.gradient_m(los_body)
    return h, g


def predict_single_diff(
    q0: Array,
    prop: dynamics.Propagation,
    time_index: NDArray[np.int64],
    time_shift_s: Array,
    los_eci: Array,
    baseline_body_m: Array,
    phase_centre: SingleDiffPhaseCentre | None = None,
) -> tuple[Array, Array]:
    """Geometric term of Eq. (9) and its Jacobian for candidates ``q0`` (K, 4).

    Args:
        q0: attitude at t0 per candidate, (K, 4).
        prop: propagation with leading axis K on the node times.
        time_index: (M,) the node of each measurement in ``prop.t_s``.
        time_shift_s: (M,) measurement time minus its node time (small, see
            :func:`.dynamics.advance`).
        los_eci: (M, 3) unit lines of sight rocket -> satellite.
        baseline_body_m: (M, 3) baseline b_AB = r_A - r_B in body.
        phase_centre: the antennas' calibrations (ANTEX), or None (uncalibrated): their
            differential PCO and PCV along the body-frame line of sight ``A(q(t)) los`` join
            ``h`` and its gradient joins ``dh/ddtheta(t)``.

    Returns:
        h (K, M) in m and H (K, M, 6) = dh / d(dtheta0, domega0), with
        ``dh/ddtheta(t) = (b x A(q(t)) los)^T`` chained through ``Phi_tt`` and ``Phi_tw``.
    """
    p, phi_tt, phi_tw = dynamics.advance(prop, time_index, time_shift_s)
    q_t = quat.multiply(q0[:, None, :], p)
    h, g = geometric_term(quat.rotate_eci_to_body(q_t, los_eci[None]), baseline_body_m, phase_centre)
    h_theta = np.einsum("kmi,kmij->kmj", g, phi_tt)
    h_omega = np.einsum("kmi,kmij->kmj", g, phi_tw)
    return h, np.concatenate([h_theta, h_omega], axis=-1)


@dataclass(frozen=True)
class ArcIntegerFix:
    """ILS solution of ``r = delta_rho0 + lambda n_arc + w`` per candidate (K leading)."""

    delta_rho0_m: Array
    """(K,) common bias, m, including the reference arc's integer."""
    integers: NDArray[np.int64]
    """(K, P) integers relative to the reference arc (its entry is 0)."""
    residual_m: Array
    """(K, M) ``r - delta_rho0 - lambda n``."""
    cost: Array
    """(K,) weighted sum of squared residuals (chi-square units)."""


def fix_arc_integers(
    residual_m: Array, weight_m2: Array, arc_index: NDArray[np.int64], n_arcs: int, reference_arc: int, wavelength_m: float
) -> ArcIntegerFix:
    """Exact ILS of the bias + per-arc integers for each row of ``residual_m`` (K, M).

    ``weight_m2`` (M,) is ``1 / sigma^2``. Minimises ``sum_i w_i (r_i - delta_rho0 - lambda n_arc(i))^2``
    over the real ``delta_rho0`` and the integers, see the module docstring; the integers are
    returned relative to ``reference_arc``, whose integer is absorbed into delta_rho0 (Eq. 9).

    Per candidate: the arcs' weighted means ``u_p`` in cycles, the breakpoints
    ``y_p = (u_p - 1/2) mod 1`` sorted, and on each segment between two of them the optimal ``x``
    (clipped to the segment) and its cost; the best segment gives ``n_p = round(u_p - x)``, then
    ``delta_rho0`` is the weighted mean of ``r - lambda n``. Compiled (:func:`.kernels.fix_rows`):
    the weighted sums run in a loop where numpy handed them to BLAS, so the results differ from
    a numpy evaluation by rounding (~1e-16 relative), the integers not at all.
    """
    r = np.ascontiguousarray(np.atleast_2d(residual_m), dtype=np.float64)
    k_cand = r.shape[0]
    drho0, cost = np.empty(k_cand), np.empty(k_cand)
    ints = np.empty((k_cand, n_arcs), dtype=np.int64)
    res = np.empty_like(r)
    kernels.fix_rows(r, np.ascontiguousarray(weight_m2, dtype=np.float64), np.ascontiguousarray(arc_index, dtype=np.int64),
                     int(n_arcs), int(reference_arc), float(wavelength_m), drho0, ints, res, cost)
    return ArcIntegerFix(drho0, ints, res, cost)


def float_ambiguities(
    residual_m: Array, sigma_m: Array, arc_index: NDArray[np.int64], n_arcs: int, reference_arc: int, wavelength_m: float
) -> tuple[Array, Array, float]:
    """The QR elimination of delta_rho0 from Eq. (14), in closed form: float integers of the
    non-reference arcs relative to the reference arc, their covariance, the float cost.

    The design ``[1, lambda e_p]`` (a bias column and one indicator column per non-reference
    arc) makes the arcs' weighted means ``rbar_p`` (weights ``W_p = sum 1/sigma^2``) sufficient:
    ``n_hat_p = (rbar_p - rbar_ref) / lambda`` and, after eliminating the bias (Sherman-Morrison
    on the diagonal-plus-rank-one information), ``Q = (diag(1 / W_p) + 1 / W_ref) / lambda^2``;
    the float cost is the within-arc scatter. Arcs in increasing index order, reference left out.
    """
    w = 1.0 / sigma_m**2
    w_arc = np.bincount(arc_index, weights=w, minlength=n_arcs)
    r_bar = np.bincount(arc_index, weights=w * residual_m, minlength=n_arcs) / w_arc
    float_cost = float(np.sum(w * (residual_m - r_bar[arc_index]) ** 2))
    others = np.array([p for p in range(n_arcs) if p != reference_arc], dtype=np.int64)
    n_hat = (r_bar[others] - r_bar[reference_arc]) / wavelength_m
    q_n = (np.diag(1.0 / w_arc[others]) + 1.0 / w_arc[reference_arc]) / wavelength_m**2
    return n_hat, q_n, float_cost
