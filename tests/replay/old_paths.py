"""The hot functions as they were before the speed work of issue 14, kept as the reference
that :mod:`test_fast_path_output` runs ``spin-att process`` against (old code path, same bytes).

* :func:`satellite_state_one_record`: the broadcast orbit of one record at a time (scalar
  parameters), wrapped by :func:`satellite_state_looped` to answer the stacked calls one record
  at a time (tracker aiding and diff_phase lines of sight were solved per satellite);
* :func:`propagate_numpy`: the RK4 propagation as a numpy loop over the dense 25 x 25
  right-hand side (before the numba kernel);
* the chi-square and Gamma quantiles from scipy.stats (before scipy.special);
* :func:`acquire_gathered`: the FFT acquisition with each PRN's Doppler-shifted spectra
  gathered from the whole grid by fancy indexing (before two slices per bin), numpy's FFTs and
  ``|corr|^2`` by ``np.abs`` (before scipy.fft in place and ``re^2 + im^2``);
* :func:`filter_smooth_loop`: the tracker's SRIF with the data-bit test as a Python loop over
  the intervals, every track's step one stacked LAPACK QR (:func:`srif_step_lapack`), and the RTS
  smoother the same (:func:`rts_smooth_lapack`), before the numba kernels of ``gnss/kernels.py``;
* :func:`code_replica_repeat`: the code replica by ``np.repeat`` over the chip runs (before the
  kernel that writes it chip by chip);
* :func:`correlator_bank_per_offset`: the correlator bank with one strided replica view and one
  complex assembly per code offset (before the slices of one view into one float32 array), one
  signal per call (:func:`ramp_outer`: before the banks of a burst's signals in one call);
* :func:`shifted_products_sliced`: the acquisition's Doppler-shifted spectrum products as two
  numpy multiplies per bin (before the compiled kernel);
* :func:`lma_fit_evaluating_trial`: the discriminator evaluating the model, residual and
  Jacobian at the Gauss-Newton step's point even with one iteration (nothing used them);
* :func:`coherent_cn0_dbhz_np_mean`: the C/N0 estimate with its means by ``np.mean``;
* :func:`field_ecef_t_ppigrf`: the IGRF field from ppigrf's geodetic components (before the own
  synthesis of ``earth/igrf.py``);
* :func:`pattern_gradient_forward_differences`: the smoother's pattern harmonics as numpy columns
  (:func:`real_harmonics_columns`) and their rotation derivative by forward differences (before
  the compiled kernel with the analytic gradient of ``attitude/pattern.py``).
"""
from __future__ import annotations

import datetime as dt
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2, gamma

from spin_att_nodes.attitude import dynamics, smoother
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.constants import CA_CODE_LENGTH, F_REL_S_SQRT_M, MU_EARTH_M3_S2, NAV_BIT_PERIOD_S, OMEGA_EARTH_RAD_S
from spin_att_nodes.gnss import acquisition, discriminator
from spin_att_nodes.gnss.discriminator import LmaResult
from spin_att_nodes.gnss.ephemeris import KEPLER_MAX_ITER, KEPLER_TOL_RAD, Ephemeris, _wrap_half_week
from spin_att_nodes.gnss.frames import ecef_to_geodetic, enu_rotation
from spin_att_nodes.gnss.smoother import Smoothed
from spin_att_nodes.gnss.srif import SrifStep

Array = NDArray[np.float64]


def satellite_state_one_record(
    eph: Ephemeris, t_tx_gps_s: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Broadcast-orbit satellite state at GPS transmit time(s) ``t_tx_gps_s`` (IS-GPS-200 Table 20-IV).

    Returns:
        pos_ecef_m (N, 3) and vel_ecef_m_s (N, 3) in the ECEF frame of the transmit instant (antenna
        phase centre), clock_bias_s (N,) = af0 + af1 dt + af2 dt^2 + F e sqrt(A) sin E - TGD, and
        clock_drift_s_s (N,), its time derivative. Week crossovers are handled (20.3.3.4.3).
    """
    t = np.atleast_1d(np.asarray(t_tx_gps_s, dtype=float))
    tk = _wrap_half_week(t - eph.toe_gps_s)
    a = eph.sqrt_a_sqrt_m**2
    e = eph.eccentricity
    n = math.sqrt(MU_EARTH_M3_S2 / a**3) + eph.delta_n_rad_s
    mk = eph.m0_rad + n * tk
    ek = mk.copy()
    for _ in range(KEPLER_MAX_ITER):  # Newton on Kepler's equation M = E - e sin E
        step = (ek - e * np.sin(ek) - mk) / (1.0 - e * np.cos(ek))
        ek -= step
        if np.max(np.abs(step)) < KEPLER_TOL_RAD:
            break
    sin_e, cos_e = np.sin(ek), np.cos(ek)
    one_m_ecos = 1.0 - e * cos_e
    ek_dot = n / one_m_ecos
    sq = math.sqrt(1.0 - e * e)
    nu = np.arctan2(sq * sin_e, cos_e - e)
    nu_dot = ek_dot * sq / one_m_ecos
    phi = nu + eph.omega_rad
    s2, c2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    du = eph.cus_rad * s2 + eph.cuc_rad * c2
    dr = eph.crs_m * s2 + eph.crc_m * c2
    di = eph.cis_rad * s2 + eph.cic_rad * c2
    u = phi + du
    r = a * one_m_ecos + dr
    inc = eph.i0_rad + di + eph.idot_rad_s * tk
    u_dot = nu_dot * (1.0 + 2.0 * (eph.cus_rad * c2 - eph.cuc_rad * s2))
    r_dot = a * e * sin_e * ek_dot + 2.0 * nu_dot * (eph.crs_m * c2 - eph.crc_m * s2)
    inc_dot = eph.idot_rad_s + 2.0 * nu_dot * (eph.cis_rad * c2 - eph.cic_rad * s2)
    xp, yp = r * np.cos(u), r * np.sin(u)
    xp_dot = r_dot * np.cos(u) - r * u_dot * np.sin(u)
    yp_dot = r_dot * np.sin(u) + r * u_dot * np.cos(u)
    om_dot = eph.omega_dot_rad_s - OMEGA_EARTH_RAD_S
    om = eph.omega0_rad + om_dot * tk - OMEGA_EARTH_RAD_S * eph.toe_s
    so, co = np.sin(om), np.cos(om)
    si, ci = np.sin(inc), np.cos(inc)
    x = xp * co - yp * ci * so
    y = xp * so + yp * ci * co
    z = yp * si
    vx = xp_dot * co - yp_dot * ci * so + yp * si * so * inc_dot - y * om_dot
    vy = xp_dot * so + yp_dot * ci * co - yp * si * co * inc_dot + x * om_dot
    vz = yp_dot * si + yp * ci * inc_dot
    dt_clk = _wrap_half_week(t - eph.toc_gps_s)
    rel = F_REL_S_SQRT_M * e * eph.sqrt_a_sqrt_m
    clock = eph.af0_s + eph.af1_s_s * dt_clk + eph.af2_s_s2 * dt_clk**2 + rel * sin_e - eph.tgd_s
    drift = eph.af1_s_s + 2.0 * eph.af2_s_s2 * dt_clk + rel * cos_e * ek_dot
    return np.stack([x, y, z], axis=-1), np.stack([vx, vy, vz], axis=-1), clock, drift



def satellite_state_looped(eph: Any, t_tx_gps_s: ArrayLike) -> tuple[Array, Array, Array, Array]:
    """:func:`satellite_state` with a sequence of records answered one record at a time."""
    if isinstance(eph, Ephemeris):
        return satellite_state_one_record(eph, t_tx_gps_s)
    t = np.atleast_1d(np.asarray(t_tx_gps_s, dtype=float))
    rows = [satellite_state_one_record(e, t if t.ndim == 1 else t[i]) for i, e in enumerate(eph)]
    return tuple(np.stack([r[k] for r in rows]) for k in range(4))  # type: ignore[return-value]


def propagate_numpy(omega0_rad_s: ArrayLike, t_s: ArrayLike, inertia_kg_m2: ArrayLike,
                    max_step_s: float = dynamics.DEFAULT_MAX_STEP_S) -> dynamics.Propagation:
    """``dynamics.propagate`` as it was: RK4 as a numpy loop over the dense right-hand side."""
    j = dynamics.validate_inertia(inertia_kg_m2)
    lin_b, lin_c = dynamics._linear_maps(j)
    t = np.asarray(t_s, dtype=float).reshape(-1)
    w0 = np.asarray(omega0_rad_s, dtype=float)
    lead = w0.shape[:-1]
    w0 = w0.reshape(-1, 3)
    t_end = float(t.max()) if t.size else 0.0
    n_uniform = int(np.ceil(t_end / max_step_s)) + 1
    grid, inverse = np.unique(np.concatenate([np.linspace(0.0, t_end, n_uniform), t]), return_inverse=True)

    def rhs(y: Array) -> Array:
        return np.matmul(lin_c + (y[:, 4:7] @ lin_b).reshape(-1, 25, 25), y[:, :, None])[:, :, 0]

    y = np.zeros((w0.shape[0], 25))
    y[:, 3] = 1.0
    y[:, 4:7] = w0
    y[:, 7:].reshape(-1, 6, 3)[:, 3:, :] = np.eye(3)
    out = np.empty((grid.size, w0.shape[0], 25))
    out[0] = y
    for k in range(1, grid.size):
        dt = grid[k] - grid[k - 1]
        k1 = rhs(y)
        k2 = rhs(y + (0.5 * dt) * k1)
        k3 = rhs(y + (0.5 * dt) * k2)
        k4 = rhs(y + dt * k3)
        y = y + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        y[:, :4] /= np.linalg.norm(y[:, :4], axis=1, keepdims=True)
        out[k] = y
    sel = np.moveaxis(out[inverse[n_uniform:]], 0, 1).reshape((*lead, t.size, 25))
    m = sel[..., 7:].reshape((*lead, t.size, 6, 3))
    return dynamics.Propagation(t_s=t, p=sel[..., :4], omega_rad_s=sel[..., 4:7],
                                phi_theta_theta=quat.dcm_body_eci(sel[..., :4]),
                                phi_theta_omega=m[..., :3, :], phi_omega_omega=m[..., 3:, :])


def chi2_quantile_stats(probability: float, dof: int) -> float:
    """The chi-square quantile as scipy.stats gives it."""
    return float(chi2.ppf(probability, dof))


def detection_threshold_stats(false_alarm_probability: float, n_blocks: int, n_cells: int) -> float:
    """``acquisition.detection_threshold`` through scipy.stats' Gamma distribution."""
    return float(gamma.isf(false_alarm_probability / n_cells, n_blocks) / n_blocks)


def acquire_gathered(
    z: NDArray[np.complex64],
    sample_rate_hz: float,
    prns: list[int],
    doppler_center_hz: NDArray[np.float64],
    doppler_halfwidth_hz: NDArray[np.float64],
    n_ms: int,
    doppler_step_hz: float = 250.0,
    threads: int = 1,
) -> list[acquisition.AcquisitionResult]:
    """``acquisition.acquire`` as it was: each PRN's shifted spectra gathered by fancy indexing
    (on one thread: ``threads`` is taken and not used)."""
    n_sub = round(1000.0 / doppler_step_hz)
    if n_sub < 1 or abs(n_sub * doppler_step_hz - 1000.0) > 1e-6:
        raise ValueError(f"doppler_step_hz: must divide 1000 Hz, got {doppler_step_hz}")
    grid = acquisition.grid_samples(z, sample_rate_hz, n_ms)
    spectra = np.fft.fft(grid[None] * acquisition._sub_khz_rotors(grid.shape[0], float(doppler_step_hz), n_sub), axis=-1)
    results = []
    for prn, fc, hw in zip(prns, np.asarray(doppler_center_hz, float), np.asarray(doppler_halfwidth_hz, float), strict=True):
        lo = int(np.floor((fc - hw) / doppler_step_hz))
        hi = int(np.ceil((fc + hw) / doppler_step_hz))
        bins = np.arange(lo - 1, hi + 2)  # one guard bin each side for the interpolation
        sub = bins % n_sub
        khz = (bins - sub) // n_sub
        # a Doppler of +khz kHz is a shift of the spectrum by +khz bins: X_f[i] = X_0[i + khz]
        idx = (np.arange(acquisition.GRID_PER_MS)[None, :] + khz[:, None]) % acquisition.GRID_PER_MS
        spec = spectra[sub[:, None, None], np.arange(n_ms)[None, :, None], idx[:, None, :]]
        corr = np.fft.ifft(spec * acquisition._code_spectrum_conj(prn)[None, None, :], axis=-1)
        power = np.sum(np.abs(corr) ** 2, axis=1)  # (bins, 2048)
        inner = power[1:-1]
        b, c = np.unravel_index(int(np.argmax(inner)), inner.shape)
        b += 1
        peak = power[b, c]
        d_c = float(acquisition._parabola(power[b, (c - 1) % acquisition.GRID_PER_MS], peak, power[b, (c + 1) % acquisition.GRID_PER_MS]))
        d_f = float(acquisition._parabola(power[b - 1, c], peak, power[b + 1, c]))
        lag_chips = (c + d_c) * (CA_CODE_LENGTH / acquisition.GRID_PER_MS)
        # correlation peak at lag l: the received code at t = 0 is at chip -l (mod 1023)
        code_phase = float((-lag_chips) % CA_CODE_LENGTH)
        results.append(
            acquisition.AcquisitionResult(
                prn=int(prn),
                doppler_hz=float((bins[b] + d_f) * doppler_step_hz),
                code_phase_chips=code_phase,
                metric=float(peak / np.mean(inner)),
                n_blocks=n_ms,
                n_cells=int(inner.size),
            )
        )
    return results


def multiply_stacked(p: Array, q: Array) -> Array:
    """Hamilton product ``p (x) q`` as it was: ``np.cross`` and ``np.concatenate``."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pv, pw = p[..., :3], p[..., 3:4]
    qv, qw = q[..., :3], q[..., 3:4]
    vec = pw * qv + qw * pv + np.cross(pv, qv)
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    return np.concatenate([vec, w], axis=-1)


def cross_matrix_stacked(v: Array) -> Array:
    """``[v x]`` as it was: nested ``np.stack``."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)


def dcm_body_eci_stacked(q: Array) -> Array:
    """``A(q)`` as it was: three full 3x3 terms added."""
    q = np.asarray(q, dtype=float)
    v, w = q[..., :3], q[..., 3]
    return ((w**2 - np.sum(v * v, axis=-1))[..., None, None] * np.eye(3) + 2.0 * v[..., :, None] * v[..., None, :]
            - 2.0 * w[..., None, None] * cross_matrix_stacked(v))


def code_replica_repeat(
    code: NDArray[np.int8], code_phase0_chips: float, rate_chips_s: float, sample_rate_hz: float, n_lo: int, n_hi: int
) -> NDArray[np.float32]:
    """``correlators.code_replica`` as it was: ``np.repeat`` of the chips over the boundaries."""
    step = rate_chips_s / sample_rate_hz
    c_lo = int(np.floor(code_phase0_chips + step * n_lo))
    c_hi = int(np.floor(code_phase0_chips + step * (n_hi - 1)))
    j = np.arange(c_lo + 1, c_hi + 1, dtype=np.float64)
    bounds = np.ceil((j - code_phase0_chips) / step - 1e-9).astype(np.int64)
    counts = np.diff(np.concatenate([[n_lo], bounds, [n_hi]]))
    chips = code[np.arange(c_lo, c_hi + 1, dtype=np.int64) % CA_CODE_LENGTH].astype(np.float32)
    return np.repeat(chips, counts)


def srif_estimate_solve(r: Array, z: Array) -> Array:
    """``srif.srif_estimate`` as it was: ``np.linalg.solve``."""
    return np.asarray(np.linalg.solve(r, z[..., None])[..., 0])


def srif_covariance_inv(r: Array) -> Array:
    """``srif.srif_covariance`` as it was: ``np.linalg.inv``."""
    r_inv = np.linalg.inv(r)
    return np.asarray(r_inv @ np.swapaxes(r_inv, -1, -2))


def srif_step_lapack(r_k: Array, z_k: Array, f_inv: Array, r_vv: Array, wh: Array, wy: Array) -> SrifStep:
    """``srif.srif_step`` as it was: the stacked matrix built by numpy, LAPACK's QR (raw mode)."""
    r_k = np.asarray(r_k, dtype=float)
    lead = np.broadcast_shapes(r_k.shape[:-2], np.shape(z_k)[:-1], wh.shape[:-2], np.shape(wy)[:-1])
    n = r_k.shape[-1]
    m = wh.shape[-2]
    a = np.zeros((*lead, 2 * n + m, 2 * n + 1))
    a[..., :n, :n] = r_vv
    rf = r_k @ f_inv
    a[..., n : 2 * n, :n] = -rf
    a[..., n : 2 * n, n : 2 * n] = rf
    a[..., n : 2 * n, 2 * n] = z_k
    hf = wh @ f_inv
    a[..., 2 * n :, :n] = -hf
    a[..., 2 * n :, n : 2 * n] = hf
    a[..., 2 * n :, 2 * n] = wy
    r = np.swapaxes(np.linalg.qr(a, mode="raw")[0], -1, -2)
    return SrifStep(
        r_next=np.triu(r[..., n : 2 * n, n : 2 * n]),
        z_next=r[..., n : 2 * n, 2 * n],
        rt_vv=np.triu(r[..., :n, :n]),
        rt_vx=r[..., :n, n : 2 * n],
        zeta_v=r[..., :n, 2 * n],
        residual_sq=r[..., 2 * n, 2 * n] ** 2,
    )


def rts_smooth_lapack(f: Array, rt_vv: Array, rt_vx: Array, zeta_v: Array, r_last: Array, z_last: Array,
                      covariance: bool = True) -> Smoothed:
    """``smoother.rts_smooth`` as it was: a Python loop over the intervals, LAPACK's QR per step."""
    n_k = rt_vv.shape[-3]
    n = f.shape[-1]
    lead = rt_vv.shape[:-3]
    f_inv = np.linalg.inv(f)
    xs = np.empty((*lead, n_k + 1, n))
    covs = np.empty((*lead, n_k + 1, n, n))
    r_s, z_s = r_last, z_last
    x_s = srif_estimate_solve(r_s, z_s)
    xs[..., n_k, :] = x_s
    covs[..., n_k, :, :] = srif_covariance_inv(r_s) if covariance else np.nan
    a = np.zeros((*lead, 2 * n, 2 * n + 1))
    for k in range(n_k - 1, -1, -1):
        rvv, rvx, zv = rt_vv[..., k, :, :], rt_vx[..., k, :, :], zeta_v[..., k, :]
        v_s = srif_estimate_solve(rvv, zv - (rvx @ x_s[..., None])[..., 0])
        x_s = (f_inv @ (x_s - v_s)[..., None])[..., 0]
        xs[..., k, :] = x_s
        if not covariance:
            covs[..., k, :, :] = np.nan
            continue
        a[..., :n, :n] = rvv + rvx
        a[..., :n, n : 2 * n] = rvx @ f
        a[..., :n, 2 * n] = zv
        a[..., n:, :n] = r_s
        a[..., n:, n : 2 * n] = r_s @ f
        a[..., n:, 2 * n] = z_s
        r: Array = np.linalg.qr(a, mode="r")  # type: ignore[assignment]
        r_s, z_s = r[..., n : 2 * n, n : 2 * n], r[..., n : 2 * n, 2 * n]
        covs[..., k, :, :] = srif_covariance_inv(r_s)
    return Smoothed(xs, covs)


def filter_smooth_loop(lma: LmaResult, valid: NDArray[np.bool_], edges: NDArray[np.bool_], x0: Array, sig0: Array,
                       model: Any, covariance: bool) -> tuple[Smoothed, NDArray[np.int8]]:
    """``tracking._filter_smooth`` as it was: all tracks in lockstep, one Python iteration per interval."""
    n_state = 5
    n_tr, k_max = valid.shape
    h = model.h
    y = np.stack([lma.doppler_offset_hz, lma.code_offset_chips, lma.phase_cycles, lma.amplitude], axis=-1)
    cov = np.where(valid[..., None, None], lma.covariance, np.eye(4))
    w = np.linalg.inv(np.linalg.cholesky(cov)) * valid[..., None, None]
    r_k = np.zeros((n_tr, n_state, n_state))
    r_k[:, np.arange(n_state), np.arange(n_state)] = 1.0 / sig0
    z_k = x0 / sig0
    beta = np.zeros(n_tr)
    bits = np.ones((n_tr, k_max), dtype=np.int8)
    keep_vv = np.zeros((n_tr, k_max, n_state, n_state))
    keep_vx = np.zeros((n_tr, k_max, n_state, n_state))
    keep_zv = np.zeros((n_tr, k_max, n_state))
    rows = np.arange(n_tr)
    edges = edges.copy()
    period = max(1, round(NAV_BIT_PERIOD_S / model.dt_s))
    for k in range(k_max):
        y_pred = srif_estimate_solve(r_k, z_k) @ h.T
        d = y[:, k, 2] - beta - y_pred[:, 2]
        nu_same = d - np.round(d)
        nu_flip = (nu_same + 0.5) - np.round(nu_same + 0.5)
        test = bool(np.any(edges[:, k] & valid[:, k]))
        y_hyp = np.repeat(y[:, k][None], 2 if test else 1, axis=0)
        y_hyp[0, :, 2] = y_pred[:, 2] + nu_same
        if test:
            y_hyp[1, :, 2] = y_pred[:, 2] + nu_flip
        wk = w[:, k]
        step = srif_step_lapack(r_k[None], z_k[None], model.f_inv, model.r_vv, (wk @ h)[None],
                                (wk[None] @ y_hyp[..., None])[..., 0])
        flip = np.zeros(n_tr, dtype=bool)
        if test:
            flip = (edges[:, k] & valid[:, k] & (np.abs(nu_flip) < np.abs(nu_same))
                    & (step.residual_sq[0] - step.residual_sq[1] > model.params.bit_residual_threshold))
        pick = (flip.astype(np.int64), rows)
        r_k, z_k = step.r_next[pick], step.z_next[pick]
        keep_vv[:, k], keep_vx[:, k], keep_zv[:, k] = step.rt_vv[pick], step.rt_vx[pick], step.zeta_v[pick]
        beta = np.mod(beta + 0.5 * flip, 1.0)
        bits[:, k] = np.where(beta == 0.0, 1, -1)
        if flip.any():
            later = np.arange(k + 1, k_max)
            edges[np.ix_(flip, later)] = ((later - k) % period == 0)[None, :]
    return rts_smooth_lapack(model.f, keep_vv, keep_vx, keep_zv, r_k, z_k, covariance), bits


def ramp_outer(cycles_per_sample: float, n: int) -> NDArray[np.complex64]:
    """``correlators``' in-interval carrier ramp as it was for one signal (before one per signal of a
    call, ``correlators._ramps``): ``exp(-j 2 pi c l)`` as an outer product of two short ramps."""
    n_hi = -(-n // 64)
    hi = np.exp(-2j * np.pi * cycles_per_sample * 64 * np.arange(n_hi))
    lo = np.exp(-2j * np.pi * cycles_per_sample * np.arange(64))
    return (hi[:, None] * lo[None, :]).astype(np.complex64).reshape(-1)[:n]


def correlator_bank_per_offset(
    z: NDArray[np.complex64], noise_var: float, code: NDArray[np.int8], sample_rate_hz: float, doppler_hz: float,
    code_phase0_chips: float, first_sample: int, n_intervals: int, samples_per_interval: int, subblocks: int,
    offset_samples: Array,
) -> NDArray[np.complex128]:
    """``correlators.correlator_bank``'s sums as they were (main a520820), without the geometry."""
    from spin_att_nodes.gnss import correlators

    lp = samples_per_interval // subblocks
    used = lp * subblocks
    k_n = int(n_intervals)
    offs_f = np.asarray(offset_samples, dtype=float)
    frac = float(offs_f.min() - np.floor(offs_f.min()))
    offs = np.round(offs_f - frac).astype(np.int64)
    o_lo, o_hi = int(offs.min()), int(offs.max())
    last = first_sample + samples_per_interval * (k_n - 1) + used
    starts = first_sample + samples_per_interval * np.arange(k_n)
    block_rot = np.exp(-2j * np.pi * np.mod(doppler_hz * starts / sample_rate_hz, 1.0)).astype(np.complex64)
    in_rot = ramp_outer(doppler_hz / sample_rate_hz, used)
    z_iv = correlators._strided_view(np.ascontiguousarray(z), first_sample, (k_n, used), (samples_per_interval, 1))
    x = z_iv * in_rot[None, :]
    x *= block_rot[:, None]
    rate = correlators.code_rate_chips_s(doppler_hz)
    rep = correlators.code_replica(code, code_phase0_chips + frac * rate / sample_rate_hz, rate, sample_rate_hz,
                                   first_sample + o_lo, last + o_hi)
    xr = np.ascontiguousarray(x.view(np.float32).reshape(k_n, subblocks, lp, 2))
    out = np.empty((k_n, subblocks, offs.size), dtype=np.complex128)
    for m, o in enumerate(offs):
        sl = correlators._strided_view(rep, int(o - o_lo), (k_n, subblocks, 1, lp), (samples_per_interval, lp, 0, 1))
        acc = np.matmul(sl, xr)[..., 0, :]
        out[..., m] = acc[..., 0] + 1j * acc[..., 1]
    out /= np.sqrt(noise_var * used)
    return out


def shifted_products_sliced(spectra: NDArray[np.complex128], bins: NDArray[np.int64], n_sub: int,
                            code_conj: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``acquisition._shifted_products`` as it was: two slices per bin, numpy's complex multiply."""
    n = acquisition.GRID_PER_MS
    out = np.empty((bins.size, *spectra.shape[1:]), dtype=np.complex128)
    for b, f in enumerate(bins):
        sub = int(f) % n_sub
        k = ((int(f) - sub) // n_sub) % n
        np.multiply(spectra[sub, :, k:], code_conj[: n - k], out=out[b, :, : n - k])
        np.multiply(spectra[sub, :, :k], code_conj[n - k :], out=out[b, :, n - k :])
    return out


def lma_fit_evaluating_trial(
    bank: NDArray[np.complex128],
    sub_mid_rel_s: Array,
    sub_duration_s: float,
    offsets_chips: Array,
    autocorrelation: Array,
    doppler0_hz: Array,
    code0_chips: Array,
    iterations: int = 1,
) -> discriminator.LmaResult:
    """``discriminator.lma_fit`` as it was (main a520820): the trial point is evaluated even when
    nothing uses it (one iteration)."""
    bank = np.asarray(bank, dtype=np.complex128)
    lead = bank.shape[:-2]
    n_sub, n_off = bank.shape[-2:]
    offs = np.asarray(offsets_chips, dtype=float)
    rho = np.asarray(autocorrelation, dtype=float)[..., None, :]  # broadcast over the interval axis
    wm = discriminator._whitener(offs, rho[..., None, :], n_sub)  # (..., 1, 1, M, M)
    wm_t = np.swapaxes(wm, -1, -2)[..., 0, :, :].astype(np.complex128)  # (..., 1, M, M)
    wm_c = wm.astype(np.complex128)

    def whiten_data(c: NDArray[np.complex128]) -> Array:
        w = c @ wm_t
        return np.concatenate([w.real.reshape(*lead, -1), w.imag.reshape(*lead, -1)], axis=-1)

    def whiten_jac(c: NDArray[np.complex128]) -> Array:
        w = wm_c @ c
        return np.concatenate([w.real.reshape(*lead, -1, 4), w.imag.reshape(*lead, -1, 4)], axis=-2)

    y = whiten_data(bank)
    theta = np.zeros((*lead, 4))
    theta[..., 2] = doppler0_hz
    theta[..., 3] = code0_chips
    unit = theta.copy()
    unit[..., 0] = 1.0
    gw = whiten_data(discriminator.model(unit, sub_mid_rel_s, sub_duration_s, offs, rho)[0])
    half = n_sub * n_off
    gw_c = gw[..., :half] + 1j * gw[..., half:]
    yc = y[..., :half] + 1j * y[..., half:]
    g_norm = np.maximum(np.sum(np.abs(gw_c) ** 2, -1), 1e-300)
    a0 = np.sum(np.conj(gw_c) * yc, -1) / g_norm
    theta[..., 0], theta[..., 1] = a0.real, a0.imag

    def cost_of(th: Array) -> tuple[Array, Array, Array]:
        m, jac = discriminator.model(th, sub_mid_rel_s, sub_duration_s, offs, rho)
        r = y - whiten_data(m)
        return np.sum(r * r, -1), r, whiten_jac(jac)

    cost, res, jw = cost_of(theta)
    eye = np.eye(4)
    jw_start = jw
    mu = np.zeros(lead)
    for it in range(iterations):
        jwt = np.swapaxes(jw, -1, -2)
        jtj = jwt @ jw
        jtr = (jwt @ res[..., None])[..., 0]
        damp = jtj + mu[..., None, None] * (np.diagonal(jtj, axis1=-2, axis2=-1)[..., None] * eye) + 1e-9 * eye
        step = np.linalg.solve(damp, jtr[..., None])[..., 0]
        trial = theta + step
        c_new, r_new, j_new = cost_of(trial)
        good = np.ones(lead, dtype=bool) if it == 0 else c_new < cost
        theta = np.where(good[..., None], trial, theta)
        cost = np.where(good, c_new, cost)
        res = np.where(good[..., None], r_new, res)
        jw = np.where(good[..., None, None], j_new, jw)
        mu = np.where(good, np.maximum(mu * 0.1, 1e-4), np.maximum(mu * 10.0, 1e-3))
    # covariance from the Jacobian at the start point for the single-step estimator, else at the end
    jw = jw_start if iterations == 1 else jw
    jtj = np.swapaxes(jw, -1, -2) @ jw
    cov_theta = np.linalg.inv(jtj + 1e-9 * eye)
    a = theta[..., 0] + 1j * theta[..., 1]
    amp = np.abs(a)
    amp2 = np.maximum(amp**2, 1e-300)
    # y = (df, dtau, phase, |a|) as functions of theta = (Re a, Im a, df, dtau)
    jy = np.zeros((*lead, 4, 4))
    jy[..., 0, 2] = 1.0
    jy[..., 1, 3] = 1.0
    jy[..., 2, 0] = -theta[..., 1] / (2.0 * np.pi * amp2)
    jy[..., 2, 1] = theta[..., 0] / (2.0 * np.pi * amp2)
    jy[..., 3, 0] = theta[..., 0] / np.sqrt(amp2)
    jy[..., 3, 1] = theta[..., 1] / np.sqrt(amp2)
    cov_y = jy @ cov_theta @ np.swapaxes(jy, -1, -2)
    valid = (np.abs(theta[..., 3]) <= np.max(np.abs(offs))) & (np.abs(theta[..., 2]) < 0.5 / sub_duration_s)
    valid &= np.all(np.isfinite(cov_y), axis=(-1, -2))
    return discriminator.LmaResult(
        doppler_offset_hz=theta[..., 2],
        code_offset_chips=theta[..., 3],
        phase_cycles=np.angle(a) / (2.0 * np.pi),
        amplitude=amp,
        amplitude_complex=a,
        start_amplitude=a0,
        start_noise_var=2.0 / g_norm,
        covariance=cov_y,
        valid=valid,
    )


def coherent_cn0_dbhz_np_mean(
    amplitude: NDArray[np.complex128], phase_avg_cycles: Array, bits: NDArray[np.int8], noise_var: Array,
    dt_s: float,
) -> float:
    """``tracking.coherent_cn0_dbhz`` as it was: the means by ``np.mean``."""
    if amplitude.size == 0:
        return -np.inf
    c = np.real(amplitude * np.exp(-2j * np.pi * (phase_avg_cycles + 0.5 * (bits < 0))))
    power = float(np.mean(c)) ** 2 - 0.5 * float(np.mean(noise_var)) / c.size
    return float(10.0 * np.log10(power / (2.0 * dt_s))) if power > 0 else -np.inf


def field_ecef_t_ppigrf(r_ecef_m: ArrayLike, t_gps_s: float) -> Array:
    """``earth.magfield.field_ecef_t`` until a520820: ppigrf's geodetic east/north/up components
    (nT) at the geodetic position, rotated to ECEF, tesla."""
    import ppigrf

    lat, lon, h = ecef_to_geodetic(np.atleast_2d(np.asarray(r_ecef_m, dtype=float)))
    date = dt.datetime(1980, 1, 6) + dt.timedelta(seconds=float(t_gps_s))
    b_e, b_n, b_u = ppigrf.igrf(np.degrees(lon), np.degrees(lat), h / 1000.0, date)
    return np.einsum("nji,nj->ni", enu_rotation(lat, lon), np.stack([b_e[0], b_n[0], b_u[0]], axis=-1) * 1e-9)


def real_harmonics_columns(u_body: Array, degree: int, min_degree: int = 2) -> Array:
    """The real harmonics as one numpy expression per column (before the compiled kernel of
    ``attitude/pattern.py``): the recursion on ``P_l^m / sin^m`` over arrays, ``(x + i y)^m`` by
    a complex power, each column ``N_lm q_lm Re/Im w^|m|`` stacked."""
    u = np.asarray(u_body, dtype=float)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    x, y, z = u[..., 0], u[..., 1], u[..., 2]
    xy = (x + 1j * y)[..., None] ** np.arange(degree + 1)
    q: list[list[Array]] = [[np.zeros_like(z)] * (degree + 1) for _ in range(degree + 1)]
    for m in range(degree + 1):
        q[m][m] = np.full_like(z, float(math.prod(range(1, 2 * m, 2))))
        if m + 1 <= degree:
            q[m + 1][m] = z * (2 * m + 1) * q[m][m]
        for lv in range(m + 2, degree + 1):
            q[lv][m] = ((2 * lv - 1) * z * q[lv - 1][m] - (lv + m - 1) * q[lv - 2][m]) / (lv - m)
    cols = []
    for lv in range(min_degree, degree + 1):
        for m in range(-lv, lv + 1):
            a = abs(m)
            norm = math.sqrt((2 * lv + 1) * (1 if a == 0 else 2) * math.factorial(lv - a) / math.factorial(lv + a))
            cols.append(norm * q[lv][a] * (xy[..., a].real if m >= 0 else xy[..., a].imag))
    return np.stack(cols, axis=-1) if cols else np.zeros((*z.shape, 0))


def pattern_gradient_forward_differences(coefficients_m: Array, u_body: Array, degree: int) -> tuple[Array, Array, Array]:
    """The smoother's pattern term before the analytic gradient: :func:`real_harmonics_columns`
    and forward differences of step ``FD_STEP`` along the rotations ``u -> u + h u x e_i`` (its
    three extra harmonic evaluations)."""
    c = np.asarray(coefficients_m, dtype=float)
    y = real_harmonics_columns(u_body, degree)
    p0 = y @ c
    h = smoother.FD_STEP
    d = np.stack([(real_harmonics_columns(u_body + h * np.cross(u_body, e), degree) @ c - p0) / h for e in np.eye(3)], 1)
    return y, p0, d
