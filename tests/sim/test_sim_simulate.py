"""End to end: a short simulated bag, checked against geometry computed here independently."""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from spin_att_nodes.attitude import quaternion as quat
from spin_att_nodes.constants import C_M_S, CA_CHIP_RATE_HZ, OMEGA_EARTH_RAD_S
from spin_att_nodes.earth.horizon import earth_angular_radius_rad, nadir_angle_rad
from spin_att_nodes.earth.magfield import field_ecef_t
from spin_att_nodes.gnss.codes import ca_code
from spin_att_nodes.gnss.ephemeris import satellite_state
from spin_att_nodes.gnss.frames import ecef_to_eci
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import ephemeris_from_msg, ns_to_gps_s, rf_burst_samples
from spin_att_nodes.io.typestore import stamp_ns
from spin_att_nodes.sim.scenario import load_scenario
from spin_att_nodes.sim.simulate import simulate
from spin_att_nodes.sim.trajectory import Trajectory

DURATION_S = 2.0
QUANT_LOSS_DB = 0.549  # {-3,-1,1,3} at T = 1 sigma, see test_sim_ifgen.two_bit_loss_db


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, list[Any]]]:
    sc = load_scenario("mica_ideal").replace("window", duration_s=DURATION_S)
    path = tmp_path_factory.mktemp("sim") / "bag"
    counts = simulate(sc, path)
    msgs: dict[str, list[Any]] = {}
    with BagReader(path) as reader:
        assert {t: n for t, (_, n) in reader.topics.items()} == counts
        for topic, _, _, msg in reader.messages():
            msgs.setdefault(topic, []).append(msg)
    return sc, msgs


def test_every_topic_with_sensible_counts(sim_bag: tuple[Any, dict[str, list[Any]]]) -> None:
    sc, msgs = sim_bag
    n_bursts = int(DURATION_S / sc.bursts.period_s)
    assert len(msgs["/rf/bursts"]) == n_bursts
    assert len(msgs["/nav/receiver_state"]) == int(DURATION_S * sc.secondary_receiver.rate_hz) + 1
    assert len(msgs["/mag/field"]) == int(DURATION_S * sc.magnetometer.rate_hz)
    assert len(msgs["/truth/attitude"]) == len(msgs["/truth/angular_velocity"]) == int(DURATION_S * 50) + 1
    assert len(msgs["/truth/line_bias"]) == 1 and msgs["/truth/line_bias"][0].data == sc.antennas.line_bias_m
    prns = {m.prn for m in msgs["/gps/ephemeris"]}
    assert len(prns) == len(msgs["/gps/ephemeris"]) >= 24
    tracks = msgs["/truth/tracks"]
    per_burst = len(tracks) // n_bursts
    assert len(tracks) == per_burst * n_bursts and per_burst % 2 == 0
    visible = [m for m in tracks if m.status == 0 and m.antenna_id == "A" and m.burst_index == 0]
    assert len(visible) >= 8
    blocked = [m for m in tracks if m.status == 2]
    assert blocked and all("blocked" in m.status_reason for m in blocked)
    assert len(msgs["/truth/diff_phase"]) == n_bursts * len(visible)
    assert 1 <= len(msgs["/hci/crossings"]) <= 2 * DURATION_S * sc.rigid_body.spin_rate_hz + 2
    burst = msgs["/rf/bursts"][0]
    assert burst.samples_per_antenna == 130279 and list(burst.antenna_ids) == ["A", "B"]
    assert set(np.unique(burst.samples)) == {-3, -1, 1, 3}
    assert stamp_ns(burst) % 1_000_000 == 0 and burst.eci_epoch_gps_s == sc.start_gps_s


def _attitude(msgs: dict[str, list[Any]], t_ns: np.ndarray) -> np.ndarray:
    """Truth attitude interpolated (slerp between 50 Hz samples)."""
    att = msgs["/truth/attitude"]
    t_att = np.array([stamp_ns(m) for m in att])
    q_att = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w] for m in att])
    i = np.clip(np.searchsorted(t_att, t_ns) - 1, 0, len(t_att) - 2)
    f = (t_ns - t_att[i]) / (t_att[i + 1] - t_att[i])
    rv = quat.to_rotation_vector(quat.multiply(quat.conjugate(q_att[i]), q_att[i + 1]))
    return quat.multiply(q_att[i], quat.from_rotation_vector(rv * f[:, None]))


def test_single_difference_is_baseline_on_line_of_sight_plus_line_bias(sim_bag: tuple[Any, dict[str, list[Any]]]) -> None:
    """Eq. (9) with dn = 0, the LOS from the broadcast orbit and the trajectory computed here."""
    sc, msgs = sim_bag
    eph = {m.prn: ephemeris_from_msg(m) for m in msgs["/gps/ephemeris"]}
    traj = Trajectory(sc.launch)
    worst = 0.0
    for d in msgs["/truth/diff_phase"]:
        t_rel = np.asarray(d.t_rel_s)
        t_ns = stamp_ns(d) + np.round(t_rel * 1e9)
        t_win = (t_ns - stamp_ns(d)) / 1e9 + (ns_to_gps_s(stamp_ns(d)) - sc.start_gps_s)
        r_rx = traj.state_ecef(sc.window.start_after_launch_s + t_win)[0]
        t_abs = sc.start_gps_s + t_win
        tau = np.full(len(t_abs), 0.07)
        for _ in range(3):  # light time with the Sagnac rotation over tau
            r_sat = satellite_state(eph[d.prn], t_abs - tau)[0]
            ang = OMEGA_EARTH_RAD_S * tau
            r_sat = np.stack([np.cos(ang) * r_sat[:, 0] + np.sin(ang) * r_sat[:, 1],
                              -np.sin(ang) * r_sat[:, 0] + np.cos(ang) * r_sat[:, 1], r_sat[:, 2]], 1)
            tau = np.linalg.norm(r_sat - r_rx, axis=1) / C_M_S
        los_eci = ecef_to_eci(r_sat - r_rx, t_win, 0.0)
        los_eci /= np.linalg.norm(los_eci, axis=1, keepdims=True)
        q = _attitude(msgs, t_ns)
        b_eci = quat.rotate_body_to_eci(q, np.asarray(d.baseline_body_m))
        predicted = np.sum(los_eci * b_eci, axis=1) + sc.antennas.line_bias_m
        worst = max(worst, float(np.max(np.abs(np.asarray(d.single_diff_range_m) - predicted))))
        assert d.arc_id == d.burst_index
        np.testing.assert_allclose(np.asarray(d.los_eci), los_eci[len(los_eci) // 2], atol=1e-6)
    assert worst < 1e-5  # metres: 10 micrometres, integer 0


def _replica_cn0(burst: Any, track: Any, antenna: int) -> float:
    """C/N0 of one antenna's quantised samples against the replica made from the truth track."""
    s = rf_burst_samples(burst)[antenna].astype(float)
    fs = burst.sample_rate_hz
    t = np.arange(len(s)) / fs
    t_rel = np.asarray(track.t_rel_s)
    phi = CubicSpline(t_rel, np.asarray(track.carrier_phase_cycles))(t)
    wrapped = np.asarray(track.code_phase_chips)
    unwrapped = wrapped + 1023.0 * np.round((CA_CHIP_RATE_HZ * t_rel - wrapped) / 1023.0)
    assert np.all(np.abs(np.diff(unwrapped) - CA_CHIP_RATE_HZ * 1e-3) < 20.0)  # ~1023 chips per ms
    chips = CubicSpline(t_rel, unwrapped)(t)
    # bits change only at code epochs: each sample takes the bit of the grid point in its epoch
    epoch_grid = np.floor(unwrapped / 1023.0)
    idx = np.clip(np.searchsorted(epoch_grid, np.floor(chips / 1023.0), side="right") - 1, 0, len(t_rel) - 1)
    bits = np.asarray(track.data_bits)[idx]
    replica = ca_code(track.prn)[np.floor(np.remainder(chips, 1023.0)).astype(int)] * bits
    corr = np.mean(s * replica * np.exp(-2j * np.pi * (burst.if_frequency_hz * t + phi)))
    return float(10.0 * np.log10(np.abs(corr) ** 2 * fs / np.var(s)))


def test_truth_tracks_are_what_the_samples_contain(sim_bag: tuple[Any, dict[str, list[Any]]]) -> None:
    """Correlating the samples with the replica made from the truth fields recovers the truth C/N0,
    less the 2-bit loss and the other satellites' power (noise to this correlator)."""
    sc, msgs = sim_bag
    fs = sc.front_end.sample_rate_hz
    bursts = {m.burst_index: m for m in msgs["/rf/bursts"]}
    deviations: dict[tuple[str, int], list[float]] = {}
    for tr in msgs["/truth/tracks"]:
        assert set(np.unique(tr.data_bits)) <= {-1, 1}
        assert np.all(np.asarray(tr.carrier_phase_sigma_cycles) == 0.0)
        np.testing.assert_allclose(np.gradient(np.asarray(tr.carrier_phase_cycles), np.asarray(tr.t_rel_s)),
                                   np.asarray(tr.doppler_hz), atol=0.5)
        assert bool(np.all(np.asarray(tr.amplitude) > 0)) == (tr.status == 0)
        measured = _replica_cn0(bursts[tr.burst_index], tr, ["A", "B"].index(tr.antenna_id))
        if tr.status != 0:
            assert measured < 25.0  # noise only: about 10 log10(f_s / N) = 16 dB-Hz
            continue
        others = sum(float(np.asarray(o.amplitude)[0]) ** 2 / 2.0 for o in msgs["/truth/tracks"]
                     if o.burst_index == tr.burst_index and o.antenna_id == tr.antenna_id and o.prn != tr.prn)
        expected = tr.cn0_dbhz - QUANT_LOSS_DB - 10.0 * np.log10(1.0 + others)
        assert abs(10 * np.log10(float(np.asarray(tr.amplitude)[0]) ** 2 * fs / 4) - tr.cn0_dbhz) < 1e-9
        deviations.setdefault((tr.antenna_id, tr.prn), []).append(measured - expected)
    # one burst's estimate scatters by ~0.6 dB at 40 dB-Hz; the pooled mean by < 0.1 dB
    pooled = np.concatenate(list(deviations.values()))
    assert abs(np.mean(pooled)) < 0.3, np.mean(pooled)
    for key, dev in deviations.items():
        assert abs(np.mean(dev)) < 1.5, (key, dev)


def test_sensors_against_independent_models(sim_bag: tuple[Any, dict[str, list[Any]]]) -> None:
    sc, msgs = sim_bag
    traj = Trajectory(sc.launch)
    # secondary receiver: position noise of the configured size, covariance says so
    rs = msgs["/nav/receiver_state"]
    t_rs = np.array([ns_to_gps_s(stamp_ns(m)) - sc.start_gps_s for m in rs])
    err = np.array([m.position_ecef_m for m in rs]) - traj.state_ecef(sc.window.start_after_launch_s + t_rs)[0]
    assert np.all(np.abs(err) < 6 * sc.secondary_receiver.position_sigma_m)
    np.testing.assert_allclose(np.asarray(rs[0].position_covariance_m2).reshape(3, 3),
                               sc.secondary_receiver.position_sigma_m**2 * np.eye(3))
    # magnetometer: |B| is the IGRF magnitude at the rocket, within bias + noise
    mag = msgs["/mag/field"][::50]
    t_mag = np.array([ns_to_gps_s(stamp_ns(m)) - sc.start_gps_s for m in mag])
    b_meas = np.array([[m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z] for m in mag])
    r = traj.state_ecef(sc.window.start_after_launch_s + t_mag)[0]
    b_igrf = field_ecef_t(r, sc.start_gps_s)
    tol = 5 * np.sqrt(3) * (sc.magnetometer.bias_sigma_t + sc.magnetometer.noise_sigma_t)
    assert np.all(np.abs(np.linalg.norm(b_meas, axis=1) - np.linalg.norm(b_igrf, axis=1)) < tol)
    # and its direction follows the truth attitude: rotated to eci it matches IGRF
    q = _attitude(msgs, np.array([stamp_ns(m) for m in mag]))
    b_eci = quat.rotate_body_to_eci(q, b_meas)
    np.testing.assert_allclose(b_eci, ecef_to_eci(b_igrf, t_mag, 0.0), atol=tol)
    # HCI: at each reported time the boresight sits on the limb, within the timing noise
    for m in msgs["/hci/crossings"]:
        t_ns = np.array([stamp_ns(m)])
        t_win = ns_to_gps_s(stamp_ns(m)) - sc.start_gps_s
        bore_eci = quat.rotate_body_to_eci(_attitude(msgs, t_ns), np.asarray(m.boresight_body))
        r_eci = traj.state_eci([sc.window.start_after_launch_s + t_win], sc.window.start_after_launch_s)[0]
        g = nadir_angle_rad(bore_eci, r_eci) - earth_angular_radius_rad(r_eci, sc.hci.horizon_altitude_m)
        spin_rad_s = 2 * np.pi * sc.rigid_body.spin_rate_hz
        assert abs(g[0]) < 5 * m.timing_sigma_s * spin_rad_s


def test_same_seed_same_bytes_other_seed_other_samples(tmp_path: Path) -> None:
    sc = load_scenario("mica_ideal").replace("window", duration_s=0.5)

    def raw(path: Path) -> dict[str, list[bytes]]:
        out: dict[str, list[bytes]] = {}
        with BagReader(path) as reader:
            for topic, _, t_ns, data in reader.raw_messages():
                out.setdefault(topic, []).append(t_ns.to_bytes(8, "little") + data)
        return out

    simulate(sc, tmp_path / "a")
    simulate(sc, tmp_path / "b")
    simulate(sc.replace_seed(sc.seed + 1), tmp_path / "c")
    a, b, c = raw(tmp_path / "a"), raw(tmp_path / "b"), raw(tmp_path / "c")
    assert a == b
    assert a["/rf/bursts"] != c["/rf/bursts"]


def test_continuous_signal_has_no_jumps_between_pieces_and_bursts() -> None:
    from spin_att_nodes.io.convert import gps_s_to_ns
    from spin_att_nodes.sim.geometry import SignalGeometry
    from spin_att_nodes.sim.simulate import build_flight, select_ephemerides

    sc = load_scenario("mica_ideal").replace("bursts", mode="continuous", period_s=0.05, duration_s=0.05)
    sc = sc.replace("window", duration_s=0.1)
    geometry = SignalGeometry(build_flight(sc), select_ephemerides(sc), gps_s_to_ns(sc.start_gps_s),
                              sc.burst_starts_rel_s)
    fs = sc.front_end.sample_rate_hz
    pieces: dict[tuple[int, int], list[tuple[float, Any]]] = {}
    for k in range(len(sc.burst_starts_rel_s)):
        burst = geometry.burst(k)
        for p in burst.pieces:
            pieces.setdefault((p.antenna, p.prn), []).append((burst.offset_s, p))
    joins = 0
    for seq in pieces.values():
        for (off_a, a), (off_b, b) in itertools.pairwise(seq):
            t_next = off_b + b.n0 / fs  # the first sample after piece a, window time
            # piece a extrapolated by one sample vs piece b at its first sample
            phase_a = a.carrier_phase_cycles(t_next - off_a)
            assert abs(phase_a - b.carrier_phase_cycles(t_next - off_b)) < 1e-5
            assert abs(a.chips(t_next - off_a) - (b.chips(t_next - off_b) + CA_CHIP_RATE_HZ * (off_b - off_a))) < 1e-6
            joins += 1
    assert joins >= 3 * len(pieces)  # 2 bursts x 2 pieces each


def test_a_failure_before_the_first_burst_is_raised_as_itself_and_the_bag_finalized(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import spin_att_nodes.sim.simulate as simulate_module

    def broken(*args: Any) -> list[Any]:
        raise ValueError("sensor messages: no magnetometer model")

    monkeypatch.setattr(simulate_module, "_sensor_messages", broken)
    sc = load_scenario("mica_ideal").replace("window", duration_s=0.5)
    with pytest.raises(ValueError, match="no magnetometer model"):  # not masked by the cleanup
        simulate(sc, tmp_path / "bag")
    with BagReader(tmp_path / "bag") as reader:  # finalized: it opens, with nothing written
        assert sum(n for _, n in reader.topics.values()) == 0
