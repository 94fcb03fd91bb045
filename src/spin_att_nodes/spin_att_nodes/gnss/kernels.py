"""Compiled inner loops of the tracker (numba, scalar loops, compiled code cached on disk).

The square-root filter and smoother work on thousands of tiny matrices (5 states, 14 x 11 QR
problems per track and interval); numpy's and LAPACK's per-call overhead was their whole cost.
These kernels do the same arithmetic one scalar at a time: the Householder triangularisation is
LAPACK ``dgeqr2``'s (reflector ``beta = -sign(alpha) ||x||``, so R has LAPACK's signs), the
triangular solves are back-substitutions. Results agree with the numpy/LAPACK path to rounding
(1e-15 relative), not bit for bit (summation order).

This module imports numba; its users reach it through :func:`spin_att_nodes.aot.kernels` (the
same functions built ahead of time where ``make setup`` built them, else this module on first
use), so start-up does not pay for it. Scalar loops only: array expressions multiply numba's compile time. The
correlator bank's inner loops are the exception: their eight running sums (four taps, re and im)
and their complex products are the lanes of LLVM vectors (:func:`_pair_sums4`, :func:`_wipe4`),
each lane's operations the scalar ones, in the same order and without contraction.
"""
from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from spin_att_nodes.gnss.bank_taps import even_step

FloatArray = NDArray[np.float64]
jit = numba.njit(cache=True, nogil=True)


@jit
def copy_matrix(dst: FloatArray, src: FloatArray) -> None:
    """``dst[:] = src`` for 2-D arrays, as loops (array expressions multiply compile time)."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@jit
def copy_vector(dst: FloatArray, src: FloatArray) -> None:
    """``dst[:] = src`` for 1-D arrays."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@jit
def fill_matrix(dst: FloatArray, value: float) -> None:
    """``dst[:] = value`` for 2-D arrays."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = value


@jit
def triangularise(a: FloatArray, n_reflect: int) -> None:
    """Householder QR of ``a`` (m, c) in place, LAPACK ``dgeqr2`` without keeping Q: on return
    the upper triangle of the first ``n_reflect`` columns' rows holds R (below it: zeros)."""
    m, c = a.shape
    for i in range(n_reflect):
        x2 = 0.0
        for r in range(i + 1, m):
            x2 += a[r, i] * a[r, i]
        if x2 == 0.0:
            continue  # H = I (LAPACK: tau = 0)
        alpha = a[i, i]
        beta = -math.copysign(math.sqrt(alpha * alpha + x2), alpha)
        tau = (beta - alpha) / beta
        scale = 1.0 / (alpha - beta)
        for r in range(i + 1, m):
            a[r, i] *= scale
        a[i, i] = beta
        for j in range(i + 1, c):
            w = a[i, j]
            for r in range(i + 1, m):
                w += a[r, i] * a[r, j]
            w *= tau
            a[i, j] -= w
            for r in range(i + 1, m):
                a[r, j] -= w * a[r, i]
        for r in range(i + 1, m):
            a[r, i] = 0.0


@jit
def back_substitute(r: FloatArray, z: FloatArray, out: FloatArray) -> None:
    """``out = R^-1 z`` for upper-triangular ``r`` (n, n)."""
    n = r.shape[0]
    for i in range(n - 1, -1, -1):
        s = z[i]
        for j in range(i + 1, n):
            s -= r[i, j] * out[j]
        out[i] = s / r[i, i]


@jit
def triangular_covariance(r: FloatArray, out: FloatArray) -> None:
    """``out = R^-1 R^-T`` for upper-triangular ``r`` (n, n)."""
    n = r.shape[0]
    inv = np.zeros((n, n))
    for i in range(n - 1, -1, -1):  # columns of R^-1 (upper triangular), row by row from the bottom
        inv[i, i] = 1.0 / r[i, i]
        for j in range(i + 1, n):
            s = 0.0
            for k in range(i + 1, j + 1):
                s += r[i, k] * inv[k, j]
            inv[i, j] = -s / r[i, i]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(max(i, j), n):
                s += inv[i, k] * inv[j, k]
            out[i, j] = s


@jit
def estimates(r: FloatArray, z: FloatArray, out: FloatArray) -> None:
    """``out[b] = R[b]^-1 z[b]`` over a batch (B, n, n), (B, n)."""
    for b in range(r.shape[0]):
        back_substitute(r[b], z[b], out[b])


@jit
def covariances(r: FloatArray, out: FloatArray) -> None:
    """``out[b] = R[b]^-1 R[b]^-T`` over a batch (B, n, n)."""
    for b in range(r.shape[0]):
        triangular_covariance(r[b], out[b])


@jit
def srif_stack_step(r_k: FloatArray, z_k: FloatArray, f_inv: FloatArray, r_vv: FloatArray, wh: FloatArray,
                    wy: FloatArray, a: FloatArray, r_next: FloatArray, z_next: FloatArray, rt_vv: FloatArray,
                    rt_vx: FloatArray, zeta_v: FloatArray) -> float:
    """One :func:`srif.srif_step` (see there): stack into ``a`` (2n+m, 2n+1), triangularise,
    split into the outputs; returns ``||zeta_r||^2``."""
    n = f_inv.shape[0]
    m = wh.shape[0]
    fill_matrix(a, 0.0)
    for i in range(n):
        for j in range(n):
            a[i, j] = r_vv[i, j]
            rf = 0.0
            for k in range(n):
                rf += r_k[i, k] * f_inv[k, j]
            a[n + i, j] = -rf
            a[n + i, n + j] = rf
        a[n + i, 2 * n] = z_k[i]
    for i in range(m):
        for j in range(n):
            hf = 0.0
            for k in range(n):
                hf += wh[i, k] * f_inv[k, j]
            a[2 * n + i, j] = -hf
            a[2 * n + i, n + j] = hf
        a[2 * n + i, 2 * n] = wy[i]
    triangularise(a, 2 * n + 1)
    for i in range(n):
        for j in range(n):
            r_next[i, j] = a[n + i, n + j]
            rt_vv[i, j] = a[i, j]
            rt_vx[i, j] = a[i, n + j]
        z_next[i] = a[n + i, 2 * n]
        zeta_v[i] = a[i, 2 * n]
    return a[2 * n, 2 * n] ** 2


@jit
def srif_steps(r_k: FloatArray, z_k: FloatArray, f_inv: FloatArray, r_vv: FloatArray, wh: FloatArray, wy: FloatArray,
               r_next: FloatArray, z_next: FloatArray, rt_vv: FloatArray, rt_vx: FloatArray, zeta_v: FloatArray,
               residual_sq: FloatArray) -> None:
    """:func:`srif_stack_step` over a batch (B, ...)."""
    n = f_inv.shape[0]
    a = np.empty((2 * n + wh.shape[1], 2 * n + 1))
    for b in range(r_k.shape[0]):
        residual_sq[b] = srif_stack_step(r_k[b], z_k[b], f_inv, r_vv, wh[b], wy[b], a, r_next[b], z_next[b],
                                         rt_vv[b], rt_vx[b], zeta_v[b])


@jit
def srif_bit_filter(y: FloatArray, w: FloatArray, valid: NDArray[np.bool_], edges: NDArray[np.bool_], r0: FloatArray,
                    z0: FloatArray, f_inv: FloatArray, r_vv: FloatArray, h: FloatArray, period: int,
                    bit_threshold: float, keep_vv: FloatArray, keep_vx: FloatArray, keep_zv: FloatArray,
                    r_last: FloatArray, z_last: FloatArray, bits: NDArray[np.int8]) -> None:
    """The forward pass of :func:`tracking._filter_smooth` (see there), track by track.

    Per interval k: the prediction ``y_pred = H R^-1 z``; the innovations of the phase under the
    two data-bit hypotheses of Eqs. (4)-(5), each wrapped to half a cycle; the SRIF step of each
    (the second only at a candidate edge with a measurement); the bit flips when its innovation
    is the smaller one and its residual norm is lower by more than ``bit_threshold`` (Eq. 7's
    residual test). After a flip the later candidate edges are every ``period`` intervals from it.
    ``edges`` is modified in place.
    """
    n_tr, k_max = valid.shape
    n, m = f_inv.shape[0], h.shape[0]
    a = np.empty((2 * n + m, 2 * n + 1))
    r_k = np.empty((n, n))
    z_k = np.empty(n)
    x = np.empty(n)
    wh = np.empty((m, n))
    wy = np.empty((2, m))
    yk = np.empty(m)
    out_r = np.empty((2, n, n))
    out_z = np.empty((2, n))
    out_vv = np.empty((2, n, n))
    out_vx = np.empty((2, n, n))
    out_zv = np.empty((2, n))
    res = np.empty(2)
    for t in range(n_tr):
        copy_matrix(r_k, r0[t])
        copy_vector(z_k, z0[t])
        beta = 0.0
        for k in range(k_max):
            back_substitute(r_k, z_k, x)
            y_pred_phase = 0.0
            for j in range(n):
                y_pred_phase += h[2, j] * x[j]
            d = y[t, k, 2] - beta - y_pred_phase
            nu_same = d - np.rint(d)
            d = nu_same + 0.5
            nu_flip = d - np.rint(d)
            test = edges[t, k] and valid[t, k]
            for i in range(m):
                for j in range(n):
                    s = 0.0
                    for q in range(m):
                        s += w[t, k, i, q] * h[q, j]
                    wh[i, j] = s
            for hyp in range(2 if test else 1):
                for i in range(m):
                    yk[i] = y[t, k, i]
                yk[2] = y_pred_phase + (nu_flip if hyp == 1 else nu_same)
                for i in range(m):
                    s = 0.0
                    for q in range(m):
                        s += w[t, k, i, q] * yk[q]
                    wy[hyp, i] = s
                res[hyp] = srif_stack_step(r_k, z_k, f_inv, r_vv, wh, wy[hyp], a, out_r[hyp], out_z[hyp],
                                           out_vv[hyp], out_vx[hyp], out_zv[hyp])
            flip = test and abs(nu_flip) < abs(nu_same) and res[0] - res[1] > bit_threshold
            pick = 1 if flip else 0
            copy_matrix(r_k, out_r[pick])
            copy_vector(z_k, out_z[pick])
            copy_matrix(keep_vv[t, k], out_vv[pick])
            copy_matrix(keep_vx[t, k], out_vx[pick])
            copy_vector(keep_zv[t, k], out_zv[pick])
            if flip:
                beta = 0.5 - beta
                for later in range(k + 1, k_max):
                    edges[t, later] = (later - k) % period == 0
            bits[t, k] = 1 if beta == 0.0 else -1
        copy_matrix(r_last[t], r_k)
        copy_vector(z_last[t], z_k)


@jit
def rts_backward(f: FloatArray, f_inv: FloatArray, rt_vv: FloatArray, rt_vx: FloatArray, zeta_v: FloatArray,
                 r_last: FloatArray, z_last: FloatArray, covariance: bool, xs: FloatArray, covs: FloatArray) -> None:
    """:func:`smoother.rts_smooth`'s backward pass over a batch (B, K, ...) (see there)."""
    n_b, n_k, n = rt_vv.shape[0], rt_vv.shape[1], f.shape[0]
    a = np.empty((2 * n, 2 * n + 1))
    r_s = np.empty((n, n))
    z_s = np.empty(n)
    x_s = np.empty(n)
    rhs = np.empty(n)
    v_s = np.empty(n)
    for b in range(n_b):
        copy_matrix(r_s, r_last[b])
        copy_vector(z_s, z_last[b])
        back_substitute(r_s, z_s, x_s)
        copy_vector(xs[b, n_k], x_s)
        if covariance:
            triangular_covariance(r_s, covs[b, n_k])
        else:
            fill_matrix(covs[b, n_k], np.nan)
        for k in range(n_k - 1, -1, -1):
            rvv, rvx, zv = rt_vv[b, k], rt_vx[b, k], zeta_v[b, k]
            for i in range(n):
                s = 0.0
                for j in range(n):
                    s += rvx[i, j] * x_s[j]
                rhs[i] = zv[i] - s
            back_substitute(rvv, rhs, v_s)
            for i in range(n):
                rhs[i] = x_s[i] - v_s[i]
            for i in range(n):
                s = 0.0
                for j in range(n):
                    s += f_inv[i, j] * rhs[j]
                x_s[i] = s
            copy_vector(xs[b, k], x_s)
            if not covariance:
                fill_matrix(covs[b, k], np.nan)
                continue
            for i in range(n):
                for j in range(n):
                    s_v = 0.0
                    s_s = 0.0
                    for q in range(n):
                        s_v += rvx[i, q] * f[q, j]
                        s_s += r_s[i, q] * f[q, j]
                    a[i, j] = rvv[i, j] + rvx[i, j]
                    a[i, n + j] = s_v
                    a[n + i, j] = r_s[i, j]
                    a[n + i, n + j] = s_s
                a[i, 2 * n] = zv[i]
                a[n + i, 2 * n] = z_s[i]
            triangularise(a, 2 * n)
            for i in range(n):
                for j in range(n):
                    r_s[i, j] = a[n + i, n + j]
                z_s[i] = a[n + i, 2 * n]
            triangular_covariance(r_s, covs[b, k])



def _float32_c(*arrays: Any) -> bool:
    """Whether every argument is a C-contiguous float32 array type (what the vector intrinsics
    address by raw pointer; anything else fails to compile instead of reading the wrong samples)."""
    return all(isinstance(a, types.Array) and a.dtype == types.float32 and a.layout == "C" for a in arrays)


def _store8_typing(typingctx: Any, out: Any, i: Any, value: Any) -> Any:
    if not _float32_c(out):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        v8 = ir.VectorType(ir.FloatType(), 8)
        one = builder.insert_element(ir.Constant(v8, None), args[2], ir.Constant(ir.IntType(32), 0))
        splat = builder.shuffle_vector(one, ir.Constant(v8, None), ir.Constant(ir.VectorType(ir.IntType(32), 8), [0] * 8))
        builder.store(splat, builder.bitcast(builder.gep(arr.data, [args[1]]), v8.as_pointer()), align=4)
        return context.get_dummy_value()

    return types.none(out, i, value), codegen


_store8: Any = intrinsic(_store8_typing)
"""``_store8(out, i, value)``, in compiled code: ``out[i:i + 8] = value`` for a C-contiguous float32
``out`` (the caller keeps ``i + 8`` inside it), as one vector store."""


@jit
def code_replica(code: NDArray[np.int8], code_phase0_chips: float, step_chips: float, n_lo: int, n_hi: int,
                 out: NDArray[np.float32]) -> None:
    """:func:`correlators.code_replica` (see there) into ``out`` (n_hi - n_lo,), chip by chip: chip
    ``c`` runs from the end of the one before to sample ``ceil((c + 1 - tau_0) / step - 1e-9)``
    (none if that is not later), the last one to ``n_hi``.

    The chip ends are computed first (a loop without branches, vector divisions; float64, as
    AVX2 has no vector conversion to int64), then each chip writes a fixed ``width`` samples (its
    own, then some of the next chips', which overwrite them; up to 8 as one vector store,
    :func:`_store8`): the chip lengths alternate (5 or 6 samples at 5.714 MHz), and a loop of
    that length mispredicted its exit once per chip.
    """
    c_lo = math.floor(code_phase0_chips + step_chips * n_lo)
    c_hi = math.floor(code_phase0_chips + step_chips * (n_hi - 1))
    n_chips = c_hi - c_lo + 1
    ends = np.empty(n_chips, np.float64)  # whole numbers
    for j in range(n_chips - 1):
        ends[j] = np.ceil((float(c_lo + j + 1) - code_phase0_chips) / step_chips - 1e-9)
    ends[n_chips - 1] = n_hi
    width = math.ceil(1.0 / step_chips) + 2
    idx = c_lo % code.size
    n = n_lo
    for j in range(n_chips):
        value = np.float32(code[idx])
        end = int(ends[j])
        if end - n > width or n + max(width, 8) > n_hi:  # a chip cut by n_lo (the first), or the last ones
            for i in range(n, end):
                out[i - n_lo] = value
        elif width <= 8:  # one vector store
            _store8(out, n - n_lo, value)
        else:
            for i in range(width):
                out[n - n_lo + i] = value
        n = max(n, end)
        idx += 1
        if idx == code.size:
            idx = 0


def _pair_sums4(spacing: int) -> Any:
    """``f(x, rep, start, n_pairs)``, in compiled code, ``x`` a C-contiguous (L, 2) float32
    sub-block: the eight running sums of :func:`tap_sums` for four taps whose replicas start at
    ``start + m spacing`` of ``rep`` (m = 0..3, spacing 1 or 2), over the first ``2 n_pairs`` samples:
    ``s += x[j] r[j] + x[j + 1] r[j + 1]`` for j = 0, 2, ..., each sum's additions in
    :func:`tap_sums`' order. The eight sums are the lanes (re0, im0, ..., re3, im3) of one
    ``<8 x float>`` vector: a sample's (re, im) four times, and the four taps' replica values
    (loaded four at a time) each twice; IEEE multiplies and adds without
    contraction, so each lane is its scalar sum bit for bit."""

    def typing(typingctx: Any, x: Any, rep: Any, start: Any, n_pairs: Any) -> Any:
        if not _float32_c(x, rep):
            return None

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            x_arr = context.make_array(signature.args[0])(context, builder, args[0])
            rep_arr = context.make_array(signature.args[1])(context, builder, args[1])
            f32, i32, i64 = ir.FloatType(), ir.IntType(32), ir.IntType(64)
            v8, span = ir.VectorType(f32, 8), 3 * spacing + 1
            x_lanes = ir.Constant(ir.VectorType(i32, 8), [0, 1, 0, 1, 0, 1, 0, 1])
            at = [m * spacing for m in range(4) for _ in range(2)]  # lanes' samples; past 4: the second load's
            r_lanes = ir.Constant(ir.VectorType(i32, 8), [t if t < 4 or span <= 4 else t - span + 8 for t in at])
            rep_ptr = builder.gep(rep_arr.data, [args[2]])

            def sample(j: Any) -> Any:
                ptr = builder.bitcast(builder.gep(x_arr.data, [builder.shl(j, ir.Constant(i64, 1))]),
                                      ir.VectorType(f32, 2).as_pointer())
                return builder.shuffle_vector(builder.load(ptr, align=4), ir.Constant(ir.VectorType(f32, 2), None),
                                              x_lanes)

            def quad(j: Any) -> Any:
                return builder.load(builder.bitcast(builder.gep(rep_ptr, [j]), ir.VectorType(f32, 4).as_pointer()), align=4)

            def replica(j: Any) -> Any:
                # samples j .. j + 3 s: one load of four, or two (the first four and the last four)
                first = quad(j)
                last = quad(builder.add(j, ir.Constant(i64, span - 4))) if span > 4 else first
                return builder.shuffle_vector(first, last, r_lanes)

            entry = builder.block
            head, body, done = (builder.append_basic_block(f"pair_sums.{n}") for n in ("head", "body", "done"))
            builder.branch(head)
            builder.position_at_end(head)
            j, acc = builder.phi(i64), builder.phi(v8)
            j.add_incoming(ir.Constant(i64, 0), entry)
            acc.add_incoming(ir.Constant(v8, [0.0] * 8), entry)
            builder.cbranch(builder.icmp_signed("<", j, builder.shl(args[3], ir.Constant(i64, 1))), body, done)
            builder.position_at_end(body)
            j1 = builder.add(j, ir.Constant(i64, 1))
            pair = builder.fadd(builder.fmul(sample(j), replica(j)), builder.fmul(sample(j1), replica(j1)))
            j.add_incoming(builder.add(j, ir.Constant(i64, 2)), body)
            acc.add_incoming(builder.fadd(acc, pair), body)
            builder.branch(head)
            builder.position_at_end(done)
            lanes = [builder.extract_element(acc, ir.Constant(i32, m)) for m in range(8)]
            return context.make_tuple(builder, signature.return_type, lanes)

        return types.UniTuple(types.float32, 8)(x, rep, start, n_pairs), codegen  # type: ignore[no-untyped-call]

    return intrinsic(typing)


_pair_sums4_1, _pair_sums4_2 = _pair_sums4(1), _pair_sums4(2)
"""The vector sums of four taps one and two samples apart (``code_spacing_chips`` 0.5 at 2 and
4 samples per chip)."""
_even_step = jit(even_step)
""":func:`.bank_taps.even_step` compiled (:func:`_sub_block_sums` picks its vector sums by it)."""


@jit
def _sub_block_sums(xs: NDArray[np.float32], rep: NDArray[np.float32], base: int, tap_starts: NDArray[np.int64],
                    o: NDArray[np.float32]) -> None:
    """One sub-block of :func:`tap_sums`: ``o[m, c] = sum_l rep[base + tap_starts[m] + l] xs[l, c]``."""
    lp, n_taps = xs.shape[0], tap_starts.size
    n4 = lp - lp % 4
    zero = np.float32(0.0)
    m = 0
    while m + 4 <= n_taps:
        r0 = rep[base + tap_starts[m]:]
        r1 = rep[base + tap_starts[m + 1]:]
        r2 = rep[base + tap_starts[m + 2]:]
        r3 = rep[base + tap_starts[m + 3]:]
        step = _even_step(tap_starts[m], tap_starts[m + 1], tap_starts[m + 2], tap_starts[m + 3])
        if step == 1:
            a0, b0, a1, b1, a2, b2, a3, b3 = _pair_sums4_1(xs, rep, base + tap_starts[m], n4 // 2)
        elif step == 2:
            a0, b0, a1, b1, a2, b2, a3, b3 = _pair_sums4_2(xs, rep, base + tap_starts[m], n4 // 2)
        else:
            a0, b0, a1, b1, a2, b2, a3, b3 = zero, zero, zero, zero, zero, zero, zero, zero
            for j in range(0, n4, 2):
                xr0, xi0, xr1, xi1 = xs[j, 0], xs[j, 1], xs[j + 1, 0], xs[j + 1, 1]
                a0 += xr0 * r0[j] + xr1 * r0[j + 1]
                b0 += xi0 * r0[j] + xi1 * r0[j + 1]
                a1 += xr0 * r1[j] + xr1 * r1[j + 1]
                b1 += xi0 * r1[j] + xi1 * r1[j + 1]
                a2 += xr0 * r2[j] + xr1 * r2[j + 1]
                b2 += xi0 * r2[j] + xi1 * r2[j + 1]
                a3 += xr0 * r3[j] + xr1 * r3[j + 1]
                b3 += xi0 * r3[j] + xi1 * r3[j + 1]
        for i in range(n4, lp):
            a0 += xs[i, 0] * r0[i]
            b0 += xs[i, 1] * r0[i]
            a1 += xs[i, 0] * r1[i]
            b1 += xs[i, 1] * r1[i]
            a2 += xs[i, 0] * r2[i]
            b2 += xs[i, 1] * r2[i]
            a3 += xs[i, 0] * r3[i]
            b3 += xs[i, 1] * r3[i]
        o[m, 0], o[m, 1], o[m + 1, 0], o[m + 1, 1] = zero + a0, zero + b0, zero + a1, zero + b1
        o[m + 2, 0], o[m + 2, 1], o[m + 3, 0], o[m + 3, 1] = zero + a2, zero + b2, zero + a3, zero + b3
        m += 4
    while m < n_taps:
        r0 = rep[base + tap_starts[m]:]
        a0, b0 = zero, zero
        for i in range(0, n4, 2):
            a0 += xs[i, 0] * r0[i] + xs[i + 1, 0] * r0[i + 1]
            b0 += xs[i, 1] * r0[i] + xs[i + 1, 1] * r0[i + 1]
        for i in range(n4, lp):
            a0 += xs[i, 0] * r0[i]
            b0 += xs[i, 1] * r0[i]
        o[m, 0], o[m, 1] = zero + a0, zero + b0
        m += 1


@jit
def tap_sums(x: NDArray[np.float32], rep: NDArray[np.float32], tap_starts: NDArray[np.int64], samples_per_interval: int,
             out: NDArray[np.float32]) -> None:
    """The correlator bank's float32 sums (:func:`correlators.correlator_bank`) into ``out`` (K, P, M, 2):
    ``out[k, p, m, c] = sum_l rep[k spi + p L + tap_starts[m] + l] x[k, p, l, c]`` with ``x`` (K, P, L, 2).

    Each sum in the order of the ``np.matmul`` it replaced, i.e. OpenBLAS's ``sgemv_n`` for two rows
    (``kernel/x86_64/sgemv_n_4.c``, its ``m3 == 2, lda == 2`` branch): per step of four samples two
    pair sums ``x_l r_l + x_l+1 r_l+1`` added to the running sum, then one sample at a time, and
    ``y = 0 + sum`` (beta = 0). The replica is +-1, so every product is exact and only those
    additions round. Four taps are summed together: four evenly spaced one or two samples apart
    (the default banks) as the lanes of one vector (:func:`_pair_sums4`), others as eight scalar
    running sums; the rest one tap at a time; bit for bit the np.matmul sums (``test_fast_path_output``).
    """
    lp = x.shape[2]
    for k in range(x.shape[0]):
        for p in range(x.shape[1]):
            _sub_block_sums(x[k, p], rep, k * samples_per_interval + p * lp, tap_starts, out[k, p])


@jit
def block_power(corr: NDArray[np.complex128], out: FloatArray) -> None:
    """``out[f, c] = sum_b |corr[f, b, c]|^2`` (F, B, C) -> (F, C), the blocks added in order as
    ``np.sum(corr.real**2 + corr.imag**2, axis=1)`` adds them (the same float64 operations, bit for
    bit), without its three temporaries of the whole grid."""
    n_f, n_b, n_c = corr.shape
    for f in range(n_f):
        o = out[f]
        first = corr[f, 0]
        for c in range(n_c):
            v = first[c]
            o[c] = v.real * v.real + v.imag * v.imag
        for b in range(1, n_b):
            row = corr[f, b]
            for c in range(n_c):
                v = row[c]
                o[c] += v.real * v.real + v.imag * v.imag


def _fma_typing(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.fma(*args)

    return a(a, b, c), codegen


_fma: Any = intrinsic(_fma_typing)
"""``_fma(a, b, c)`` in compiled code: ``a b + c`` rounded once (LLVM ``fma``: one instruction on
FMA hardware)."""


@jit
def _cmul(a: complex, b: complex) -> complex:
    """``a b`` as numpy's SIMD complex multiply forms it on FMA hardware (AVX2/AVX-512):
    ``re = fma(ar, br, -(ai bi))``, ``im = fma(ar, bi, ai br)``."""
    return complex(_fma(a.real, b.real, -(a.imag * b.imag)), _fma(a.real, b.imag, a.imag * b.real))


@jit
def shifted_products(spectra: NDArray[np.complex128], bins: NDArray[np.int64], n_sub: int,
                     code_conj: NDArray[np.complex128], out: NDArray[np.complex128]) -> None:
    """:func:`acquisition._shifted_products` (see there) into ``out`` (bins, B, N): ``out[b, :, i] =
    spectra[sub, :, (i + k) mod N] C*[i]`` with ``sub = f mod n_sub``, ``k = (f - sub) / n_sub mod N``,
    each product as numpy's complex multiply forms it (:func:`_cmul`, bit for bit)."""
    n = code_conj.size
    for b in range(bins.size):
        sub = bins[b] % n_sub
        k = ((bins[b] - sub) // n_sub) % n
        for blk in range(spectra.shape[1]):
            src = spectra[sub, blk]
            head = src[k:]
            dst = out[b, blk]
            for i in range(n - k):
                dst[i] = _cmul(head[i], code_conj[i])
            tail = dst[n - k:]
            conj_tail = code_conj[n - k:]
            for i in range(k):
                tail[i] = _cmul(src[i], conj_tail[i])


@jit
def _cmul32(ar: np.float32, ai: np.float32, br: np.float32, bi: np.float32) -> tuple[np.float32, np.float32]:
    """:func:`_cmul` of two complex64 values given by their float32 parts (the products in float32)."""
    return _fma(ar, br, -(ai * bi)), _fma(ar, bi, ai * br)


@jit
def cmul32_pairs(a: NDArray[np.float32], b: NDArray[np.float32], out: NDArray[np.float32]) -> None:
    """``out = a b`` for complex64 values stored as (re, im) float32 pairs, by :func:`_cmul32`
    (:func:`numpy_multiplies_like_kernels` compares it with numpy's multiply)."""
    for i in range(0, a.size - 1, 2):
        out[i], out[i + 1] = _cmul32(a[i], a[i + 1], b[i], b[i + 1])


def _wipe4_typing(typingctx: Any, z: Any, z_start: Any, rot: Any, rot_start: Any, block: Any, n_quads: Any,
                  buf: Any) -> Any:
    if not _float32_c(z, rot, block, buf):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        z_arr, rot_arr, block_arr, buf_arr = (context.make_array(signature.args[i])(context, builder, args[i])
                                              for i in (0, 2, 4, 6))
        f32, i32, i64 = ir.FloatType(), ir.IntType(32), ir.IntType(64)
        v8 = ir.VectorType(f32, 8)
        v8p = v8.as_pointer()
        fma = builder.module.globals.get("llvm.fma.v8f32") or ir.Function(
            builder.module, ir.FunctionType(v8, [v8, v8, v8]), name="llvm.fma.v8f32")

        def lanes(*idx: int) -> Any:
            return ir.Constant(ir.VectorType(i32, 8), list(idx))

        def cmul(a: Any, b: Any) -> Any:
            # four complex products: re = fma(ar, br, -(ai bi)), im = fma(ar, bi, ai br)
            a_re = builder.shuffle_vector(a, a, lanes(0, 0, 2, 2, 4, 4, 6, 6))
            a_im = builder.shuffle_vector(a, a, lanes(1, 1, 3, 3, 5, 5, 7, 7))
            b_swap = builder.shuffle_vector(b, b, lanes(1, 0, 3, 2, 5, 4, 7, 6))
            cross = builder.fmul(builder.fmul(a_im, b_swap), ir.Constant(v8, [-1.0, 1.0] * 4))
            return builder.call(fma, [a_re, b, cross])

        block_pair = builder.load(builder.bitcast(block_arr.data, ir.VectorType(f32, 2).as_pointer()), align=4)
        block_v = builder.shuffle_vector(block_pair, block_pair, lanes(0, 1, 0, 1, 0, 1, 0, 1))
        z_ptr = builder.gep(z_arr.data, [args[1]])
        rot_ptr = builder.gep(rot_arr.data, [args[3]])
        entry = builder.block
        head, body, done = (builder.append_basic_block(f"wipe.{n}") for n in ("head", "body", "done"))
        builder.branch(head)
        builder.position_at_end(head)
        q = builder.phi(i64)
        q.add_incoming(ir.Constant(i64, 0), entry)
        builder.cbranch(builder.icmp_signed("<", q, args[5]), body, done)
        builder.position_at_end(body)
        at = builder.shl(q, ir.Constant(i64, 3))
        zv = builder.load(builder.bitcast(builder.gep(z_ptr, [at]), v8p), align=4)
        rv = builder.load(builder.bitcast(builder.gep(rot_ptr, [at]), v8p), align=4)
        builder.store(cmul(cmul(zv, rv), block_v), builder.bitcast(builder.gep(buf_arr.data, [at]), v8p), align=4)
        q.add_incoming(builder.add(q, ir.Constant(i64, 1)), body)
        builder.branch(head)
        builder.position_at_end(done)
        return context.get_dummy_value()

    return types.none(z, z_start, rot, rot_start, block, n_quads, buf), codegen


_wipe4: Any = intrinsic(_wipe4_typing)
"""``_wipe4(z, z_start, rot, rot_start, block, n_quads, buf)``, in compiled code, all float32 with
complex values as (re, im) pairs: ``buf[:8 n_quads] = (z[z_start:] rot[rot_start:]) block`` for
4 n_quads complex values and ``block`` one complex value (2,), each product as numpy's complex64
multiply forms it (:func:`_cmul32`), four at a time in one ``<8 x float>`` vector."""


@jit
def bank_sums(z: NDArray[np.float32], first_sample: int, samples_per_interval: int, rot: NDArray[np.float32],
              block_rot: NDArray[np.float32], rep: NDArray[np.float32], tap_starts: NDArray[np.int64],
              out: NDArray[np.float32]) -> None:
    """The correlator bank's wipe-off and sums in one pass (:func:`correlators.correlator_bank`):
    ``out[k, p, m]`` = :func:`tap_sums` of ``x[k, p, l] = (z[n] rot[p L + l]) block_rot[k]``,
    ``n = first_sample + k spi + p L + l``, complex values as (re, im) float32 pairs (``z`` (2 N,),
    ``rot`` (2 P L,), ``block_rot`` (K, 2), ``out`` (K, P, M, 2)).

    The products are numpy's (:func:`_cmul32`, :func:`_wipe4`), the sums :func:`tap_sums`' own
    (:func:`_sub_block_sums`), so ``out`` is bit for bit numpy's wipe-off followed by
    :func:`tap_sums`; each sub-block's ``x`` lives only in a small buffer, so the bank reads the
    baseband once instead of writing and reading back a wiped copy of it.
    """
    k_n, n_sub = out.shape[0], out.shape[1]
    lp = rot.size // (2 * n_sub)
    n_quads = lp // 4
    buf = np.empty((lp, 2), dtype=np.float32)
    flat = buf.reshape(2 * lp)
    for k in range(k_n):
        block = block_rot[k]
        for p in range(n_sub):
            z0 = 2 * (first_sample + k * samples_per_interval + p * lp)
            r0 = 2 * p * lp
            _wipe4(z, z0, rot, r0, block, n_quads, flat)
            for i in range(4 * n_quads, lp):
                wr, wi = _cmul32(z[z0 + 2 * i], z[z0 + 2 * i + 1], rot[r0 + 2 * i], rot[r0 + 2 * i + 1])
                buf[i, 0], buf[i, 1] = _cmul32(wr, wi, block[0], block[1])
            _sub_block_sums(buf, rep, k * samples_per_interval + p * lp, tap_starts, out[k, p])


@jit
def banks_sums(z: NDArray[np.float32], first_samples: NDArray[np.int64], n_intervals: NDArray[np.int64],
               samples_per_interval: int, rots: NDArray[np.float32], block_rots: NDArray[np.float32],
               codes: NDArray[np.int8], code_phases_chips: NDArray[np.float64], steps_chips: NDArray[np.float64],
               replica_lo: NDArray[np.int64], replica_hi: NDArray[np.int64], tap_starts: NDArray[np.int64],
               out: NDArray[np.float32]) -> None:
    """The banks of R signals of one antenna's baseband ``z`` (2 N,) in one call: for each signal
    ``r`` its code replica (:func:`code_replica` of ``codes[r]`` from ``code_phases_chips[r]`` at
    ``steps_chips[r]`` per sample, samples ``replica_lo[r]..replica_hi[r]``), then :func:`bank_sums`
    from ``first_samples[r]`` over ``n_intervals[r]`` intervals with the rotors ``rots[r]`` (2 P L,)
    and ``block_rots[r]`` (K, 2) into ``out[r]`` (K, P, M, 2); intervals past ``n_intervals[r]``
    are left as they are. The same functions on the same values: bit for bit one call per signal,
    without the per-call overhead of a Python loop (a tenth of a millisecond against the two of
    the sums)."""
    rep = np.empty(int(np.max(replica_hi - replica_lo)), dtype=np.float32)
    for r in range(first_samples.size):
        k_n = n_intervals[r]
        n_rep = replica_hi[r] - replica_lo[r]
        code_replica(codes[r], code_phases_chips[r], steps_chips[r], replica_lo[r], replica_hi[r], rep[:n_rep])
        bank_sums(z, first_samples[r], samples_per_interval, rots[r], block_rots[r, :k_n], rep[:n_rep], tap_starts,
                  out[r, :k_n])


def _code_sums16_typing(typingctx: Any, rt: Any, z: Any, start: Any, n: Any, out: Any) -> Any:
    if not _float32_c(rt, z, out):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        rt_arr, z_arr, out_arr = (context.make_array(signature.args[i])(context, builder, args[i]) for i in (0, 1, 4))
        f32, i32, i64 = ir.FloatType(), ir.IntType(32), ir.IntType(64)
        v8 = ir.VectorType(f32, 8)
        v8p = v8.as_pointer()
        splat = ir.Constant(ir.VectorType(i32, 8), [0] * 8)
        entry = builder.block
        head, body, done = (builder.append_basic_block(f"code_sums.{n}") for n in ("head", "body", "done"))
        builder.branch(head)
        builder.position_at_end(head)
        i = builder.phi(i64)
        acc = [builder.phi(v8) for _ in range(4)]
        i.add_incoming(args[2], entry)
        for a in acc:
            a.add_incoming(ir.Constant(v8, [0.0] * 8), entry)
        builder.cbranch(builder.icmp_signed("<", i, builder.add(args[2], args[3])), body, done)
        builder.position_at_end(body)
        row = builder.gep(rt_arr.data, [builder.shl(i, ir.Constant(i64, 4))])
        r_lo = builder.load(builder.bitcast(row, v8p), align=4)
        r_hi = builder.load(builder.bitcast(builder.gep(row, [ir.Constant(i64, 8)]), v8p), align=4)
        pair = builder.load(builder.bitcast(builder.gep(z_arr.data, [builder.shl(i, ir.Constant(i64, 1))]),
                                            ir.VectorType(f32, 2).as_pointer()), align=4)
        z_re = builder.shuffle_vector(pair, pair, splat)
        z_im = builder.shuffle_vector(pair, pair, ir.Constant(ir.VectorType(i32, 8), [1] * 8))
        new = [builder.fadd(a, builder.fmul(r, zc)) for a, r, zc in zip(acc, (r_lo, r_hi, r_lo, r_hi),
                                                                         (z_re, z_re, z_im, z_im), strict=True)]
        i.add_incoming(builder.add(i, ir.Constant(i64, 1)), body)
        for a, v in zip(acc, new, strict=True):
            a.add_incoming(v, body)
        builder.branch(head)
        builder.position_at_end(done)
        for j, a in enumerate(acc):
            builder.store(a, builder.bitcast(builder.gep(out_arr.data, [ir.Constant(i64, 8 * j)]), v8p), align=4)
        return context.get_dummy_value()

    return types.none(rt, z, start, n, out), codegen


_code_sums16: Any = intrinsic(_code_sums16_typing)
"""``_code_sums16(rt, z, start, n, out)``, in compiled code, all C-contiguous float32: the running
sums ``out[c] = sum_l rt[16 l + c] z[2 l]`` and ``out[16 + c] = sum_l rt[16 l + c] z[2 l + 1]``
over ``l = start .. start + n - 1`` for 16 codes ``c``, each lane's additions in ``l`` order from
zero, as the lanes of four ``<8 x float>`` vectors (``out`` (32,))."""

GEMM_Q = 320
"""OpenBLAS's level-3 block of the inner dimension for sgemm on this kernel family (x86-64
Haswell/Zen), ``SGEMM_DEFAULT_Q``: a longer sum is split into parts (``driver/level3/level3.c``)."""
GEMM_UNROLL = 8
"""The multiple that such a split rounds its halves up to (``SGEMM_DEFAULT_UNROLL_M``)."""


@jit
def noise_code_sums(rt: NDArray[np.float32], z: NDArray[np.float32], n_blocks: int, block: int,
                    out: NDArray[np.float32]) -> None:
    """The 16 noise codes' block sums of :func:`correlators.code_noise_variance` into ``out``
    (n_blocks, 16, 2): ``out[b, c, :] = sum_l rt[b L + l, c] z[b L + l, :]`` (``L = block``,
    ``rt`` (N, 16) the +-1 replicas by sample, ``z`` (2 N,) the (re, im) pairs), in the order of
    the ``np.matmul`` it replaced, OpenBLAS ``sgemm`` (16 x L by L x 2) per block: the sum over
    ``l`` in parts of :data:`GEMM_Q` (a remainder between one and two of them split into two halves
    rounded up to :data:`GEMM_UNROLL`), each part a sequential sum from zero (the kernel's fused
    multiply-adds: a +-1 replica makes every product exact, so ``fma(r, z, s) = s + r z``), the parts
    added in order. :func:`correlators.code_noise_variance` checks that np.matmul gives these bits
    here before it uses it."""
    part = np.empty(32, dtype=np.float32)
    for b in range(n_blocks):
        done = 0
        while done < block:
            m = block - done
            if m >= 2 * GEMM_Q:
                m = GEMM_Q
            elif m > GEMM_Q:
                m = ((m // 2 + GEMM_UNROLL - 1) // GEMM_UNROLL) * GEMM_UNROLL
            _code_sums16(rt, z, b * block + done, m, part)
            for c in range(16):
                if done == 0:
                    out[b, c, 0], out[b, c, 1] = part[c], part[16 + c]
                else:
                    out[b, c, 0] += part[c]
                    out[b, c, 1] += part[16 + c]
            done += m
