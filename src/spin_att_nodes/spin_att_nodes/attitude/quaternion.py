"""Quaternion conventions of the whole project, stated once.

* Component order is ROS's and the paper's: ``q = [x, y, z, w]``, scalar last.
* ``q`` (called ``q_body_eci`` where ambiguity matters) is the orientation of frame ``body`` in
  frame ``eci``, exactly what ROS puts in ``geometry_msgs/Quaternion``: ``v_eci = R(q) v_body``
  with ``R`` the usual Hamilton rotation matrix.
* The paper's attitude matrix is ``A(q) = R(q)^T`` (``dcm_body_eci``): it maps ``eci`` vectors
  into ``body``, A(q) = (w^2 - |v|^2) I + 2 v v^T - 2 w [v x]  (Shuster's form, same components).
* Kinematics, Eq. (10): ``q_dot = 1/2 Omega(omega_body) q`` with
  ``Omega(w) = [[-[w x], w], [-w^T, 0]]``, identical to the Hamilton ``q_dot = 1/2 q (x) [w, 0]``.
* Attitude errors are body-frame small rotations: ``q_est = q_true (x) exp(dtheta_body / 2)``.

All functions broadcast over leading axes (``(..., 4)`` and ``(..., 3)`` arrays).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def normalize(q: Array) -> Array:
    """Return unit quaternions with a non-negative scalar part (a canonical sign)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def multiply(p: Array, q: Array) -> Array:
    """Hamilton product ``p (x) q`` in [x, y, z, w] order (apply q first, then p):
    ``[p_w q_v + q_w p_v + p_v x q_v, p_w q_w - p_v . q_v]``, written out per component (numpy's
    ``cross`` and ``concatenate`` cost more than the arithmetic on the hot paths' small arrays)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    px, py, pz, pw = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qx + qw * px + (py * qz - pz * qy)
    out[..., 1] = pw * qy + qw * py + (pz * qx - px * qz)
    out[..., 2] = pw * qz + qw * pz + (px * qy - py * qx)
    out[..., 3] = pw * qw - (px * qx + py * qy + pz * qz)
    return out


def conjugate(q: Array) -> Array:
    """Quaternion conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:4]], axis=-1)


def cross_matrix(v: Array) -> Array:
    """The cross-product matrix ``[v x]`` so that ``[v x] u = v x u``; shape (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def rotation_matrix(q: Array) -> Array:
    """``R(q)``: maps body coordinates to eci coordinates, ``v_eci = R v_body``."""
    return np.swapaxes(dcm_body_eci(q), -1, -2)


def from_rotation_matrix(r: Array) -> Array:
    """Quaternion with ``rotation_matrix(q) = r`` (Shepperd's method, proper rotations)."""
    tr = float(np.trace(r))
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + r[i, i] - r[j, j] - r[k, k], 1e-300))
        q = np.zeros(4)
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
        q[3] = (r[k, j] - r[j, k]) / s
    return normalize(q)


def dcm_body_eci(q: Array) -> Array:
    """The paper's attitude matrix ``A(q)``: maps eci coordinates into body (Eq. 9),
    ``(w^2 - |v|^2) I + 2 v v^T - 2 w [v x]``, written out per element (on the hot paths' small
    stacks numpy's per-call cost, not the arithmetic, was the whole cost): element ``(i, j)`` is
    ``(2 v_i) v_j``, plus ``w^2 - |v|^2`` on the diagonal, minus ``(2 w) [v x]_ij`` off it."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    x2, y2, z2, w2 = 2.0 * x, 2.0 * y, 2.0 * z, 2.0 * w
    d = w * w - ((x * x + y * y) + z * z)
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = x2 * x + d
    out[..., 0, 1] = x2 * y - w2 * -z
    out[..., 0, 2] = x2 * z - w2 * y
    out[..., 1, 0] = y2 * x - w2 * z
    out[..., 1, 1] = y2 * y + d
    out[..., 1, 2] = y2 * z - w2 * -x
    out[..., 2, 0] = z2 * x - w2 * -y
    out[..., 2, 1] = z2 * y - w2 * x
    out[..., 2, 2] = z2 * z + d
    return out


def rotate_body_to_eci(q: Array, v_body: Array) -> Array:
    """``v_eci = A(q)^T v_body``."""
    return np.einsum("...ji,...j->...i", dcm_body_eci(q), v_body)


def rotate_eci_to_body(q: Array, v_eci: Array) -> Array:
    """``v_body = A(q) v_eci``."""
    return np.einsum("...ij,...j->...i", dcm_body_eci(q), v_eci)


def from_rotation_vector(theta: Array) -> Array:
    """Unit quaternion of a rotation by ``|theta|`` about ``theta/|theta|`` (exponential map)."""
    theta = np.asarray(theta, dtype=float)
    angle = np.linalg.norm(theta, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 as x -> 0
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([scale * theta, np.cos(half)], axis=-1)


def to_rotation_vector(q: Array) -> Array:
    """Inverse of :func:`from_rotation_vector` (angle in [0, pi])."""
    q = normalize(q)
    v, w = q[..., :3], q[..., 3:4]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return scale * v


def attitude_error_body_rad(q_est: Array, q_true: Array) -> Array:
    """Body-frame rotation vector ``dtheta`` with ``q_est = q_true (x) exp(dtheta/2)``, rad.

    Its z component is the spin-axis (about-z) error; x and y are the transverse error.
    """
    return to_rotation_vector(multiply(conjugate(q_true), q_est))


def random_uniform(rng: np.random.Generator, n: int | None = None) -> Array:
    """Quaternions drawn uniformly from SO(3) (normalised 4-D Gaussians)."""
    shape = (4,) if n is None else (n, 4)
    return normalize(rng.standard_normal(shape))


def same_hemisphere(q: Array) -> Array:
    """Flip signs along a history ``(N, 4)`` so consecutive quaternions have q_i . q_{i+1} >= 0."""
    q = np.array(q, dtype=float)
    flips = np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=1) < 0.0, -1.0, 1.0))
    q[1:] *= flips[:, None]
    return q


def slerp_history(t_hist_s: Array, q_hist: Array, t_s: Array) -> Array:
    """Slerp of a hemisphere-continuous history ``q_hist`` (N, 4) at times ``t_s`` (clamped to its span)."""
    t_s = np.asarray(t_s, dtype=float)
    i = np.clip(np.searchsorted(t_hist_s, t_s) - 1, 0, t_hist_s.size - 2)
    f = np.clip((t_s - t_hist_s[i]) / (t_hist_s[i + 1] - t_hist_s[i]), 0.0, 1.0)[:, None]
    rel = to_rotation_vector(multiply(conjugate(q_hist[i]), q_hist[i + 1]))
    return multiply(q_hist[i], from_rotation_vector(f * rel))
