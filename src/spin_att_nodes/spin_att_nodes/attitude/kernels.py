"""Compiled inner loops of the attitude batch (numba, scalar loops, compiled code cached on disk).

* :func:`fix_rows`: the exact integer least squares of :func:`.models.fix_arc_integers` (bias +
  one integer per arc, the periodic piecewise quadratic scanned after one sort), one candidate at
  a time. numpy did it in ~25 passes over (K, P) arrays with a sort in between, which was most of
  the random-start screening (K = 2048 draws of ~130 arcs per batch).
* :func:`screen_costs`, :func:`screen_refine`: the screening of the random starts
  (:func:`.batch._screen`), K draws of q0 that share one propagation of the nominal spin: their
  cost (``h = (A(q0) los) . b_t0``, the integer fix of ``z - h``), and the Gauss-Newton steps in
  q0 of the best of them (Jacobian ``b_t0 x A(q0) los``), one draw at a time.
* :func:`lambda_ltdl`, :func:`lambda_reduce`, :func:`lambda_search`: LAMBDA's factorisation,
  decorrelation and Schnorr-Euchner search (:mod:`.lambda_`), the same scalar arithmetic as the
  numpy loops they replace (bit for bit).

Sums follow numpy's order where numpy's is known (pairwise summation of a row, sequential
cumulative sums), so the results differ from the numpy path only where numpy hands a product to
BLAS (the weighted sums ``r @ w``: ~1e-16 relative, see :func:`.models.fix_arc_integers`).

This module imports numba; its users reach it through :func:`spin_att_nodes.aot.kernels` (built
ahead of time where ``make setup`` built them, else this module on first use), so start-up does
not pay for it.
Scalar loops only: array expressions multiply numba's compile time.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
jit = numba.njit(cache=True, nogil=True, error_model="numpy")
"""Division by zero gives inf / nan as in numpy (not Python's ZeroDivisionError), and no checks."""

PAIRWISE_BLOCK = 128
"""numpy's ``PW_BLOCKSIZE``: rows up to this length are summed with 8 accumulators."""


@jit
def _block_sum(a: Array, lo: int, n: int) -> float:
    """numpy's ``pairwise_sum`` of a block of at most :data:`PAIRWISE_BLOCK` elements."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@jit
def pairwise_sum(a: Array, lo: int, n: int) -> float:
    """``a[lo:lo + n].sum()`` in numpy's order (its ``pairwise_sum``: 8 accumulators per block of
    at most :data:`PAIRWISE_BLOCK`, longer runs halved at a multiple of 8 and the halves added),
    so the result is numpy's to the bit. The halving runs on an explicit stack: numba cannot
    cache a recursive function."""
    if n <= PAIRWISE_BLOCK:
        return _block_sum(a, lo, n)
    half = n // 2 - (n // 2) % 8
    if n - half <= PAIRWISE_BLOCK:  # one halving (up to ~2 blocks): no stack
        return _block_sum(a, lo, half) + _block_sum(a, lo + half, n - half)
    f_lo = np.empty(64, dtype=np.int64)
    f_n = np.empty(64, dtype=np.int64)
    f_state = np.zeros(64, dtype=np.int64)
    f_left = np.empty(64)
    top = 0
    f_lo[0], f_n[0] = lo, n
    ret = 0.0
    while top >= 0:
        nn = f_n[top]
        half = nn // 2 - (nn // 2) % 8
        if nn <= PAIRWISE_BLOCK:
            ret = _block_sum(a, f_lo[top], nn)
            top -= 1
        elif f_state[top] == 0:  # left half first
            f_state[top] = 1
            top += 1
            f_lo[top], f_n[top], f_state[top] = f_lo[top - 1], half, 0
        elif f_state[top] == 1:  # left done: the right half
            f_left[top] = ret
            f_state[top] = 2
            top += 1
            f_lo[top], f_n[top], f_state[top] = f_lo[top - 1] + half, nn - half, 0
        else:
            ret = f_left[top] + ret
            top -= 1
    return ret


@jit
def _bucket(y: float, n: int) -> int:
    """The bucket ``floor(y n)`` of ``y`` in [0, 1] among ``n`` (1.0: the last, NaN: the first), monotone in ``y``."""
    return min(int(y * n), n - 1) if y >= 0.0 else 0


@jit
def _argsort_unit(y: Array, work: NDArray[np.int64]) -> NDArray[np.int64]:
    """The order that sorts ``y`` (P,), values in [0, 1] (ties by index: stable), by one bucket
    pass and an insertion sort (expected O(P); ``numpy.argsort``'s quicksort was most of
    :func:`fix_rows`). ``work`` (2 P + 1,) is scratch; the order is its first P entries."""
    n = y.size
    order = work[:n]
    start = work[n:]
    for b in range(n + 1):
        start[b] = 0
    for p in range(n):
        start[_bucket(y[p], n) + 1] += 1
    for b in range(n):
        start[b + 1] += start[b]
    for p in range(n):
        b = _bucket(y[p], n)
        order[start[b]] = p
        start[b] += 1
    for i in range(1, n):  # the buckets are in order: only moves within a bucket
        o = order[i]
        j = i - 1
        while j >= 0 and y[order[j]] > y[o]:
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = o
    return order


@jit
def _fix_row(r: Array, w: Array, arc: NDArray[np.int64], w_arc: Array, w_tot: float, w_sum: float, ref: int,
             lam: float, u: Array, y: Array, t1: Array, t2: Array, order: NDArray[np.int64], ints: NDArray[np.int64],
             res: Array) -> tuple[float, float]:
    """One candidate of :func:`fix_rows`: fills ``ints`` (P,) and ``res`` (M,), returns
    ``(delta_rho0, cost)``; ``u``, ``y``, ``t1``, ``t2``, ``order`` (P,) and ``order``'s
    workspace (2 P + 1,) are scratch."""
    n_arcs = w_arc.size
    for p in range(n_arcs):
        u[p] = 0.0
    for i in range(r.size):
        u[arc[i]] += r[i] * w[i]
    for p in range(n_arcs):
        u[p] = u[p] / w_arc[p] / lam
        v = u[p] - 0.5
        y[p] = v - math.floor(v)  # numpy.mod(v, 1.0) to the bit (both round v - floor(v) once), faster
        t1[p] = w_arc[p] * (y[p] - 0.5)
        t2[p] = w_arc[p] * ((y[p] - 0.5) * (y[p] - 0.5))
    s1_base = pairwise_sum(t1, 0, n_arcs)
    s2_base = pairwise_sum(t2, 0, n_arcs)
    order = _argsort_unit(y, order)
    cum_w = 0.0
    cum_wy = 0.0
    best = math.inf
    x_best = 0.0
    for j in range(n_arcs):
        o = order[j]
        lower = y[order[n_arcs - 1]] - 1.0 if j == 0 else y[order[j - 1]]
        s1 = s1_base + cum_w
        s2 = s2_base + 2.0 * cum_wy
        x = min(max(s1 / w_tot, lower), y[o])
        c = w_tot * (x * x) - 2.0 * x * s1 + s2
        if c < best or j == 0:
            best = c
            x_best = x
        cum_w += w_arc[o]
        cum_wy += w_arc[o] * y[o]
    n_ref = np.rint(u[ref] - x_best)
    for p in range(n_arcs):
        ints[p] = np.int64(np.rint(u[p] - x_best) - n_ref)
    acc = 0.0
    for i in range(r.size):
        acc += (r[i] - lam * ints[arc[i]]) * w[i]
    drho0 = acc / w_sum
    cost = 0.0
    for i in range(r.size):
        res[i] = r[i] - drho0 - lam * ints[arc[i]]
        cost += (res[i] * res[i]) * w[i]
    return drho0, cost


@jit
def _arc_weights(w: Array, arc: NDArray[np.int64], n_arcs: int) -> Array:
    """``bincount(arc, weights=w)`` (sequential, as numpy)."""
    w_arc = np.zeros(n_arcs)
    for i in range(w.size):
        w_arc[arc[i]] += w[i]
    return w_arc


@jit
def fix_rows(r: Array, w: Array, arc: NDArray[np.int64], n_arcs: int, ref: int, lam: float,
             drho0: Array, ints: NDArray[np.int64], res: Array, cost: Array) -> None:
    """:func:`.models.fix_arc_integers` of the K rows of ``r`` (K, M) into ``drho0``, ``cost``
    (K,), ``ints`` (K, P) and ``res`` (K, M)."""
    w_arc = _arc_weights(w, arc, n_arcs)
    w_tot = pairwise_sum(w_arc, 0, n_arcs)
    w_sum = pairwise_sum(w, 0, w.size)
    u, y, t1, t2 = np.empty(n_arcs), np.empty(n_arcs), np.empty(n_arcs), np.empty(n_arcs)
    order = np.empty(2 * n_arcs + 1, dtype=np.int64)
    for k in range(r.shape[0]):
        drho0[k], cost[k] = _fix_row(r[k], w, arc, w_arc, w_tot, w_sum, ref, lam, u, y, t1, t2, order, ints[k], res[k])


@jit
def dcm_body_eci_into(q: Array, a: Array) -> None:
    """:func:`.quaternion.dcm_body_eci` of one quaternion into ``a`` (3, 3), the same arithmetic
    in the same order: ``(w^2 - |v|^2) I + 2 v v^T - 2 w [v x]``. Used by :func:`_screen_draw` and
    :mod:`.mag_hci_kernels` (numba's disk cache does not see edits of a callee in another file:
    after changing this function, clear ``__pycache__`` of ``attitude/``)."""
    vx, vy, vz, qw = q[0], q[1], q[2], q[3]
    d = qw * qw - ((vx * vx + vy * vy) + vz * vz)
    a[0, 0] = 2.0 * vx * vx + d
    a[1, 1] = 2.0 * vy * vy + d
    a[2, 2] = 2.0 * vz * vz + d
    a[0, 1] = 2.0 * vx * vy - 2.0 * qw * -vz
    a[0, 2] = 2.0 * vx * vz - 2.0 * qw * vy
    a[1, 0] = 2.0 * vy * vx - 2.0 * qw * vz
    a[1, 2] = 2.0 * vy * vz - 2.0 * qw * -vx
    a[2, 0] = 2.0 * vz * vx - 2.0 * qw * -vy
    a[2, 1] = 2.0 * vz * vy - 2.0 * qw * vx


@jit
def _screen_draw(q: Array, los: Array, b_t0: Array, z: Array, w: Array, arc: NDArray[np.int64], w_arc: Array,
                 w_tot: float, w_sum: float, ref: int, lam: float, scratch: tuple[Array, Array, Array, Array, Array, Array],
                 order: NDArray[np.int64], ints: NDArray[np.int64], res: Array, jac: Array, want_jac: bool) -> tuple[float, float]:
    """One draw ``q`` (4,) of :func:`screen_rows`: ``A(q)`` as :func:`.quaternion.dcm_body_eci`,
    ``A(q)`` into ``scratch[5]``, ``e = A(q) los``, ``r = z - e . b_t0`` into ``scratch[4]``, its integer fix into ``ints``,
    ``res``; with ``want_jac`` the Jacobian ``b_t0 x e`` into ``jac`` (M, 3). Returns
    ``(delta_rho0, cost)``."""
    u, y, t1, t2, r, a = scratch
    dcm_body_eci_into(q, a)
    a00, a01, a02 = a[0, 0], a[0, 1], a[0, 2]
    a10, a11, a12 = a[1, 0], a[1, 1], a[1, 2]
    a20, a21, a22 = a[2, 0], a[2, 1], a[2, 2]
    for i in range(z.size):
        ex = los[i, 0] * a00 + los[i, 1] * a01 + los[i, 2] * a02
        ey = los[i, 0] * a10 + los[i, 1] * a11 + los[i, 2] * a12
        ez = los[i, 0] * a20 + los[i, 1] * a21 + los[i, 2] * a22
        r[i] = z[i] - ((ex * b_t0[i, 0] + ey * b_t0[i, 1]) + ez * b_t0[i, 2])
        if want_jac:
            jac[i, 0] = b_t0[i, 1] * ez - b_t0[i, 2] * ey
            jac[i, 1] = b_t0[i, 2] * ex - b_t0[i, 0] * ez
            jac[i, 2] = b_t0[i, 0] * ey - b_t0[i, 1] * ex
    return _fix_row(r, w, arc, w_arc, w_tot, w_sum, ref, lam, u, y, t1, t2, order, ints, res)


@jit
def _screen_setup(w: Array, arc: NDArray[np.int64], n_arcs: int, m: int) -> tuple[
        Array, float, float, tuple[Array, Array, Array, Array, Array, Array], NDArray[np.int64]]:
    """The arcs' weights, their sum, the weights' sum and the scratch of :func:`_screen_draw`."""
    w_arc = _arc_weights(w, arc, n_arcs)
    scratch = (np.empty(n_arcs), np.empty(n_arcs), np.empty(n_arcs), np.empty(n_arcs), np.empty(m), np.empty((3, 3)))
    return (w_arc, pairwise_sum(w_arc, 0, n_arcs), pairwise_sum(w, 0, w.size), scratch,
            np.empty(2 * n_arcs + 1, dtype=np.int64))


@jit
def screen_costs(q: Array, los: Array, b_t0: Array, z: Array, w: Array, arc: NDArray[np.int64], n_arcs: int, ref: int,
                 lam: float, cost: Array) -> None:
    """The screening cost J of K draws ``q`` (K, 4) (:func:`.batch._screen`): the integer fix
    (:func:`fix_rows`) of ``z - h`` at ``h = (A(q) los) . b_t0``, into ``cost`` (K,)."""
    w_arc, w_tot, w_sum, scratch, order = _screen_setup(w, arc, n_arcs, z.size)
    ints, res, jac = np.empty(n_arcs, dtype=np.int64), np.empty(z.size), np.empty((0, 3))
    for k in range(q.shape[0]):
        cost[k] = _screen_draw(q[k], los, b_t0, z, w, arc, w_arc, w_tot, w_sum, ref, lam, scratch, order, ints, res, jac,
                               False)[1]


@jit
def _solve3(n: Array, g: Array, x: Array) -> None:
    """``x = n^-1 g`` for a 3 x 3 ``n`` (destroyed; ``g`` too): Gaussian elimination with
    partial pivoting (LAPACK ``gesv``'s pivots, its rounding to ~1e-16)."""
    for c in range(3):
        p = c
        for r in range(c + 1, 3):
            if abs(n[r, c]) > abs(n[p, c]):
                p = r
        if p != c:
            for j in range(3):
                n[c, j], n[p, j] = n[p, j], n[c, j]
            g[c], g[p] = g[p], g[c]
        for r in range(c + 1, 3):
            f = n[r, c] / n[c, c]
            for j in range(c + 1, 3):
                n[r, j] -= f * n[c, j]
            g[r] -= f * g[c]
    for c in range(2, -1, -1):
        acc = g[c]
        for j in range(c + 1, 3):
            acc -= n[c, j] * x[j]
        x[c] = acc / n[c, c]


@jit
def screen_refine(q: Array, los: Array, b_t0: Array, z: Array, w: Array, arc: NDArray[np.int64], n_arcs: int, ref: int,
                  lam: float, steps: int, max_step_rad: float, cost: Array) -> None:
    """``steps`` Gauss-Newton steps in q0 alone of each draw ``q`` (K, 4) (in place) from its
    cost J (:func:`.batch._screen`): the normal equations of the Jacobian ``b_t0 x A(q) los``
    with delta_rho0 eliminated (integers held), ``N += 1e-9 tr(N) I``, the step limited to
    ``max_step_rad``, ``q <- q (x) exp(step / 2)`` kept only where J drops; ``cost`` (K,) gets
    each draw's final J."""
    m = z.size
    w_arc, w_tot, w_sum, scratch, order = _screen_setup(w, arc, n_arcs, m)
    ints, res, jac = np.empty(n_arcs, dtype=np.int64), np.empty(m), np.empty((m, 3))
    ints_t, res_t, jac_t = np.empty(n_arcs, dtype=np.int64), np.empty(m), np.empty((m, 3))
    n, g, x, s, q_t = np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3), np.empty(4)
    for k in range(q.shape[0]):
        c_k = _screen_draw(q[k], los, b_t0, z, w, arc, w_arc, w_tot, w_sum, ref, lam, scratch, order, ints, res, jac,
                           True)[1]
        for _ in range(steps):
            for i in range(3):
                s[i] = 0.0
                g[i] = 0.0
                for j in range(3):
                    n[i, j] = 0.0
            for mi in range(m):
                for i in range(3):
                    jw = jac[mi, i] * w[mi]
                    s[i] += jw
                    g[i] += jw * res[mi]
                    for j in range(3):
                        n[i, j] += jw * jac[mi, j]
            for i in range(3):
                for j in range(3):
                    n[i, j] -= s[i] * s[j] / w_sum
            ridge = 1e-9 * (n[0, 0] + n[1, 1] + n[2, 2])
            for i in range(3):
                n[i, i] += ridge
            _solve3(n, g, x)
            norm = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
            scale = min(1.0, max_step_rad / max(norm, 1e-300))
            for i in range(3):
                x[i] *= scale
            angle = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])  # the rotation vector's exp (from_rotation_vector)
            half = 0.5 * angle
            sc = math.sin(half) / angle if angle > 1e-12 else 0.5
            dx, dy, dz, dw = sc * x[0], sc * x[1], sc * x[2], math.cos(half)
            px, py, pz, pw = q[k, 0], q[k, 1], q[k, 2], q[k, 3]  # q (x) dq (quaternion.multiply)
            q_t[0] = pw * dx + dw * px + (py * dz - pz * dy)
            q_t[1] = pw * dy + dw * py + (pz * dx - px * dz)
            q_t[2] = pw * dz + dw * pz + (px * dy - py * dx)
            q_t[3] = pw * dw - (px * dx + py * dy + pz * dz)
            c_t = _screen_draw(q_t, los, b_t0, z, w, arc, w_arc, w_tot, w_sum, ref, lam, scratch, order, ints_t, res_t,
                               jac_t, True)[1]
            if c_t < c_k:  # kept: the new point, its residuals and Jacobian
                c_k = c_t
                for i in range(4):
                    q[k, i] = q_t[i]
                ints, ints_t = ints_t, ints
                res, res_t = res_t, res
                jac, jac_t = jac_t, jac
        cost[k] = c_k


@jit
def lambda_ltdl(a: Array, low: Array, d: Array) -> bool:
    """:func:`.lambda_.ltdl` of ``a`` (destroyed) into ``low`` (zeros) and ``d``; False when ``a``
    is not positive definite."""
    n = d.size
    row = np.empty(n)
    for i in range(n - 1, -1, -1):
        d[i] = a[i, i]
        if not d[i] > 0.0:
            return False
        s = math.sqrt(d[i])
        for c in range(i + 1):
            row[c] = a[i, c] / s
        for r in range(i):
            for c in range(i):
                a[r, c] -= row[r] * row[c]
        for c in range(i + 1):
            low[i, c] = row[c] / row[i]
    return True


@jit
def _gauss(low: Array, z: Array, i: int, j: int) -> None:
    """:func:`.lambda_._gauss`."""
    mu = math.floor(low[i, j] + 0.5)
    if mu != 0:
        n = low.shape[0]
        for r in range(i, n):
            low[r, j] -= mu * low[r, i]
        for r in range(n):
            z[r, j] -= mu * z[r, i]


@jit
def _permute(low: Array, d: Array, j: int, delta: float, z: Array) -> None:
    """:func:`.lambda_._permute`."""
    n = d.size
    eta = d[j] / delta
    lam = d[j + 1] * low[j + 1, j] / delta
    d[j] = eta * d[j + 1]
    d[j + 1] = delta
    for c in range(j):
        a0 = low[j, c]
        a1 = low[j + 1, c]
        low[j, c] = -low[j + 1, j] * a0 + a1
        low[j + 1, c] = eta * a0 + lam * a1
    low[j + 1, j] = lam
    for r in range(j + 2, n):
        low[r, j], low[r, j + 1] = low[r, j + 1], low[r, j]
    for r in range(n):
        z[r, j], z[r, j + 1] = z[r, j + 1], z[r, j]


@jit
def lambda_reduce(low: Array, d: Array, z: Array) -> None:
    """:func:`.lambda_.reduce` in place; ``z`` starts as the identity."""
    n = d.size
    j = n - 2
    k = n - 2
    while j >= 0:
        if j <= k:
            for i in range(j + 1, n):
                _gauss(low, z, i, j)
        delta = d[j] + low[j + 1, j] ** 2 * d[j + 1]
        if delta + 1e-6 < d[j + 1]:
            _permute(low, d, j, delta, z)
            k = j
            j = n - 2
        else:
            j -= 1


@jit
def _sgn(x: float) -> float:
    return -1.0 if x <= 0.0 else 1.0


@jit
def lambda_search(low: Array, d: Array, z_hat: Array, cand: Array, sq: Array, loop_max: int) -> bool:
    """:func:`.lambda_.search` into ``cand`` (n, m) and ``sq`` (m,) (unsorted); False when it
    did not finish within ``loop_max`` steps."""
    n = d.size
    m = sq.size
    s_mat = np.zeros((n, n))
    dist = np.zeros(n)
    zb = np.zeros(n)
    zc = np.zeros(n)
    step = np.zeros(n)
    found = 0
    imax = 0
    maxdist = math.inf
    k = n - 1
    zb[k] = z_hat[k]
    zc[k] = math.floor(zb[k] + 0.5)
    y = zb[k] - zc[k]
    step[k] = _sgn(y)
    for _ in range(loop_max):
        newdist = dist[k] + y * y / d[k]
        if newdist < maxdist:
            if k != 0:  # go down a level
                k -= 1
                dist[k] = newdist
                for c in range(k + 1):
                    s_mat[k, c] = s_mat[k + 1, c] + (zc[k + 1] - zb[k + 1]) * low[k + 1, c]
                zb[k] = z_hat[k] + s_mat[k, k]
                zc[k] = math.floor(zb[k] + 0.5)
                y = zb[k] - zc[k]
                step[k] = _sgn(y)
            else:  # a full candidate
                if found < m:
                    if found == 0 or newdist > sq[imax]:
                        imax = found
                    for r in range(n):
                        cand[r, found] = zc[r]
                    sq[found] = newdist
                    found += 1
                else:
                    if newdist < sq[imax]:
                        for r in range(n):
                            cand[r, imax] = zc[r]
                        sq[imax] = newdist
                        imax = 0
                        for c in range(1, m):
                            if sq[c] > sq[imax]:
                                imax = c
                    maxdist = sq[imax]
                zc[0] += step[0]  # next valid integer at level 0 (zig-zag)
                y = zb[0] - zc[0]
                step[0] = -step[0] - _sgn(step[0])
        else:  # exit this level, move up
            if k == n - 1:
                return True
            k += 1
            zc[k] += step[k]
            y = zb[k] - zc[k]
            step[k] = -step[k] - _sgn(step[k])
    return False
