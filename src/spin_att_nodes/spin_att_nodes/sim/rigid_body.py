"""Truth rotational dynamics of the spinning sub-payload: Euler's equations plus a dissipation torque.

State: ``q`` (orientation of body in eci, conventions of :mod:`spin_att_nodes.attitude.quaternion`)
and ``omega`` (body rates w.r.t. eci, in body, rad/s).

* Kinematics, Eq. (10): ``q_dot = 1/2 q (x) [omega, 0]``.
* Dynamics, Eq. (11) plus a torque: ``J omega_dot = -omega x (J omega) + tau``.
* Dissipation: ``tau = -c (omega - (omega . h) h / |h|^2)`` with ``h = J omega`` (body). ``tau`` is
  normal to ``h``, so ``|h|`` is conserved (``d|h|^2/dt = 2 h . tau = 0``), and
  ``dE/dt = omega . tau = -c |omega_perp|^2 <= 0``: the rotational energy decays at fixed ``|h|``,
  which for a minor-axis spinner makes the coning (nutation) angle grow, the energy-sink
  behaviour of boom dissipation on MICA. The paper's estimator uses the torque-free model, so
  the truth is deliberately not exactly torque-free. With ``c = 0`` the motion is torque-free.

Integrated with an 8th-order Dormand-Prince scheme (rtol 1e-12) and evaluated from its dense
output.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from spin_att_nodes.attitude import quaternion as quat

Array = NDArray[np.float64]


def derivative(y: Array, inertia_kg_m2: Array, dissipation_kg_m2_s: float) -> Array:
    """Time derivative of ``y = [q (4), omega (3)]``, Eqs. (10)-(11) plus the damping torque."""
    q, omega = y[:4], y[4:]
    h = inertia_kg_m2 * omega
    tau = -dissipation_kg_m2_s * (omega - (omega @ h) / (h @ h) * h)
    # omega x h with numpy.cross's operations (products, then their difference), without its
    # per-call overhead (the integrator calls this thousands of times)
    cross = np.array([omega[1] * h[2] - omega[2] * h[1], omega[2] * h[0] - omega[0] * h[2],
                      omega[0] * h[1] - omega[1] * h[0]])
    omega_dot = (-cross + tau) / inertia_kg_m2
    q_dot = 0.5 * quat.multiply(q, np.concatenate([omega, [0.0]]))
    return np.concatenate([q_dot, omega_dot])


def align_quaternion(u: ArrayLike, w: ArrayLike) -> Array:
    """The smallest rotation ``q`` with ``R(q) u_hat = w_hat``."""
    u_hat = np.asarray(u, dtype=float) / np.linalg.norm(u)
    w_hat = np.asarray(w, dtype=float) / np.linalg.norm(w)
    axis = np.cross(u_hat, w_hat)
    s, c = np.linalg.norm(axis), float(u_hat @ w_hat)
    if s < 1e-12:
        if c > 0.0:
            return np.array([0.0, 0.0, 0.0, 1.0])
        perp = np.cross(u_hat, [1.0, 0.0, 0.0] if abs(u_hat[0]) < 0.9 else [0.0, 1.0, 0.0])
        return quat.from_rotation_vector(np.pi * perp / np.linalg.norm(perp))
    return quat.from_rotation_vector(axis / s * np.arctan2(s, c))


def initial_state(
    inertia_kg_m2: ArrayLike, spin_rate_hz: float, coning_rad: float, h_dir_eci: ArrayLike, spin_phase_rad: float
) -> tuple[Array, Array]:
    """``(q0, omega0_body)``: spin ``2 pi f`` about body z, body z at ``coning_rad`` from ``h``.

    The transverse rate lies along body x: ``tan(coning) = J_x omega_x / (J_z omega_z)``. The
    spin phase rotates the whole body about ``h`` (eci).
    """
    j = np.asarray(inertia_kg_m2, dtype=float)
    omega_z = 2.0 * np.pi * spin_rate_hz
    omega0 = np.array([j[2] * omega_z * np.tan(coning_rad) / j[0], 0.0, omega_z])
    h_body = j * omega0
    h_eci = np.asarray(h_dir_eci, dtype=float)
    h_eci = h_eci / np.linalg.norm(h_eci)
    q_spin = quat.from_rotation_vector(spin_phase_rad * h_eci)
    return quat.normalize(quat.multiply(q_spin, align_quaternion(h_body, h_eci))), omega0


class RigidBodyTruth:
    """The true attitude history between ``t0_s`` and ``t1_s`` (either order), from ``(q0, omega0)`` at ``t0_s``."""

    def __init__(
        self,
        t0_s: float,
        t1_s: float,
        q0: ArrayLike,
        omega0_body_rad_s: ArrayLike,
        inertia_kg_m2: ArrayLike,
        dissipation_kg_m2_s: float,
    ) -> None:
        self.t0_s, self.t1_s = float(t0_s), float(t1_s)
        self.inertia_kg_m2 = np.asarray(inertia_kg_m2, dtype=float)
        self.dissipation_kg_m2_s = float(dissipation_kg_m2_s)
        y0 = np.concatenate([quat.normalize(np.asarray(q0, dtype=float)), np.asarray(omega0_body_rad_s, dtype=float)])
        sol = solve_ivp(
            lambda _t, y: derivative(y, self.inertia_kg_m2, self.dissipation_kg_m2_s),
            (self.t0_s, self.t1_s),
            y0,
            method="DOP853",
            rtol=1e-12,
            atol=1e-13,
            dense_output=True,
        )
        if not sol.success or sol.sol is None:
            raise RuntimeError(f"rigid body integration failed: {sol.message}")
        self._sol = sol.sol

    def state(self, t_s: ArrayLike) -> tuple[Array, Array]:
        """``(q (N, 4), omega_body (N, 3))`` at times inside ``[t0_s, t1_s]``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        lo, hi = min(self.t0_s, self.t1_s), max(self.t0_s, self.t1_s)
        if np.any(t < lo - 1e-9) or np.any(t > hi + 1e-9):
            raise ValueError(f"rigid body: time outside the integrated span [{self.t0_s}, {self.t1_s}] s")
        y = self._sol(t).T
        return quat.normalize(y[:, :4]), y[:, 4:]

    def energy_j(self, omega_body: Array) -> Array:
        """Rotational kinetic energy ``1/2 omega^T J omega``, J."""
        return 0.5 * np.sum(self.inertia_kg_m2 * omega_body**2, axis=-1)

    def momentum_eci(self, q: Array, omega_body: Array) -> Array:
        """Angular momentum ``R(q) J omega`` in eci, kg m^2/s."""
        return quat.rotate_body_to_eci(q, self.inertia_kg_m2 * omega_body)


class MisalignedBody:
    """The body frame of a rigid body whose principal axes are not the body axes.

    ``q_body_eci = q_principal_eci (x) q_m`` and ``omega_body = R(q_m)^T omega_principal`` for
    ``v_principal = R(q_m) v_body``: the true inertia tensor in body then has products of
    inertia (:meth:`spin_att_nodes.sim.world.World.inertia_body_kg_m2`).
    """

    def __init__(self, principal: RigidBodyTruth, body_from_principal: ArrayLike) -> None:
        self.principal = principal
        self.q_m = quat.normalize(np.asarray(body_from_principal, dtype=float))
        self._r = quat.rotation_matrix(self.q_m)

    def state(self, t_s: ArrayLike) -> tuple[Array, Array]:
        """``(q_body_eci (N, 4), omega_body (N, 3))``."""
        q, w = self.principal.state(t_s)
        if not np.any(self.q_m[:3]):
            return q, w  # no misalignment: the principal frame itself, bit for bit
        return quat.normalize(quat.multiply(q, self.q_m)), w @ self._r
