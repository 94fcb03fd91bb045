"""The fast IF synthesis and RF-chain filter (sim/ifgen.py, issue 14), the pieces' polynomials
fitted for all bursts at once (sim/geometry.py) and the truth evaluated for all pieces of a burst
at once (sim/truth.py) against the old code paths kept in :mod:`old_sim_paths`: the same samples
to rounding, the same quantised samples, the same polynomials and truth bit for bit, and the same
bag, byte for byte.

Tolerance: the unquantised samples agree to 1e-12 (they differ by a few 1e-16): the kernels
interpolate the reflections' gain and phase directly, where the old path interpolated them into
a complex gain and split it again (``abs``, ``angle``), and the band-pass runs as a zero-padded
convolution instead of a length-n FFT; both differ only in float rounding. The quantiser sees
such a change only for a sample within ~1e-15 of a threshold, so the bags are identical (the
60 s default flight too: 20409 messages, checked when this was written).
"""
from __future__ import annotations

import dataclasses
import glob
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import old_sim_paths as old
import pytest
from mcap.reader import make_reader

from spin_att_nodes.io.convert import gps_s_to_ns
from spin_att_nodes.sim import ifgen, rigid_body, simulate, truth
from spin_att_nodes.sim.geometry import BurstSignals, SignalGeometry
from spin_att_nodes.sim.scenario import Scenario, load_scenario

DURATION_S = 1.5


@pytest.fixture(scope="module")
def world() -> tuple[Scenario, BurstSignals, ifgen.NavBits]:
    """The default (realistic) scenario's first burst: every satellite with its vehicle reflections."""
    sc = load_scenario().replace("window", duration_s=DURATION_S)
    eph = simulate.select_ephemerides(sc)
    geometry = SignalGeometry(simulate.build_flight(sc), eph, gps_s_to_ns(sc.start_gps_s), sc.burst_starts_rel_s)
    nav = ifgen.NavBits(sc.seed, sc.start_gps_s - 2.0, sc.start_gps_s + DURATION_S + 2.0, sorted(eph))
    return sc, geometry.burst(0), nav


@pytest.mark.parametrize(("complex_samples", "multipath"), [(False, None), (True, None), (False, (0.3, 0.2))])
def test_samples_equal_the_old_path(world: tuple[Scenario, BurstSignals, ifgen.NavBits], complex_samples: bool,
                                    multipath: tuple[float, float] | None) -> None:
    sc, burst, nav = world
    fe, rf = sc.front_end, sc.errors.rf_chains
    assert any(p.reflections for p in burst.pieces)  # the reflection gain is exercised
    args = (burst.pieces, 2, burst.n_samples, fe.sample_rate_hz, fe.if_frequency_hz, burst.stamp_ns // 1_000_000, nav,
            complex_samples)
    new = ifgen.synthesize(*args, np.random.default_rng(5), multipath)
    ref = old.synthesize(*args, np.random.default_rng(5), multipath)
    np.testing.assert_allclose(new, ref, rtol=0.0, atol=1e-12)
    delays = np.array([0.0, rf.differential_group_delay_s])
    filt = (fe.sample_rate_hz, fe.if_frequency_hz, rf.bandwidth_hz, rf.filter_order, delays)
    new_f, ref_f = ifgen.band_limit(new, *filt), old.band_limit(ref, *filt)
    np.testing.assert_allclose(new_f, ref_f, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(ifgen.quantize_burst(new_f, 2, fe.agc_threshold_sigma),
                                  ifgen.quantize_burst(ref_f, 2, fe.agc_threshold_sigma))


def test_reflection_grids_and_quantiser_equal_the_old_path_bit_for_bit(
        world: tuple[Scenario, BurstSignals, ifgen.NavBits]) -> None:
    _, burst, _ = world
    rng = np.random.default_rng(11)
    # the burst's own pieces (those with reflectors), and random ones with 1 to 4 rays of any size
    random = [dataclasses.replace(burst.pieces[0], reflections=tuple(
        (float(rng.uniform(0.0, 0.9)), rng.standard_normal(ifgen.POLY_DEGREE + 1) * 10.0 ** rng.uniform(-3, 1))
        for _ in range(rng.integers(1, 5)))) for _ in range(200)]
    for pieces in ([p for p in burst.pieces if p.reflections], random, []):
        g_abs, g_rad = ifgen.reflection_grids(pieces)
        assert g_abs.shape == g_rad.shape == (len(pieces), ifgen.REFLECTION_GRID)
        for p, a, r in zip(pieces, g_abs, g_rad, strict=True):
            want_abs, want_rad = old.reflection_grid(p)
            np.testing.assert_array_equal(a, want_abs)
            np.testing.assert_array_equal(r, want_rad)
    x = rng.standard_normal((2, 5001)) * 3.0
    x[0, :4] = [0.0, -0.0, np.nan, -np.inf]
    for bits in (1, 2):
        for rail in (x[0], x[1], (x[0] + 1j * x[1]).imag):  # a strided rail too
            np.testing.assert_array_equal(ifgen.quantize(rail, bits, 1.3), old.quantize(rail, bits, 1.3))


def test_samples_do_not_depend_on_the_number_of_threads(world: tuple[Scenario, BurstSignals, ifgen.NavBits],
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    sc, burst, nav = world
    fe = sc.front_end
    args = (burst.pieces, 2, burst.n_samples, fe.sample_rate_hz, fe.if_frequency_hz, burst.stamp_ns // 1_000_000, nav,
            False)
    many = ifgen.synthesize(*args, np.random.default_rng(5))
    with ThreadPoolExecutor(max_workers=1) as one:
        monkeypatch.setattr(ifgen, "_block_pool", lambda: one)
        single = ifgen.synthesize(*args, np.random.default_rng(5))
    np.testing.assert_array_equal(many, single)


def test_piece_fit_and_truth_dynamics_equal_numpy_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    nodes = ifgen.lobatto_nodes()
    for _ in range(500):
        y = rng.standard_normal(len(nodes)) * 10.0 ** rng.uniform(-3, 8) + rng.uniform(-1e5, 1e5)
        np.testing.assert_array_equal(ifgen._polyfit(nodes, y), np.polyfit(nodes, y, ifgen.POLY_DEGREE))
        state = rng.standard_normal(7) * 10.0 ** rng.uniform(-3, 3, 7)
        inertia, damping = rng.uniform(0.1, 10.0, 3), rng.uniform(0.0, 1.0)
        np.testing.assert_array_equal(rigid_body.derivative(state, inertia, damping),
                                      old.rigid_body_derivative(state, inertia, damping))


def test_pieces_and_truth_equal_the_old_path_bit_for_bit() -> None:
    sc = load_scenario().replace("window", duration_s=DURATION_S)
    eph = simulate.select_ephemerides(sc)
    geometry = SignalGeometry(simulate.build_flight(sc), eph, gps_s_to_ns(sc.start_gps_s), sc.burst_starts_rel_s)
    fs = sc.front_end.sample_rate_hz
    t_rel = truth.truth_grid(geometry.n_samples, fs, sc.truth.grid_step_s)
    for k in range(len(sc.burst_starts_rel_s)):
        new, ref = geometry.burst(k), old.geometry_burst(geometry, k)
        assert new.info == ref.info and new.los_eci.keys() == ref.los_eci.keys()
        assert any(p.reflections for p in new.pieces)
        assert len(new.pieces) == len(ref.pieces)
        for p, q in zip(new.pieces, ref.pieces, strict=True):
            assert (p.prn, p.antenna, p.n0, p.n1, p.t_mid_s, p.half_s, p.phase_int_cycles, p.amplitude) == (
                q.prn, q.antenna, q.n0, q.n1, q.t_mid_s, q.half_s, q.phase_int_cycles, q.amplitude)
            np.testing.assert_array_equal(p.phase_coef, q.phase_coef)
            np.testing.assert_array_equal(p.chip_coef, q.chip_coef)
            assert [a for a, _ in p.reflections] == [a for a, _ in q.reflections]
            for (_, c), (_, d) in zip(p.reflections, q.reflections, strict=True):
                np.testing.assert_array_equal(c, d)
        by_key: dict[tuple[int, int], list[ifgen.SignalPiece]] = {}
        for p in new.pieces:
            by_key.setdefault((p.antenna, p.prn), []).append(p)
        # two pieces per key as well: the time grid split between them
        halves = [[dataclasses.replace(p, n1=p.n0 + 60000), dataclasses.replace(p, n0=p.n0 + 60000,
                                                                               phase_int_cycles=p.phase_int_cycles + 1)]
                  for pcs in by_key.values() for p in pcs]
        for pieces in (list(by_key.values()), halves):
            got, want = truth._piece_values(pieces, t_rel, fs), old.piece_values(pieces, t_rel, fs)
            assert got.keys() == want.keys()
            for name in got:
                np.testing.assert_array_equal(got[name], want[name], err_msg=name)


def _messages(bag: Path) -> list[tuple[str, int, bytes]]:
    with open(glob.glob(str(bag / "*.mcap"))[0], "rb") as f:
        return [(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def test_bag_is_byte_identical_to_the_old_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sc = load_scenario().replace("window", duration_s=DURATION_S)
    simulate.simulate(sc, tmp_path / "fast")
    monkeypatch.setattr(simulate, "synthesize", old.synthesize)
    monkeypatch.setattr(simulate, "band_limit", old.band_limit)
    monkeypatch.setattr(ifgen, "quantize", old.quantize)
    monkeypatch.setattr(ifgen, "reflection_grids", lambda pieces: (
        np.array([old.reflection_grid(p)[0] for p in pieces]).reshape(-1, ifgen.REFLECTION_GRID),
        np.array([old.reflection_grid(p)[1] for p in pieces]).reshape(-1, ifgen.REFLECTION_GRID)))
    monkeypatch.setattr(SignalGeometry, "burst", old.geometry_burst)
    monkeypatch.setattr(truth, "_piece_values", old.piece_values)
    simulate.simulate(sc, tmp_path / "old")
    fast, ref = _messages(tmp_path / "fast"), _messages(tmp_path / "old")
    assert sum(topic == "/rf/bursts" for topic, _, _ in ref) == 3
    assert fast == ref


def test_a_forked_child_synthesises_with_its_own_threads(world: tuple[Scenario, BurstSignals, ifgen.NavBits]) -> None:
    import multiprocessing

    sc, burst, nav = world
    fe = sc.front_end
    args = (burst.pieces, 2, burst.n_samples, fe.sample_rate_hz, fe.if_frequency_hz, burst.stamp_ns // 1_000_000, nav,
            False)
    here = ifgen.synthesize(*args, np.random.default_rng(5))  # the parent's pool exists now
    with multiprocessing.get_context("fork").Pool(1) as pool:
        there = pool.apply_async(_synthesize_in_child, (args,)).get(timeout=120)
    np.testing.assert_array_equal(here, there)


def _synthesize_in_child(args: tuple[object, ...]) -> np.ndarray:
    return ifgen.synthesize(*args, np.random.default_rng(5))  # type: ignore[arg-type]
