"""Compiled inner loops of the tracker (numba, scalar loops, compiled code cached on disk).

The square-root filter and smoother work on thousands of tiny matrices (5 states, 14 x 11 QR
problems per track and interval); numpy's and LAPACK's per-call overhead was their whole cost.
These kernels do the same arithmetic one scalar at a time: the Householder triangularisation is
LAPACK ``dgeqr2``'s (reflector ``beta = -sign(alpha) ||x||``, so R has LAPACK's signs), the
triangular solves are back-substitutions. Results agree with the numpy/LAPACK path to rounding
(1e-15 relative), not bit for bit (summation order).

This module imports numba; :mod:`srif` and :mod:`smoother` import it on first use, so start-up
does not pay for it. Scalar loops only: array expressions multiply numba's compile time.
"""
from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numba.extending import intrinsic
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
jit = numba.njit(cache=True, nogil=True)


def flat_batch(x: FloatArray, lead: tuple[int, ...], tail: tuple[int, ...]) -> FloatArray:
    """``x`` broadcast to ``lead + tail`` as a contiguous float64 (prod(lead), *tail) array."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (*lead, *tail))).reshape(-1, *tail)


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



@jit
def code_replica(code: NDArray[np.int8], code_phase0_chips: float, step_chips: float, n_lo: int, n_hi: int,
                 out: NDArray[np.float32]) -> None:
    """:func:`correlators.code_replica` (see there) into ``out`` (n_hi - n_lo,), chip by chip: chip
    ``c`` runs from the end of the one before to sample ``ceil((c + 1 - tau_0) / step - 1e-9)``
    (none if that is not later), the last one to ``n_hi``.

    The chip ends are computed first (a loop without branches, vector divisions), then each chip
    writes a fixed ``width`` samples (its own, then some of the next chips', which overwrite
    them): the chip lengths alternate (5 or 6 samples at 5.714 MHz), and a loop of that length
    mispredicted its exit once per chip.
    """
    c_lo = math.floor(code_phase0_chips + step_chips * n_lo)
    c_hi = math.floor(code_phase0_chips + step_chips * (n_hi - 1))
    n_chips = c_hi - c_lo + 1
    ends = np.empty(n_chips, np.int64)
    for j in range(n_chips - 1):
        ends[j] = math.ceil((float(c_lo + j + 1) - code_phase0_chips) / step_chips - 1e-9)
    ends[n_chips - 1] = n_hi
    width = math.ceil(1.0 / step_chips) + 2
    idx = c_lo % code.size
    n = n_lo
    for j in range(n_chips):
        value = np.float32(code[idx])
        end = ends[j]
        if end - n > width or n + max(width, 8) > n_hi:  # a chip cut by n_lo (the first), or the last ones
            for i in range(n, end):
                out[i - n_lo] = value
        elif width <= 8:  # one vector store
            seg = out[n - n_lo:]  # constant indices: no negative-index wrap per store
            seg[0] = value
            seg[1] = value
            seg[2] = value
            seg[3] = value
            seg[4] = value
            seg[5] = value
            seg[6] = value
            seg[7] = value
        else:
            for i in range(width):
                out[n - n_lo + i] = value
        n = max(n, end)
        idx += 1
        if idx == code.size:
            idx = 0


@jit
def tap_sums(x: NDArray[np.float32], rep: NDArray[np.float32], tap_starts: NDArray[np.int64], samples_per_interval: int,
             out: NDArray[np.float32]) -> None:
    """The correlator bank's float32 sums (:func:`correlators.correlator_bank`) into ``out`` (K, P, M, 2):
    ``out[k, p, m, c] = sum_l rep[k spi + p L + tap_starts[m] + l] x[k, p, l, c]`` with ``x`` (K, P, L, 2).

    Each sum in the order of the ``np.matmul`` it replaced, i.e. OpenBLAS's ``sgemv_n`` for two rows
    (``kernel/x86_64/sgemv_n_4.c``, its ``m3 == 2, lda == 2`` branch): per step of four samples two
    pair sums ``x_l r_l + x_l+1 r_l+1`` added to the running sum, then one sample at a time, and
    ``y = 0 + sum`` (beta = 0). The replica is +-1, so every product is exact and only those
    additions round. Four taps are summed together (eight independent running sums instead of
    OpenBLAS's two per call), the rest one at a time; bit for bit the np.matmul sums
    (``test_fast_path_output``).
    """
    k_n, n_sub, lp = x.shape[0], x.shape[1], x.shape[2]
    n_taps = tap_starts.size
    n4 = lp - lp % 4
    zero = np.float32(0.0)
    for k in range(k_n):
        for p in range(n_sub):
            xs = x[k, p]
            base = k * samples_per_interval + p * lp
            o = out[k, p]
            m = 0
            while m + 4 <= n_taps:
                r0 = rep[base + tap_starts[m]:]
                r1 = rep[base + tap_starts[m + 1]:]
                r2 = rep[base + tap_starts[m + 2]:]
                r3 = rep[base + tap_starts[m + 3]:]
                a0, b0, a1, b1, a2, b2, a3, b3 = zero, zero, zero, zero, zero, zero, zero, zero
                for i in range(0, n4, 4):
                    for j in range(i, i + 4, 2):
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
