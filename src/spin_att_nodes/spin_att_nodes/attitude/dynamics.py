"""Torque-free rigid-body attitude dynamics with sensitivities (Eqs. 10-12).

* Kinematics, Eq. (10): ``q_dot = 1/2 Omega(omega) q = 1/2 q (x) [omega, 0]`` (body rates).
* Euler, Eq. (11): ``J omega_dot = -omega x (J omega)``.
* Eq. (12): ``q(t) = Phi_qq(t, omega0, t0) q0``. The rotation of body(t) relative to body(t0),
  ``p(t)``, depends on ``omega0`` only, and ``q(t) = q0 (x) p(t)``, so ``Phi_qq`` is the
  right-multiplication matrix of ``p(t)`` (:func:`phi_qq`), linear in ``q0`` as the paper says.

Sensitivities use the body-frame error of :mod:`.quaternion` (``q = q_ref (x) exp(dtheta/2)``).
Their variational equations along the reference trajectory are

    dtheta_dot = -[omega x] dtheta + domega
    domega_dot = F(omega) domega,  F = J^-1 ([(J omega) x] - [omega x] J)

so ``dtheta(t) = Phi_tt(t) dtheta0 + Phi_tw(t) domega0`` with ``Phi_tt = A(p(t))`` exactly
(``q0`` enters linearly), and ``Phi_tw``, ``Phi_ww`` integrated with the state by classical RK4.
Every function broadcasts over leading candidate axes of ``omega0`` (``(..., 3)``), so many
LM candidates propagate in one pass over the time grid.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spin_att_nodes import aot
from spin_att_nodes.attitude import quaternion as quat

Array = NDArray[np.float64]

DEFAULT_MAX_STEP_S = 0.1
"""RK4 step bound: at |omega| = 2 rad/s the attitude error over 6 s is ~6e-6 rad (3 um of
single-difference range on a 0.5 m baseline, 0.0003 deg), far below the carrier-phase noise."""


class DynamicsError(ValueError):
    """Bad inertia or time grid."""


def validate_inertia(inertia_kg_m2: ArrayLike) -> Array:
    """Return J as a (3, 3) array; symmetric positive definite or :class:`DynamicsError`."""
    j = np.asarray(inertia_kg_m2, dtype=float)
    if j.size == 3:
        j = np.diag(j.reshape(3))
    if j.shape != (3, 3) or not np.allclose(j, j.T) or np.any(np.linalg.eigvalsh(j) <= 0.0):
        raise DynamicsError("inertia_kg_m2: must be 3 principal moments or a symmetric positive-definite 3x3")
    return j


def euler_omega_dot(omega_rad_s: Array, inertia_kg_m2: Array) -> Array:
    """Eq. (11): ``omega_dot = -J^-1 (omega x J omega)`` for body rates ``(..., 3)``."""
    h = omega_rad_s @ inertia_kg_m2.T
    return -np.cross(omega_rad_s, h) @ np.linalg.inv(inertia_kg_m2).T


def quaternion_rate(q: Array, omega_rad_s: Array) -> Array:
    """Eq. (10): ``q_dot = 1/2 q (x) [omega, 0]`` in [x, y, z, w] order."""
    return 0.5 * quat.multiply(q, np.concatenate([omega_rad_s, np.zeros((*omega_rad_s.shape[:-1], 1))], -1))


@dataclass(frozen=True)
class Propagation:
    """Relative attitude, rate and sensitivities on the requested times (leading axes of omega0)."""

    t_s: Array
    """Times relative to the epoch t0, s, shape (N,)."""
    p: Array
    """Rotation of body(t) relative to body(t0), quaternion (..., N, 4); ``q(t) = q0 (x) p``."""
    omega_rad_s: Array
    """Body rates (..., N, 3)."""
    phi_theta_theta: Array
    """d dtheta(t) / d dtheta0 = A(p(t)), (..., N, 3, 3)."""
    phi_theta_omega: Array
    """d dtheta(t) / d omega0, s, (..., N, 3, 3)."""
    phi_omega_omega: Array
    """d omega(t) / d omega0, (..., N, 3, 3)."""


@dataclass(frozen=True)
class _InertiaTerms:
    """What the RK4 needs of one inertia tensor (:func:`_inertia_terms`)."""

    rows: NDArray[np.int64]
    cols: NDArray[np.int64]
    vals: Array
    j: Array
    j_inv: Array


@lru_cache(maxsize=8)
def _inertia_terms(j_flat: tuple[float, ...]) -> _InertiaTerms:
    """The validated J (3, 3), its inverse and the nonzeros of the packed right-hand side
    (:func:`_sparse_maps`), made once per inertia (an LM iteration propagates with the same J)."""
    j = validate_inertia(np.array(j_flat).reshape(3, 3))
    return _InertiaTerms(*_sparse_maps(*_linear_maps(j)), j, np.asarray(np.linalg.inv(j), dtype=np.float64))


@lru_cache(maxsize=32)
def _time_grid(t_bytes: bytes, max_step_s: float) -> tuple[Array, NDArray[np.int64]]:
    """The RK4 grid of the times ``t`` (float64 bytes): the union of the uniform steps up to
    ``max(t)`` and ``t``, sorted, and the index of each time in it (read-only). Cached: the LM
    propagates the same times at every iteration of a batch (the RK4 kernel only reads the grid)."""
    t = np.frombuffer(t_bytes, dtype=np.float64)
    t_end = float(t.max()) if t.size else 0.0
    n_uniform = int(np.ceil(t_end / max_step_s)) + 1
    grid, inverse = np.unique(np.concatenate([np.linspace(0.0, t_end, n_uniform), t]), return_inverse=True)
    idx = inverse[n_uniform:]
    idx.setflags(write=False)
    return grid, idx


def _linear_maps(j: Array) -> tuple[Array, Array]:
    """The packed right-hand side is ``y_dot = (c + (w @ b).reshape(25, 25)) y``: linear in w.

    With ``y = [q (4), w (3), vec([Phi_tw; Phi_ww]) (18)]``: Eq. (10) is ``q_dot = Omega(w) q``,
    Eq. (11) is ``w_dot = -J^-1 [w x] J w`` and the variational matrix
    ``[[-[w x], I], [0, F(w)]]``, ``F(w) = J^-1 ([(J w) x] - [w x] J)``, are all linear in w.
    Returns ``b`` (3, 625) and ``c`` (25, 25).
    """
    j_inv = np.linalg.inv(j)
    b = np.zeros((3, 25, 25))
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1.0
        ex = quat.cross_matrix(e)
        b[i, :3, :3] = -0.5 * ex
        b[i, :3, 3] = 0.5 * e
        b[i, 3, :3] = -0.5 * e
        b[i, 4:7, 4:7] = -j_inv @ ex @ j
        a = np.zeros((6, 6))
        a[:3, :3] = -ex
        a[3:, 3:] = j_inv @ (quat.cross_matrix(j @ e) - ex @ j)
        b[i, 7:, 7:] = np.kron(a, np.eye(3))
    a_const = np.zeros((6, 6))
    a_const[:3, 3:] = np.eye(3)
    c = np.zeros((25, 25))
    c[7:, 7:] = np.kron(a_const, np.eye(3))
    return b.reshape(3, 625), c


def _sparse_maps(lin_b: Array, lin_c: Array) -> tuple[NDArray[np.int64], NDArray[np.int64], Array]:
    """The nonzero entries of ``c`` and ``b_i`` (:func:`_linear_maps`), in row-major order:
    rows, columns (nnz,) and values (4, nnz) = [c, b_x, b_y, b_z] (63 of the 625 for a diagonal J)."""
    stack = np.concatenate([lin_c[None], lin_b.reshape(3, 25, 25)])
    rows, cols = np.nonzero(np.any(stack != 0.0, axis=0))
    return rows, cols, np.ascontiguousarray(stack[:, rows, cols])


def _rk4(grid: Array, out: Array, rows: NDArray[np.int64], cols: NDArray[np.int64], vals: Array,
         ks: Array, y_stage: Array, c_diss: float, j: Array, j_inv: Array, hv: Array, jh: Array, dperp: Array) -> None:
    """Classical RK4 of ``y_dot = (c + sum_i w_i b_i) y`` (w = y[4:7]) over ``grid``, quaternion
    renormalised after each step: ``out`` (grid, K, 25) holds the states at ``grid[0]`` in
    ``out[0]`` and receives the others; ``ks`` (4, 25) and ``y_stage`` (25,) are scratch.

    With ``c_diss != 0`` the boom dissipation torque ``tau = -c w_perp``, ``w_perp = w - (w . h) h
    / |h|^2``, ``h = J w`` (the rigid-body model of :mod:`spin_att_nodes.sim.rigid_body`) adds
    ``J^-1 tau`` to ``w_dot`` and ``D Phi_ww`` to ``Phi_ww_dot``, ``D = -c J^-1 d w_perp / d w``,
    ``d w_perp / d w = I - 2 h h^T / |h|^2 - r J + 2 r / |h|^2 h (J h)^T``, ``r = (w . h) / |h|^2``
    (``j``, ``j_inv``: J and its inverse; ``hv``, ``jh`` (3,), ``dperp`` (3, 3): scratch).

    The matrix is given by its nonzeros (:func:`_sparse_maps`). Scalar loops for numba
    (:func:`_rk4_kernel`; no array expressions, which multiply its compile time): a step is
    4 x ~70 multiply-adds per candidate, so numpy's per-call overhead (~40 small calls a step)
    was the whole cost.
    """
    for c in range(out.shape[1]):
        for k in range(1, grid.size):
            dt = grid[k] - grid[k - 1]
            for s in range(4):
                h = 0.0 if s == 0 else (dt if s == 3 else 0.5 * dt)
                for i in range(25):
                    y_stage[i] = out[k - 1, c, i] + h * ks[s - 1, i] if s > 0 else out[k - 1, c, i]
                    ks[s, i] = 0.0
                w_x, w_y, w_z = y_stage[4], y_stage[5], y_stage[6]
                for n in range(rows.size):
                    a_ij = vals[0, n] + (w_x * vals[1, n] + w_y * vals[2, n] + w_z * vals[3, n])
                    ks[s, rows[n]] += a_ij * y_stage[cols[n]]
                if c_diss != 0.0:  # the dissipation (docstring), h = J w
                    h_x = j[0, 0] * w_x + j[0, 1] * w_y + j[0, 2] * w_z
                    h_y = j[1, 0] * w_x + j[1, 1] * w_y + j[1, 2] * w_z
                    h_z = j[2, 0] * w_x + j[2, 1] * w_y + j[2, 2] * w_z
                    hh = h_x * h_x + h_y * h_y + h_z * h_z
                    r = (w_x * h_x + w_y * h_y + w_z * h_z) / hh
                    hv[0], hv[1], hv[2] = h_x, h_y, h_z
                    for a in range(3):
                        jh[a] = j[a, 0] * h_x + j[a, 1] * h_y + j[a, 2] * h_z
                    for a in range(3):
                        for b in range(3):
                            dperp[a, b] = (1.0 if a == b else 0.0) - 2.0 * hv[a] * hv[b] / hh - r * j[a, b] \
                                + 2.0 * r / hh * hv[a] * jh[b]
                        ks[s, 4 + a] -= c_diss * (j_inv[a, 0] * (w_x - r * h_x) + j_inv[a, 1] * (w_y - r * h_y)
                                                  + j_inv[a, 2] * (w_z - r * h_z))
                    for a in range(3):
                        for b in range(3):
                            d_ab = -c_diss * (j_inv[a, 0] * dperp[0, b] + j_inv[a, 1] * dperp[1, b] + j_inv[a, 2] * dperp[2, b])
                            for col in range(3):
                                ks[s, 7 + 3 * (3 + a) + col] += d_ab * y_stage[7 + 3 * (3 + b) + col]
            for i in range(25):
                out[k, c, i] = out[k - 1, c, i] + (dt / 6.0) * (ks[0, i] + 2.0 * (ks[1, i] + ks[2, i]) + ks[3, i])
            norm = math.sqrt(out[k, c, 0] ** 2 + out[k, c, 1] ** 2 + out[k, c, 2] ** 2 + out[k, c, 3] ** 2)
            for i in range(4):
                out[k, c, i] /= norm


@lru_cache(maxsize=1)
def _rk4_kernel() -> Callable[..., None]:
    """:func:`_rk4` compiled by numba's JIT on first use (cached on disk: later processes load it);
    the propagation calls it through :func:`spin_att_nodes.aot.entry` (built ahead of time where
    ``make setup`` built it)."""
    import numba  # here: only a process that propagates on the JIT pays for the import

    return numba.njit(cache=True)(_rk4)


def propagate(
    omega0_rad_s: ArrayLike,
    t_s: ArrayLike,
    inertia_kg_m2: ArrayLike,
    max_step_s: float = DEFAULT_MAX_STEP_S,
    dissipation_coefficient_kg_m2_s: float = 0.0,
) -> Propagation:
    """Integrate Eqs. (10)-(11) and the variational equations from t0 = 0 to the times ``t_s``.

    The state of each candidate is packed as ``[p (4), omega (3), [Phi_tw; Phi_ww] (6x3)]`` and
    advanced by classical RK4 (quaternion renormalised after each step).

    Args:
        omega0_rad_s: body rates at t0, (..., 3) (leading axes = independent candidates).
        t_s: non-negative times relative to t0, (N,), any order, repeats allowed.
        inertia_kg_m2: J, (3, 3) or its 3 principal moments.
        max_step_s: RK4 step bound; the grid is the union of the uniform steps and ``t_s``.
        dissipation_coefficient_kg_m2_s: ``c`` of a boom dissipation torque ``-c omega_perp``
            added to Eq. (11) and its variational equation (:func:`_rk4`); 0: torque-free.

    Raises:
        DynamicsError: negative or non-finite times, bad inertia or step.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    return _unpack(t, _integrate(omega0_rad_s, t, inertia_kg_m2, max_step_s, dissipation_coefficient_kg_m2_s))


def _integrate(omega0_rad_s: ArrayLike, t: Array, inertia_kg_m2: ArrayLike, max_step_s: float, c_diss: float) -> Array:
    """The packed states (:func:`propagate`) at the times ``t`` (N,), (..., N, 25)."""
    j = np.asarray(inertia_kg_m2, dtype=float)
    terms = _inertia_terms(tuple((np.diag(j.reshape(3)) if j.size == 3 else j).ravel()))
    if not np.all(np.isfinite(t)) or np.any(t < 0.0):
        raise DynamicsError("t_s: times must be finite and >= 0 (relative to the epoch t0)")
    if not max_step_s > 0.0:
        raise DynamicsError("max_step_s: must be > 0")
    w0 = np.asarray(omega0_rad_s, dtype=float)
    lead = w0.shape[:-1]
    w0 = w0.reshape(-1, 3)
    k_cand = w0.shape[0]
    grid, idx_of_t = _time_grid(np.ascontiguousarray(t, dtype=np.float64).tobytes(), float(max_step_s))

    y0 = np.zeros((k_cand, 25))
    y0[:, 3] = 1.0
    y0[:, 4:7] = w0
    y0[:, 7:].reshape(-1, 6, 3)[:, 3:, :] = np.eye(3)
    out = np.empty((grid.size, k_cand, 25))
    out[0] = y0
    aot.entry(__name__, "_rk4")(grid, out, terms.rows, terms.cols, terms.vals, np.empty((4, 25)), np.empty(25), float(c_diss), terms.j,
                  terms.j_inv, np.empty(3), np.empty(3), np.empty((3, 3)))
    return np.moveaxis(out[idx_of_t], 0, 1).reshape((*lead, t.size, 25))


def _unpack(t: Array, sel: Array) -> Propagation:
    p_t = sel[..., :4]
    m = sel[..., 7:].reshape((*sel.shape[:-1], 6, 3))
    return Propagation(
        t_s=t,
        p=p_t,
        omega_rad_s=sel[..., 4:7],
        phi_theta_theta=quat.dcm_body_eci(p_t),
        phi_theta_omega=m[..., :3, :],
        phi_omega_omega=m[..., 3:, :],
    )


def propagate_two_sided(
    omega0_rad_s: Array, t_s: Array, inertia_kg_m2: Array, max_step_s: float = DEFAULT_MAX_STEP_S,
    dissipation_coefficient_kg_m2_s: float = 0.0,
) -> Propagation:
    """:func:`propagate` for times on both sides of the epoch (t < 0 allowed).

    Euler's equation is quadratic in omega, so the motion backward from t0 is the forward motion
    from ``-omega0``: with ``p'``, ``omega'`` propagated from ``-omega0`` over ``s = -t``,
    ``p(t) = p'(s)``, ``omega(t) = -omega'(s)``, ``Phi_tw(t) = -Phi'_tw(s)``,
    ``Phi_ww(t) = Phi'_ww(s)`` (and ``Phi_tt = A(p)`` as always). A dissipation torque is linear
    in omega (odd), so backward it is the forward motion with ``-c``.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    neg = t < 0.0
    c = dissipation_coefficient_kg_m2_s
    if not neg.any():
        return propagate(omega0_rad_s, t, inertia_kg_m2, max_step_s, c)
    fwd = _integrate(omega0_rad_s, t[~neg], inertia_kg_m2, max_step_s, c)
    bwd = _integrate(-np.asarray(omega0_rad_s), -t[neg], inertia_kg_m2, max_step_s, -c)
    bwd[..., 4:7] *= -1.0  # omega(t) = -omega'(s)
    bwd[..., 7:16] *= -1.0  # Phi_tw(t) = -Phi'_tw(s) (the first 3 rows of the packed 6 x 3)
    packed = np.empty((*fwd.shape[:-2], t.size, 25))
    packed[..., ~neg, :] = fwd
    packed[..., neg, :] = bwd
    return _unpack(t, packed)


def advance(prop: Propagation, index: NDArray[np.int64], dt_s: Array) -> tuple[Array, Array, Array]:
    """``p``, ``Phi_tt``, ``Phi_tw`` at ``prop.t_s[index] + dt_s`` for small ``dt_s`` (~1 ms).

    The rotation over ``dt`` uses the rate at the node, ``p (x) exp(omega dt / 2)`` (error
    ~ |omega_dot| dt^2 / 2, 5e-8 rad for 1 ms at 0.1 rad/s^2); ``Phi_tt = A(p)`` stays exact and
    ``Phi_tw`` takes one Euler step of its variational equation (it only steers the steps).
    Leading candidate axes of ``prop`` are kept: results are (..., M, 4) and (..., M, 3, 3).
    """
    w = prop.omega_rad_s[..., index, :]
    p = quat.multiply(prop.p[..., index, :], quat.from_rotation_vector(w * dt_s[:, None]))
    ptw = prop.phi_theta_omega[..., index, :, :]
    ptw = ptw + dt_s[:, None, None] * (prop.phi_omega_omega[..., index, :, :] - quat.cross_matrix(w) @ ptw)
    return p, quat.dcm_body_eci(p), ptw


def attitude(q0: ArrayLike, prop: Propagation) -> Array:
    """``q(t) = q0 (x) p(t)``, Eq. (12); ``q0`` (..., 4) with the leading axes of the propagation."""
    q0a = np.asarray(q0, dtype=float)
    return quat.multiply(q0a[..., None, :], prop.p)


def phi_qq(prop: Propagation) -> Array:
    """Eq. (12)'s 4x4 ``Phi_qq(t, omega0, t0)`` with ``q(t) = Phi_qq q0`` (right product by p)."""
    px, py, pz, pw = (prop.p[..., i] for i in range(4))
    rows = [
        [pw, pz, -py, px],
        [-pz, pw, px, py],
        [py, -px, pw, pz],
        [-px, -py, -pz, pw],
    ]
    return np.stack([np.stack(r, -1) for r in rows], -2)
