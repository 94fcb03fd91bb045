"""Issue 14: the fast paths change no output. ``spin-att process`` on bags/mica_small with the
code paths of before the speed work (kept in :mod:`old_paths`) against the shipped code.

Every topic has the same messages in the same order with the same log times; every string,
integer and array shape is equal and every float agrees to 1e-9 (relative to max(1, |x|)),
except two documented tolerances: an LM solver's reported ``iterations`` may differ by one,
because its stopping test compares a cost decrease with a threshold, and rounding-level
differences in the propagation (numba vs numpy summation order, ~1e-15) can move a step whose
decrease is at the threshold across it; the solution itself agrees to 1e-9. LAMBDA ratios
(second-best over best squared distance of the integer search) are compared as their reciprocals,
to 1e-9: an arc whose float solution lies almost on an integer has a huge ratio (one smoother arc
on bags/mica_small: 1.88e11, 238 apart between the two paths), whose near-zero denominator turns the same
rounding-level differences into 1e-9 of the ratio, while the reciprocal (the normalised best
distance) is as well conditioned as the solution.

The magnetometer's reference field is the third: the old path is ppigrf's
(:func:`old_paths.field_ecef_t_ppigrf`), whose rotation into geodetic components turns the
field by ``delta - sin(delta)`` (``delta`` the geodetic-geocentric latitude difference), up to
6.3e-9 rad (``tests/earth/test_igrf_synthesis.py``). What the field feeds (``/attitude/mag_hci/*``,
``/attitude/joint/*`` and their ``/tf`` frames) therefore agrees to :data:`IGRF_TOL` (1e-8)
instead of 1e-9, the batch cost (a sum of squared residuals that each move by the turn) to 1e-6
relative, and the reported iterations (summed over a batch's up to four LM runs, each of whose
stopping tests the turn can move) by up to four.
"""
from __future__ import annotations

import platform
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import old_paths
from conftest import SMALL_BAG
from spin_att_nodes.attitude import batch, dynamics, mag_hci, pattern
from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.earth import magfield
from spin_att_nodes.gnss import acquisition, correlators, discriminator, ephemeris, kernels, tracking
from spin_att_nodes.gnss.discriminator import LmaResult
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.pipeline import tracker
from spin_att_nodes.pipeline.process import run_process
from spin_att_nodes.pipeline.registry import stages_from_file

REL_TOL = 1e-9
IGRF_TOL = 1e-8
IGRF_COST_REL_TOL = 1e-6
ITERATION_FIELDS = {".iterations"}
RATIO_FIELDS = {".ratio", ".min_ratio", ".arc_ratio"}


def _fields(msg: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    if hasattr(msg, "__dataclass_fields__"):
        for name in msg.__dataclass_fields__:
            yield from _fields(getattr(msg, name), f"{prefix}.{name}")
    elif isinstance(msg, list | tuple):
        for i, v in enumerate(msg):
            yield from _fields(v, f"{prefix}[{i}]")
    else:
        yield prefix, msg


def _messages(bag: Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    with BagReader(bag) as reader:
        for topic, _, t_ns, msg in reader.messages():
            out.setdefault(topic, []).append((t_ns, dict(_fields(msg))))
    return out


def _fed_by_igrf(topic: str, fields: dict[str, Any]) -> bool:
    """The messages that the magnetometer's reference field reaches (module docstring)."""
    if topic.startswith(("/attitude/mag_hci/", "/attitude/joint/")):
        return True
    return topic == "/tf" and any(k.endswith(".child_frame_id") and v in ("body_mag_hci", "body_joint")
                                  for k, v in fields.items())


def _differences(fast: Path, old: Path) -> list[str]:
    a, b = _messages(fast), _messages(old)
    bad = [f"topics {sorted(set(a) ^ set(b))} in one bag only"] if set(a) != set(b) else []
    for topic in sorted(set(a) & set(b)):
        if len(a[topic]) != len(b[topic]):
            bad.append(f"{topic}: {len(a[topic])} != {len(b[topic])} messages")
            continue
        for i, ((ta, fa), (tb, fb)) in enumerate(zip(a[topic], b[topic], strict=True)):
            if ta != tb or fa.keys() != fb.keys():
                bad.append(f"{topic}[{i}]: log time or fields differ")
                continue
            igrf = _fed_by_igrf(topic, fa)
            for key, va in fa.items():
                vb = fb[key]
                if isinstance(va, np.ndarray | float):
                    xa, xb = np.asarray(va, dtype=float), np.asarray(vb, dtype=float)
                    if key in RATIO_FIELDS:
                        with np.errstate(divide="ignore"):
                            xa, xb = 1.0 / xa, 1.0 / xb
                    tol = REL_TOL * np.maximum(1.0, np.abs(xa))
                    if igrf:
                        tol = IGRF_COST_REL_TOL * np.abs(xa) if key == ".cost" else IGRF_TOL * np.maximum(1.0, np.abs(xa))
                    if xa.shape != xb.shape or not np.array_equal(np.isnan(xa), np.isnan(xb)):
                        bad.append(f"{topic}[{i}]{key}: shape or NaNs differ")
                    elif np.any(np.abs(xa - xb) > tol):
                        bad.append(f"{topic}[{i}]{key}: max |diff| {np.nanmax(np.abs(xa - xb)):.3g}")
                elif key in ITERATION_FIELDS and topic.endswith("/batch"):
                    if abs(int(va) - int(vb)) > (4 if igrf else 1):
                        bad.append(f"{topic}[{i}]{key}: {va} vs {vb}")
                elif va != vb:
                    bad.append(f"{topic}[{i}]{key}: {va!r} != {vb!r}")
    return bad


@pytest.fixture(scope="module")
def processed_old_paths(tmp_path_factory: pytest.TempPathFactory, ideal_params: Path) -> Path:
    """bags/mica_small through ``run_process`` with every pre-issue-14 hot function patched in."""
    out = tmp_path_factory.mktemp("old_paths") / "mica_small_old"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ephemeris, "satellite_state", old_paths.satellite_state_looped)
        mp.setattr(tracker, "satellite_state", old_paths.satellite_state_looped)
        mp.setattr(dynamics, "propagate", old_paths.propagate_numpy)
        mp.setattr(batch, "chi2_quantile", old_paths.chi2_quantile_stats)
        mp.setattr(mag_hci, "chi2_quantile", old_paths.chi2_quantile_stats)
        mp.setattr(acquisition, "detection_threshold", old_paths.detection_threshold_stats)
        mp.setattr(tracker, "detection_threshold", old_paths.detection_threshold_stats)
        mp.setattr(tracker, "acquire", old_paths.acquire_gathered)
        mp.setattr(tracking, "_filter_smooth", old_paths.filter_smooth_loop)
        mp.setattr(correlators, "code_replica", old_paths.code_replica_repeat)
        mp.setattr(tracking, "lma_fit", old_paths.lma_fit_evaluating_trial)
        mp.setattr(tracking, "coherent_cn0_dbhz", old_paths.coherent_cn0_dbhz_np_mean)
        mp.setattr(magfield, "field_ecef_t", old_paths.field_ecef_t_ppigrf)
        mp.setattr(pattern, "pattern_rotation_gradient", old_paths.pattern_gradient_forward_differences)
        run_process(SMALL_BAG, out, stages_from_file(ideal_params))  # the parameters of processed_small
    return out


def test_every_output_topic_equals_the_old_code_paths(processed_small: Path, processed_old_paths: Path) -> None:
    assert _differences(processed_small, processed_old_paths) == []


def test_the_comparison_sees_a_change(processed_small: Path, ideal_params: Path, tmp_path: Path) -> None:
    """The check above can fail: satellite positions moved by 100 m (5e-9 of the range) move the
    lines of sight beyond the tolerance."""
    real = ephemeris.satellite_state

    def nudged(eph: Any, t: Any) -> Any:
        pos, vel, clk, drift = real(eph, t)
        return pos + 100.0, vel, clk, drift

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ephemeris, "satellite_state", nudged)
        mp.setattr(tracker, "satellite_state", nudged)
        run_process(SMALL_BAG, tmp_path / "nudged", stages_from_file(ideal_params, ["tracker", "diff_phase"]))
    bad = _differences(processed_small, tmp_path / "nudged")
    assert any(line.startswith("/gnss/") for line in bad), bad


def test_compiled_harmonics_equal_the_numpy_columns_they_replaced() -> None:
    """pattern.real_harmonics (compiled, ``w^m`` by products) against the numpy columns (complex
    power) to 1e-14, degrees 0..20 from several lowest degrees, the poles included; 1-D and 3-D
    inputs keep their shape."""
    rng = np.random.default_rng(5)
    u = rng.standard_normal((2, 60, 3))
    u[0, :2] = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
    for degree, low in ((12, 2), (20, 13), (3, 0), (1, 2)):
        fast, old = pattern.real_harmonics(u, degree, low), old_paths.real_harmonics_columns(u, degree, low)
        assert fast.shape == old.shape
        np.testing.assert_allclose(fast, old, rtol=0, atol=1e-14 * max(1.0, np.abs(old).max(initial=0.0)))
    assert pattern.real_harmonics(u[0, 5], 4).shape == (pattern.n_coefficients(4),)


def test_compiled_propagation_equals_the_numpy_loop_it_replaced() -> None:
    """The numba kernel integrates what the numpy loop did, to rounding (a non-diagonal J: every coupling)."""
    inertia = np.array([[0.5, 0.01, 0.0], [0.01, 10.0, 0.1], [0.0, 0.1, 10.2]])
    rng = np.random.default_rng(14)
    w0 = rng.normal(size=(5, 3)) * [3.0, 0.3, 0.3]
    t = np.concatenate([[0.0, 0.0], np.sort(rng.uniform(0.0, 6.0, 200))])
    fast, ref = dynamics.propagate(w0, t, inertia), old_paths.propagate_numpy(w0, t, inertia)
    for name in ("p", "omega_rad_s", "phi_theta_theta", "phi_theta_omega", "phi_omega_omega"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-12, err_msg=name)


def test_quaternion_helpers_equal_the_stacked_versions_they_replaced_bit_for_bit() -> None:
    """multiply, cross_matrix and dcm_body_eci written per component give the old results exactly
    (same operations in the same order), broadcast shapes included."""
    rng = np.random.default_rng(14)
    for shape_p, shape_q in (((4,), (4,)), ((8, 300, 4), (300, 4)), ((2048, 4), (2048, 4)), ((3, 1, 4), (1, 120, 4))):
        p, q = rng.normal(size=shape_p), rng.normal(size=shape_q)
        assert np.array_equal(quat.multiply(p, q), old_paths.multiply_stacked(p, q))
        assert np.array_equal(quat.cross_matrix(p[..., :3]), old_paths.cross_matrix_stacked(p[..., :3]))
        u = quat.normalize(p)
        assert np.array_equal(quat.dcm_body_eci(u), old_paths.dcm_body_eci_stacked(u))


def test_householder_kernel_gives_lapacks_r_signs_included() -> None:
    """``kernels.triangularise`` is LAPACK dgeqr2 without Q: the same R (its row signs too) to
    rounding, on the shapes the filter (14 x 11, 11 reflections) and smoother (10 x 11, 10) use."""
    rng = np.random.default_rng(14)
    for m, c, n_reflect in ((14, 11, 11), (10, 11, 10), (6, 4, 4)):
        for _ in range(20):
            a = rng.normal(size=(m, c)) * rng.uniform(1e-3, 1e3, size=c)
            a[rng.integers(m), :] = 0.0  # a zero row, as a missing measurement gives
            ref = np.linalg.qr(a, mode="r")
            mine = a.copy()
            kernels.triangularise(mine, n_reflect)
            np.testing.assert_allclose(mine[:n_reflect], ref[:n_reflect], rtol=0, atol=1e-12 * np.abs(a).max())
            assert not np.any(np.tril(mine, -1))


def test_compiled_code_replica_equals_the_repeat_it_replaced_bit_for_bit() -> None:
    """Chip boundaries by the same float64 operations: whole-chip phases, negative starts, every PRN,
    sample rates from 1.1 to 16.4 MHz (the fixed-width chip writes: 2 to 18 samples), replicas
    shorter than one chip."""
    from spin_att_nodes.gnss.codes import ca_code_table

    codes = ca_code_table()
    rng = np.random.default_rng(14)
    for i in range(600):
        phase = float(rng.uniform(-2.0, 1030.0)) if i % 3 else float(rng.integers(0, 1023))
        rate = 1.023e6 + float(rng.uniform(-5.0, 5.0))
        fs = (5.714e6, 2.046e6, 16.368e6, 1.1e6, 4.0e6)[i % 5]
        lo = int(rng.integers(-10, 100))
        hi = lo + (int(rng.integers(1, 20000)) if i % 7 else int(rng.integers(1, 4)))
        prn = 1 + i % 32
        assert np.array_equal(correlators.code_replica(codes[prn], phase, rate, fs, lo, hi),
                              old_paths.code_replica_repeat(codes[prn], phase, rate, fs, lo, hi))


def _sgemv_order_sums(x: np.ndarray, rep: np.ndarray, tap_starts: np.ndarray, spi: int) -> np.ndarray:
    """kernels.tap_sums' documented order in plain float32 numpy: per sum, the pair sums
    ``x_l r_l + x_l+1 r_l+1`` over the samples up to a multiple of 4, then the rest one at a
    time, added to the running sum in turn (``np.add.accumulate`` adds sequentially)."""
    k_n, n_sub, lp = x.shape[:3]
    n4 = lp - lp % 4
    idx = (np.arange(k_n)[:, None, None, None] * spi + np.arange(n_sub)[None, :, None, None] * lp
           + tap_starts[None, None, :, None] + np.arange(lp)[None, None, None, :])
    r = rep[idx][..., None]  # (K, P, M, L, 1)
    xs = x[:, :, None]  # (K, P, 1, L, 2)
    pairs = xs[:, :, :, 0:n4:2] * r[:, :, :, 0:n4:2] + xs[:, :, :, 1:n4:2] * r[:, :, :, 1:n4:2]
    terms = np.concatenate([pairs, xs[:, :, :, n4:] * r[:, :, :, n4:]], axis=3)
    return np.float32(0.0) + np.add.accumulate(terms, axis=3, dtype=np.float32)[:, :, :, -1]


def test_compiled_tap_sums_add_in_the_documented_order_bit_for_bit() -> None:
    """kernels.tap_sums against a plain numpy float32 version of its order (on any CPU): four taps
    at a time, one sample apart (the vector lanes) or not (scalar sums), and the rest one at a
    time (5 and 3 taps), sub-blocks with and without a remainder after the multiples of 4 and
    shorter than 4 samples, +-1 replicas."""
    rng = np.random.default_rng(14)
    cases = ((5, 1430, [0, 2, 3, 4, 5]), (5, 1430, [1, 2, 3, 4, 5]), (3, 1428, [0, 1, 2]), (4, 7, [0, 1, 2, 3]),
             (4, 1428, [2, 3, 4, 5]), (4, 1428, [0, 2, 4, 6]), (5, 1431, [1, 3, 5, 7, 8]), (4, 1429, [0, 1, 3, 4]),
             (4, 1430, [0, 3, 6, 9]), (8, 9, [0, 1, 2, 3, 4, 5, 6, 7]), (4, 3, [0, 1, 2, 3]))
    for n_taps, lp, tap_starts in cases:
        k_n, n_sub, spi = 3, 2, 2 * lp + 3
        x = (rng.normal(size=(k_n, n_sub, lp, 2)) * 10.0 ** rng.uniform(-2, 3, size=(k_n, n_sub, lp, 2))).astype(np.float32)
        starts = np.array(tap_starts, dtype=np.int64)
        assert starts.size == n_taps
        rep = rng.choice(np.array([-1.0, 1.0], dtype=np.float32), size=k_n * spi + lp + 8)
        out = np.empty((k_n, n_sub, n_taps, 2), dtype=np.float32)
        kernels.tap_sums(x, rep, starts, spi, out)
        assert np.array_equal(out, _sgemv_order_sums(x, rep, starts, spi))


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"),
                    reason="kernels.tap_sums follows x86-64 OpenBLAS's sgemv order; elsewhere np.matmul may add in another")
def _bank_cases() -> Iterator[tuple[Any, ...]]:
    """correlator_bank arguments: four and eight taps one and two samples apart (the one-pass
    wipe-off and vector sums), three and five (numpy's wipe-off, scalar sums), half-sample
    offsets, sub-blocks of 1428 samples and of 1142 and 5714 (not multiples of 4), one interval."""
    from spin_att_nodes.gnss.codes import ca_code_table

    codes = ca_code_table()
    rng = np.random.default_rng(14)
    fs, spi = 5.714e6, 5714
    z = (rng.normal(size=80000) + 1j * rng.normal(size=80000)).astype(np.complex64) * 3
    cases = (([-3.0, -1.0, 1.0, 3.0], 4), ([-1.5, -0.5, 0.5, 1.5], 3), ([-2.0, 0.0, 2.0], 1),
             ([-4.0, -2.0, 0.0, 2.0, 4.0], 4), ([-3.0, -1.0, 1.0, 3.0], 5), ([-1.5, -0.5, 0.5, 1.5], 1),
             (list(np.arange(-7.0, 8.0, 2.0)), 4))
    for i, (offs, n_sub) in enumerate(cases):
        yield (z, 1.7, codes[1 + i], fs, float(rng.uniform(-5e3, 5e3)), float(rng.uniform(0, 1023)), 7 + i,
               1 + 2 * i, spi, n_sub, np.array(offs))


def test_correlator_bank_equals_the_per_offset_version_it_replaced_bit_for_bit() -> None:
    """The bank (kernels.bank_sums or numpy's wipe-off and kernels.tap_sums, in OpenBLAS sgemv's
    order) gives the old per-offset np.matmul sums exactly (:func:`_bank_cases`). (On x86-64,
    whose OpenBLAS kernels sum a two-column sgemv in that order: `kernel/x86_64/sgemv_n_4.c`.)"""
    for args in _bank_cases():
        assert np.array_equal(correlators.correlator_bank(*args)[0], old_paths.correlator_bank_per_offset(*args))


def test_one_pass_bank_equals_numpys_wipe_off_then_the_tap_sums_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where numpy multiplies as the kernels do, the bank wipes and sums in one pass
    (kernels.bank_sums, called for a call's signals by kernels.banks_sums); with that check false it
    takes numpy's wipe-off and kernels.tap_sums, and every bank is the same, bit for bit."""
    if not correlators.numpy_multiplies_like_kernels():
        pytest.skip("numpy's complex64 multiply is not the fused multiply-add form here")
    one_pass = [correlators.correlator_bank(*args)[0] for args in _bank_cases()]
    calls: list[int] = []
    real_banks_sums = correlators.kernels.banks_sums  # what the bank calls (built ahead of time, or the JIT's)
    monkeypatch.setattr(correlators.kernels, "banks_sums", lambda *a: calls.append(1) or real_banks_sums(*a))
    [correlators.correlator_bank(*args) for args in _bank_cases()]
    assert len(calls) == 5  # the cases with four or eight evenly spaced taps
    monkeypatch.setattr(correlators, "numpy_multiplies_like_kernels", lambda: False)
    for args, bank in zip(_bank_cases(), one_pass, strict=True):
        assert np.array_equal(correlators.correlator_bank(*args)[0].view(np.uint64), bank.view(np.uint64))
    assert len(calls) == 5


def test_kernels_complex64_products_are_numpys_where_numpy_uses_fma() -> None:
    """kernels._cmul32 (the bank's wipe-off products) is numpy's complex64 multiply bit for bit on
    numpy's FMA loops (x86-64 AVX2 + FMA3, as its dispatch reports them), and the check that picks
    the one-pass bank says so; elsewhere the check itself decides (the other test)."""
    from numpy._core._multiarray_umath import __cpu_features__ as features

    if platform.machine() not in ("x86_64", "AMD64") or not (features.get("AVX2") and features.get("FMA3")):
        pytest.skip("numpy's complex64 multiply uses fused multiply-adds on x86-64 with AVX2 and FMA3")
    rng = np.random.default_rng(5)
    for n in (1, 7, 64, 100003):
        a, b = ((rng.normal(size=n) + 1j * rng.normal(size=n)).astype(np.complex64) * 10.0 ** rng.uniform(-3, 3, n)
                for _ in range(2))
        a, b = a.astype(np.complex64), b.astype(np.complex64)
        out = np.empty(2 * n, dtype=np.float32)
        kernels.cmul32_pairs(a.view(np.float32), b.view(np.float32), out)
        assert np.array_equal((a * b).view(np.uint32), out.view(np.uint32))
    assert correlators.numpy_multiplies_like_kernels()


def test_compiled_block_power_equals_the_numpy_sum_it_replaced_bit_for_bit() -> None:
    """The acquisition's ``sum_b |corr|^2`` (kernels.block_power) against the numpy expression it
    replaced, on one block, many blocks, one bin and values of very different sizes."""
    rng = np.random.default_rng(14)
    for shape in ((9, 20, 2048), (3, 7, 2048), (1, 1, 2048), (17, 12, 64)):
        corr = (rng.normal(size=shape) + 1j * rng.normal(size=shape)) * 10.0 ** rng.uniform(-3, 6, size=shape)
        out = np.empty((shape[0], shape[2]))
        kernels.block_power(corr, out)
        assert np.array_equal(out, np.sum(corr.real**2 + corr.imag**2, axis=1))


def test_compiled_shifted_products_equal_numpys_multiply_bit_for_bit() -> None:
    """kernels.shifted_products forms each complex product as numpy's SIMD multiply does (fused
    multiply-adds, on FMA hardware: x86-64 with AVX2, as numpy's dispatch picks it): every bin of
    negative, zero and wrapped shifts, one block and many, against the numpy slices it replaced."""
    rng = np.random.default_rng(14)
    n = acquisition.GRID_PER_MS
    for n_sub, n_blk, bins in ((4, 20, np.arange(-30, -21)), (1, 1, np.array([0, 1, -1, 2047, 2048, 5000])),
                               (8, 3, np.arange(-9000, 9000, 997))):
        spectra = (rng.normal(size=(n_sub, n_blk, n)) + 1j * rng.normal(size=(n_sub, n_blk, n))) * 1e4
        code_conj = np.conj(np.fft.fft(rng.choice([-1.0, 1.0], n)))
        assert np.array_equal(acquisition._shifted_products(spectra, bins, n_sub, code_conj),
                              old_paths.shifted_products_sliced(spectra, bins, n_sub, code_conj))


def test_compiled_filter_equals_the_lapack_loop_it_replaced() -> None:
    """The SRIF with the data-bit test and the RTS smoother (kernels) against the Python loop over
    stacked LAPACK QRs it replaced: same bit decisions, states and covariances to 1e-9, on
    tracks with half-cycle flips at 20 ms edges (known and unknown edges), missing intervals and
    a one-track burst."""
    params = tracking.TrackingParams()
    dt, k_max = 1e-3, 22
    f, q = tracking.dynamics(dt, params)
    model = tracking._Model(dt, f, np.linalg.inv(f), tracking.process_noise_information(q),
                            tracking.measurement_matrix(dt), params)
    rng = np.random.default_rng(14)
    for n_tr in (1, 9):
        t = np.arange(k_max) * dt
        flips = rng.integers(0, 2, size=(n_tr, 2))
        flips[0] = (1, 0)
        bit_phase = 0.5 * ((t[None, :] >= 0.004) * flips[:, :1] + (t[None, :] >= 0.024) * flips[:, 1:])
        phase = (0.3 * t[None, :] * rng.normal(size=(n_tr, 1)) + bit_phase + rng.normal(0, 0.03, (n_tr, k_max)) + 0.5) % 1.0 - 0.5
        amp = 3.0 + rng.normal(0, 0.2, (n_tr, k_max))
        sig = np.array([30.0, 0.05, 0.03, 0.2])
        cov = np.broadcast_to(np.diag(sig**2), (n_tr, k_max, 4, 4)).copy()
        cov[..., 0, 2] = cov[..., 2, 0] = 0.3 * sig[0] * sig[2]
        lma = LmaResult(
            doppler_offset_hz=rng.normal(0, 30.0, (n_tr, k_max)), code_offset_chips=rng.normal(0, 0.05, (n_tr, k_max)),
            phase_cycles=phase, amplitude=amp, amplitude_complex=amp + 0j, start_amplitude=amp + 0j,
            start_noise_var=np.ones((n_tr, k_max)), covariance=cov, valid=np.ones((n_tr, k_max), bool))
        valid = rng.uniform(size=(n_tr, k_max)) > 0.1
        edges = np.zeros((n_tr, k_max), bool)
        edges[:, 4::20] = True
        edges[::2] = True  # SV time unknown: every interval a candidate until a flip
        edges[:, 0] = False
        x0 = np.zeros((n_tr, 5))
        x0[:, 0], x0[:, 4] = phase[:, 0], amp[:, 0]
        sig0 = np.tile([0.5, 60.0, 5.0, 0.25, 20.0], (n_tr, 1))
        for covariance in (True, False):
            fast, fast_bits = tracking._filter_smooth(lma, valid, edges, x0, sig0, model, covariance)
            ref, ref_bits = old_paths.filter_smooth_loop(lma, valid, edges, x0, sig0, model, covariance)
            assert np.array_equal(fast_bits, ref_bits)
            np.testing.assert_allclose(fast.x, ref.x, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(fast.covariance, ref.covariance, rtol=1e-9, atol=1e-12)
        assert np.any(fast_bits < 0), "no flip tested"


def test_discriminator_equals_the_version_evaluating_its_unused_trial_bit_for_bit() -> None:
    """One iteration no longer evaluates the model at the Gauss-Newton point (nothing used it):
    every output as before, exactly; with more iterations (the trial decides the step) too.
    Banks of two tracks, 4 sub-blocks, 4 taps, as the tracker forms them, at 30 and 45 dB-Hz."""
    from spin_att_nodes.gnss.correlators import code_autocorrelation

    rng = np.random.default_rng(14)
    k_n, n_sub = 20, 4
    offs = np.array([-1.5, -0.5, 0.5, 1.5]) * 0.179
    sub_mid = (np.arange(n_sub) + 0.5) * 2.5e-4 - 5e-4
    rho = np.stack([code_autocorrelation(3), code_autocorrelation(17)])
    for amp, iterations in ((4.0, 1), (30.0, 1), (4.0, 3), (30.0, 5)):
        df, dtau = rng.normal(0.0, 40.0, (2, k_n)), rng.normal(0.0, 0.05, (2, k_n))
        theta = np.stack([amp * np.cos(rng.uniform(0, 6.3, (2, k_n))), amp * np.sin(rng.uniform(0, 6.3, (2, k_n))),
                          df, dtau], axis=-1)
        clean = discriminator.model(theta, sub_mid, 2.5e-4, offs, rho[:, None, :])[0]
        bank = clean + (rng.normal(size=clean.shape) + 1j * rng.normal(size=clean.shape)) / np.sqrt(2 * n_sub)
        args = (bank, sub_mid, 2.5e-4, offs, rho, df + rng.normal(0, 20, df.shape), dtau + rng.normal(0, 0.02, df.shape))
        new = discriminator.lma_fit(*args, iterations=iterations)
        old = old_paths.lma_fit_evaluating_trial(*args, iterations=iterations)
        for name, a in new._asdict().items():
            assert np.array_equal(a, getattr(old, name), equal_nan=True), name


def test_cn0_estimate_equals_the_np_mean_version_bit_for_bit() -> None:
    """The C/N0 means by one pairwise sum and one division, as ``np.mean`` forms them: 1 to 300 intervals."""
    rng = np.random.default_rng(14)
    for k in (1, 2, 7, 8, 9, 45, 128, 300):
        args = (rng.normal(3, 1, k) + 1j * rng.normal(0, 1, k), rng.normal(0, 0.1, k),
                rng.choice(np.array([-1, 1], dtype=np.int8), k), rng.uniform(0.1, 0.3, k), 1e-3)
        assert tracking.coherent_cn0_dbhz(*args) == old_paths.coherent_cn0_dbhz_np_mean(*args)
