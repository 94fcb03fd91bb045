"""Single differences, sigma, half-cycle repair, and the stage against the simulator's truth."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from spin_att_nodes.attitude import diff_phase as dp
from spin_att_nodes.gnss.ephemeris import SHIPPED_NAV_DIR, EphemerisSet, read_rinex_nav
from spin_att_nodes.gnss.frames import geodetic_to_ecef
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.pipeline.diff_phase import DiffPhaseConfig, DiffPhaseStage

LAM = 0.19
SMALL_BAG = Path(__file__).resolve().parents[2] / "bags" / "mica_small"


def test_single_difference_and_sigma_on_common_samples() -> None:
    t_a = np.arange(5) * 1e-3
    t_b = np.arange(1, 7) * 1e-3  # B starts one sample later and ends later
    phase_a = 100.0 + 3.0 * t_a
    phase_b = 80.25 + 2.0 * t_b
    sd = dp.single_difference(t_a, phase_a, np.full(5, 0.03), [], t_b, phase_b, np.full(6, 0.04), [], LAM)
    np.testing.assert_allclose(sd.t_rel_s, t_a[1:])
    np.testing.assert_allclose(sd.single_diff_range_m, LAM * (19.75 + 1.0 * t_a[1:]))
    np.testing.assert_allclose(sd.sigma_m, LAM * 0.05)
    assert not sd.half_cycle_corrected


def test_half_cycle_whole_arc() -> None:
    t = np.arange(6) * 1e-3
    d = 0.1 + 0.2 * t
    out, fixed = dp.repair_half_cycles(t, d, [1] * 6, [-1] * 6)
    assert fixed
    np.testing.assert_allclose(np.mod(out - d, 1.0), 0.5)


@pytest.mark.parametrize("offset", [0.5, -0.5])
def test_half_cycle_partial_arc_joins_the_agreeing_samples(offset: float) -> None:
    t = np.arange(10) * 1e-3
    true = 0.43 + 5.0 * t
    bits_a = np.ones(10, dtype=int)
    bits_b = bits_a.copy()
    bits_b[4:7] = -1  # B's decision differs on three samples: they carry half a cycle
    measured = true.copy()
    measured[4:7] += offset
    out, fixed = dp.repair_half_cycles(t, measured, bits_a, bits_b)
    assert fixed
    np.testing.assert_allclose(out, true, atol=1e-12)
    same, moved = dp.repair_half_cycles(t, true, bits_a, bits_a)
    assert not moved and np.array_equal(same, true)


def test_single_difference_flags_the_repair() -> None:
    t = np.arange(4) * 1e-3
    sd = dp.single_difference(t, np.full(4, 0.3), np.full(4, 0.01), [1, 1, 1, 1], t, np.zeros(4), np.full(4, 0.01), [-1, -1, -1, -1], LAM)
    assert sd.half_cycle_corrected
    np.testing.assert_allclose(np.mod(sd.single_diff_range_m / LAM, 1.0), 0.8)


def test_config_errors() -> None:
    with pytest.raises(ValueError, match="antenna_b"):
        DiffPhaseConfig(antenna_a="A", antenna_b="A")
    with pytest.raises(ValueError, match="baseline_body_m"):
        DiffPhaseConfig(baseline_body_m=(0.0, 0.0))


def test_stage_on_true_tracks_reproduces_the_simulator_truth() -> None:
    """The simulator's own single differences and lines of sight are an independent reference."""
    stage = DiffPhaseStage()
    outs, truth = [], {}
    with BagReader(SMALL_BAG) as reader:
        for topic, _, t_ns, msg in reader.messages(["/truth/tracks", "/gps/ephemeris", "/nav/receiver_state", "/truth/diff_phase"]):
            if topic == "/truth/diff_phase":
                truth[(msg.burst_index, msg.prn)] = msg
            else:
                outs += stage.on_message("/gnss/tracks" if topic == "/truth/tracks" else topic, msg, t_ns)
    outs += stage.finish()
    assert len(outs) == len(truth) > 100
    bursts = [o.msg.burst_index for o in outs]
    assert bursts == sorted(bursts)
    for o in outs:
        m = o.msg
        ref = truth[(m.burst_index, m.prn)]
        assert m.status_reason == "" and m.arc_id == m.burst_index and o.log_time_ns == o.msg.header.stamp.sec * 10**9 + o.msg.header.stamp.nanosec
        assert m.eci_epoch_gps_s == pytest.approx(ref.eci_epoch_gps_s)
        np.testing.assert_allclose(m.single_diff_range_m, ref.single_diff_range_m, atol=1e-9)
        assert np.degrees(np.arccos(min(1.0, float(np.dot(m.los_eci, ref.los_eci))))) < 1e-3
        np.testing.assert_allclose(m.baseline_body_m, ref.baseline_body_m)


def test_b_is_moved_to_a_sample_times_with_its_doppler() -> None:
    t_a = 5.8e-4 + np.arange(6) * 1e-3
    t_b = t_a - 1.7e-7  # each tracker times its samples on its own code epochs
    f_b = 4000.0
    phase_b = 10.0 + f_b * t_b
    phase_a = 10.3 + f_b * t_a
    sd = dp.single_difference(t_a, phase_a, np.full(6, 0.01), [], t_b, phase_b, np.full(6, 0.01), [], LAM, np.full(6, f_b))
    np.testing.assert_allclose(sd.t_rel_s, t_a)
    np.testing.assert_allclose(sd.single_diff_range_m, LAM * 0.3, atol=1e-9)
    far = dp.single_difference(t_a, phase_a, np.full(6, 0.01), [], t_a + 5e-4, phase_b, np.full(6, 0.01), [], LAM)
    assert far.t_rel_s.size == 0


def test_line_of_sight_of_many_satellites_equals_one_at_a_time() -> None:
    """diff_phase solves a burst's lines of sight in one call (issue 14): same as one record at a time."""
    eph_set = EphemerisSet(read_rinex_nav(SHIPPED_NAV_DIR / "brdc1820.10n"))
    t0 = 962_020_800.0  # 2010-07-01T12:00:00 GPS
    ephs = [e for e in (eph_set.select(p, t0) for p in range(1, 33)) if e is not None]
    rx = geodetic_to_ecef(np.radians(np.full(len(ephs), 65.1)), np.radians(np.full(len(ephs), -147.5)),
                          np.linspace(0.0, 3e5, len(ephs)))
    t = t0 + 0.5 * np.arange(len(ephs))
    many = dp.line_of_sight_eci(ephs, rx, t, t0 - 100.0)
    assert many.shape == (len(ephs), 3)
    for i, eph in enumerate(ephs):
        np.testing.assert_allclose(many[i], dp.line_of_sight_eci(eph, rx[i], t[i], t0 - 100.0), rtol=0, atol=1e-12)
