"""Each error source of the realistic world against an independent computation (issue 12).

Small and analytic: no bag is simulated here.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import welch

from spin_att_nodes.constants import CA_CHIP_RATE_HZ, LAMBDA_L1_M
from spin_att_nodes.gnss.antex import AntexError, range_error_m, read_antex, write_antex
from spin_att_nodes.gnss.codes import ca_code
from spin_att_nodes.io.convert import gps_s_to_ns
from spin_att_nodes.sim.clock import ClockModel
from spin_att_nodes.sim.geometry import SignalGeometry
from spin_att_nodes.sim.ifgen import NavBits, Ray, band_limit, fit_piece, lobatto_nodes, synthesize
from spin_att_nodes.sim.pattern import PatchPattern, pattern_grid
from spin_att_nodes.sim.reflections import reflect
from spin_att_nodes.sim.scenario import Reflector, load_scenario
from spin_att_nodes.sim.simulate import build_flight, select_ephemerides
from spin_att_nodes.sim.world import apply_mag_calibration, draw_world, extra_field_ecef_t, remove_mag_calibration

BORESIGHT = np.array([0.0, 0.0, 1.0])
FS, F_IF = 5.714e6, 1.405e6


def _los(zenith_deg: np.ndarray, azimuth_deg: np.ndarray) -> np.ndarray:
    """Unit LOS in body for boresight +z: antenna north = body x, east = -body y (E = N x U)."""
    z, a = np.radians(zenith_deg), np.radians(azimuth_deg)
    return np.stack([np.sin(z) * np.cos(a), -np.sin(z) * np.sin(a), np.cos(z)], axis=-1)


def test_pcv_read_back_from_an_antex_file_equals_the_model_at_the_grid_points(tmp_path: Path) -> None:
    units = [PatchPattern(np.array([0.0011, -0.0007, 0.055]), -0.008, np.array([0.002, -0.003, 0.001, 0.0015])),
             PatchPattern(np.array([-0.0004, 0.0009, 0.057]), -0.008, np.array([-0.001, 0.002, -0.0025, 0.0005]))]
    path = tmp_path / "patch.atx"
    write_antex(path, [pattern_grid(u, f"SPINATT_{k}      NONE") for k, u in enumerate(units)])
    read = read_antex(path)
    assert sorted(read) == ["SPINATT_0      NONE", "SPINATT_1      NONE"]
    zen, az = np.meshgrid(np.arange(0.0, 91.0, 5.0), np.arange(0.0, 361.0, 5.0))
    for k, unit in enumerate(units):
        entry = read[f"SPINATT_{k}      NONE"]
        np.testing.assert_allclose(entry.pco_neu_m, unit.pco_neu_m, atol=5e-6)  # the file's 0.01 mm
        np.testing.assert_allclose(entry.pcv_at_m(zen, az), unit.pcv_at_m(zen, az), atol=5e-6)
        # the whole correction along lines of sight at the grid points (off the poles)
        los = _los(zen[:, 1:], az[:, 1:])
        np.testing.assert_allclose(range_error_m(entry, los, BORESIGHT), range_error_m(unit, los, BORESIGHT), atol=1e-5)
    # the two units differ by mm near the horizon: the pattern does not cancel in the single difference
    diff = units[0].pcv_at_m(80.0, az[:, 0]) - units[1].pcv_at_m(80.0, az[:, 0])
    assert 1e-3 < np.max(np.abs(diff)) < 1e-2


def test_antex_noazi_entry_typed_by_hand(tmp_path: Path) -> None:
    def rec(body: str, label: str) -> str:
        return f"{body:<60}{label:<20}"
    lines = [rec("     1.4            M", "ANTEX VERSION / SYST"), rec("", "END OF HEADER"), rec("", "START OF ANTENNA"),
             rec("HANDPATCH       NONE", "TYPE / SERIAL NO"), rec("     0.0", "DAZI"),
             rec("     0.0  90.0  30.0", "ZEN1 / ZEN2 / DZEN"), rec("     1", "# OF FREQUENCIES"),
             rec("   G01", "START OF FREQUENCY"), rec("      1.00     -2.00     60.00", "NORTH / EAST / UP"),
             "   NOAZI    0.00   -1.50   -4.00   -9.00", rec("   G01", "END OF FREQUENCY"), rec("", "END OF ANTENNA")]
    path = tmp_path / "hand.atx"
    path.write_text("\n".join(lines) + "\n")
    entry = read_antex(path)["HANDPATCH       NONE"]
    np.testing.assert_allclose(entry.pco_neu_m, [0.001, -0.002, 0.060])
    np.testing.assert_allclose(entry.pcv_at_m([0.0, 30.0, 45.0, 90.0], [0.0, 90.0, 200.0, 0.0]),
                               [0.0, -0.0015, -0.00275, -0.009])
    # boresight: -PCO_up; 90 deg off toward north: -PCO_north + PCV(90)
    np.testing.assert_allclose(range_error_m(entry, np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), BORESIGHT),
                               [-0.060, -0.001 - 0.009], atol=1e-12)
    path.write_text("\n".join([*lines[:9], "   NOAZI    0.00   -1.50", *lines[10:]]) + "\n")
    with pytest.raises(AntexError, match="expected 4 PCV values"):
        read_antex(path)


def _direct_piece(n: int, amplitude: float, rays: list[Ray]):  # type: ignore[no-untyped-def]
    x = lobatto_nodes()
    tau = np.full(x.size, 0.0712345)
    return fit_piece(7, 0, 0, n, FS, x, tau, np.full(x.size, 0.25), amplitude, rays)


def test_multipath_phase_of_one_flat_reflector_equals_the_two_ray_formula() -> None:
    h_m, gamma, rolloff = 0.13, 0.3, 10.0
    # a wall beside the antenna (normal -y, toward it): the mirrored ray keeps its off-boresight
    # angle, so its amplitude is gamma itself
    wall = Reflector(point_body_m=(0.0, h_m, 0.3), normal_body=(0.0, -1.0, 0.0), radius_m=50.0)
    antenna = np.array([0.1, 0.0, 0.3])
    n = 5714  # 1 ms
    nav = NavBits(1, 0.0, 10.0, [7])
    for elev_deg in (10.0, 25.0, 40.0, 55.0):  # elevation above the wall's plane
        e = math.radians(elev_deg)
        los = np.array([[math.cos(e) * 0.6, -math.sin(e), math.cos(e) * 0.8]])
        ray = reflect(antenna, los, wall, gamma, BORESIGHT, rolloff)
        delta, alpha = 2.0 * h_m * math.sin(e), gamma  # independent: the two-ray excess path
        assert ray.excess_path_m[0] == pytest.approx(delta, rel=1e-12)
        assert ray.relative_amplitude[0] == pytest.approx(alpha, rel=1e-12)
        piece = _direct_piece(n, 50.0, [Ray(float(alpha), np.full(5, delta / 2.99792458e8))])
        samples = synthesize([piece], 1, n, FS, F_IF, 1000, nav, True, np.random.default_rng(0))[0]
        t = np.arange(n) / FS
        chips = CA_CHIP_RATE_HZ * (t - 0.0712345)
        code = ca_code(7)[np.floor(np.remainder(chips, 1023.0)).astype(int)]
        bits = nav.bits(7, np.floor((1.0 + t - 0.0712345) / 0.020).astype(np.int64))
        replica = code * bits * np.exp(-2j * np.pi * (F_IF * t + 0.25))
        measured = float(np.angle(np.mean(samples * replica)))
        # two-ray: direct + alpha exp(j(pi - 2 pi delta / lambda))
        expected = float(np.angle(1.0 + alpha * np.exp(1j * (math.pi - 2.0 * math.pi * delta / LAMBDA_L1_M))))
        assert measured == pytest.approx(expected, abs=2e-3)
        assert abs(expected) > 0.02  # the reflection is really there
    # the deck below the antenna: the ray arrives from off-boresight 90 + elevation, weaker by the gain law
    deck = Reflector(point_body_m=(0.0, 0.0, 0.0), normal_body=(0.0, 0.0, 1.0), radius_m=50.0)
    e = math.radians(30.0)
    ray = reflect(np.array([0.0, 0.0, h_m]), np.array([[math.cos(e), 0.0, math.sin(e)]]), deck, gamma, BORESIGHT, rolloff)
    assert ray.excess_path_m[0] == pytest.approx(2.0 * h_m * math.sin(e), rel=1e-12)
    assert ray.relative_amplitude[0] == pytest.approx(gamma * 10.0 ** (-rolloff * ((120 / 90) ** 2 - (60 / 90) ** 2) / 20), rel=1e-12)
    # a satellite below the plane, or a specular point off a small disc, gives no ray
    small = Reflector(point_body_m=(0.0, 0.0, 0.0), normal_body=(0.0, 0.0, 1.0), radius_m=0.05)
    none = reflect(antenna, np.array([[0.0, 0.6, -0.8], [0.0, 0.8, 0.6]]), small, gamma, BORESIGHT, rolloff)
    np.testing.assert_array_equal(none.relative_amplitude, 0.0)


def test_band_pass_response_measured_from_the_spectrum_matches_the_bandwidth() -> None:
    rng = np.random.default_rng(3)
    noise = rng.standard_normal((2, 2**21))
    for bandwidth in (1.5e6, 2.0e6, 2.5e6):
        out = band_limit(noise, FS, F_IF, bandwidth, 4, np.array([0.0, 0.0]))
        f, psd = welch(out[0], FS, nperseg=1024)
        peak = np.median(psd[np.abs(f - F_IF) < 0.2 * bandwidth])
        above = f[psd >= 0.5 * peak]  # the -3 dB band, to one bin
        width = above.max() - above.min()
        assert width == pytest.approx(bandwidth, abs=2.5 * FS / 1024)
        skirt = np.abs(np.abs(f - F_IF) - 0.55 * bandwidth) < 0.01 * bandwidth  # x = 1.1: the order-4 skirt
        assert np.mean(psd[skirt]) / peak == pytest.approx(1.0 / (1.0 + 1.1**8), rel=0.1)
    # differential group delay: the cross-spectrum phase slope of the two chains is -2 pi tau
    tau = 3.0e-9
    same = np.stack([noise[0], noise[0]])
    out = band_limit(same, FS, F_IF, 2.5e6, 4, np.array([0.0, tau]))
    spec = np.fft.rfft(out[1]) * np.conj(np.fft.rfft(out[0]))
    f = np.fft.rfftfreq(out.shape[1], 1.0 / FS)
    band = np.abs(f - F_IF) < 1.0e6
    slope = np.polyfit(f[band], np.unwrap(np.angle(spec[band])), 1)[0]
    assert slope == pytest.approx(-2.0 * math.pi * tau, rel=1e-6)


def test_magnetometer_calibration_round_trips_and_each_term_does_what_it_says() -> None:
    sc = load_scenario()
    world = draw_world(sc)
    rng = np.random.default_rng(5)
    b = 5e-5 * rng.standard_normal((200, 3))
    np.testing.assert_allclose(remove_mag_calibration(apply_mag_calibration(b, world), world), b, rtol=0, atol=1e-18)
    c = world.mag_calibration_matrix()
    assert 1e-4 < np.max(np.abs(c - np.eye(3))) < 0.05  # a few tenths of a percent / degree
    import dataclasses
    zero = {"mag_scale": np.zeros(3), "mag_nonorthogonality_rad": np.zeros(3), "mag_misalignment_rad": np.zeros(3),
            "mag_soft_iron": np.zeros((3, 3)), "mag_hard_iron_t": np.zeros(3)}
    scale = dataclasses.replace(world, **{**zero, "mag_scale": np.array([0.01, -0.02, 0.005])})
    np.testing.assert_allclose(apply_mag_calibration(b, scale), b * [1.01, 0.98, 1.005], rtol=1e-12)
    angle = np.array([0.0, 0.0, math.radians(0.5)])
    mis = dataclasses.replace(world, **{**zero, "mag_misalignment_rad": angle})
    m = apply_mag_calibration(b, mis)
    np.testing.assert_allclose(np.linalg.norm(m, axis=1), np.linalg.norm(b, axis=1), rtol=1e-12)
    cos = np.sum(m[:, :2] * b[:, :2], axis=1) / (np.linalg.norm(m[:, :2], axis=1) * np.linalg.norm(b[:, :2], axis=1))
    np.testing.assert_allclose(np.degrees(np.arccos(np.clip(cos, -1, 1))), 0.5, atol=1e-5)
    hard = dataclasses.replace(world, **{**zero, "mag_hard_iron_t": np.array([1e-7, 2e-7, -3e-7])})
    np.testing.assert_allclose(apply_mag_calibration(b, hard) - b, np.tile([1e-7, 2e-7, -3e-7], (200, 1)), atol=1e-20)


def test_line_bias_drift_matches_its_configured_rate() -> None:
    sc = load_scenario("mica_ideal").replace("window", duration_s=20.0)
    rate = 2.0e-5
    sc = sc.replace("errors", rf_chains=sc.errors.rf_chains.__class__(
        **{**sc.errors.rf_chains.__dict__, "enabled": True, "line_bias_drift_m_s": rate}))
    # both antennas at one point: the single difference is the line bias alone
    sc = sc.replace("antennas", positions_body_m=((0.0, 0.0, 0.4), (0.0, 0.0, 0.4)))
    geometry = SignalGeometry(build_flight(sc), select_ephemerides(sc), gps_s_to_ns(sc.start_gps_s), sc.burst_starts_rel_s)
    offsets = np.asarray(sc.burst_starts_rel_s)
    for (a, prn), phi in geometry.phi_cycles.items():
        if a != 0:
            continue
        d_m = LAMBDA_L1_M * (phi - geometry.phi_cycles[(1, prn)])[:, 0, 0]
        slope, intercept = np.polyfit(offsets, d_m, 1)
        assert slope == pytest.approx(rate, rel=1e-4)
        assert intercept == pytest.approx(sc.antennas.line_bias_m, abs=1e-6)


def test_flicker_frequency_noise_has_the_flat_allan_deviation_of_its_h_minus1() -> None:
    cfg = load_scenario("mica_ideal").receiver_clock
    import dataclasses
    cfg = dataclasses.replace(cfg, bias_noise_psd_s2_s=0.0, drift_noise_psd_s2_s3=0.0)
    h = 1e-20
    adev = {1.0: [], 10.0: []}
    for seed in range(4):
        clock = ClockModel(cfg, 0.0, 400.0, np.random.default_rng(seed), h_minus1=h)
        t = np.arange(0.0, 400.0, 0.1)
        bias = clock.bias_s(t)
        for tau in adev:
            m = round(tau / 0.1)
            y = (bias[m::m] - bias[:-m:m]) / tau  # mean frequency over consecutive tau intervals
            adev[tau].append(np.sqrt(0.5 * np.mean(np.diff(y) ** 2)))
    expected = math.sqrt(2.0 * math.log(2.0) * h)
    for tau, values in adev.items():
        assert np.mean(values) == pytest.approx(expected, rel=0.3), tau


def test_field_beyond_igrf_is_a_few_hundred_nt_and_smooth_along_the_path() -> None:
    sc = load_scenario()
    flight = build_flight(sc.replace("window", duration_s=10.0))
    t = np.arange(0.0, 10.0, 0.5)
    r = flight.com_ecef(t)[0]
    extra = extra_field_ecef_t(r, flight.world)
    ef = sc.errors.external_field
    total_sigma = math.hypot(ef.external_sigma_t, ef.crustal_sigma_t)
    assert 0.1 * total_sigma < np.linalg.norm(extra[0]) < 5.0 * total_sigma
    speed_m_s = np.linalg.norm(np.diff(r, axis=0), axis=1) / 0.5
    # along the path the crustal part changes at most by 2 pi |a| v / L per second
    max_rate = 2 * math.pi * np.sum(np.abs(flight.world.crustal_amplitudes_t), axis=0) * speed_m_s.max() / ef.correlation_length_m
    assert np.all(np.abs(np.diff(extra, axis=0)) / 0.5 <= max_rate + 1e-15)
