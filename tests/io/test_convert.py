"""Message <-> numpy conversion (io/convert.py): CDR round trips and duck-typed (rclpy-like) input."""
from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from spin_att_nodes.gnss.ephemeris import SHIPPED_NAV_DIR, EphemerisError, read_rinex_nav
from spin_att_nodes.io.convert import (
    GPS_EPHEMERIS,
    RECEIVER_STATE,
    RF_BURST,
    ephemeris_from_msg,
    ephemeris_to_msg,
    gps_s_to_ns,
    ns_to_gps_s,
    receiver_state_from_msg,
    receiver_state_to_msg,
    rf_burst_samples,
    rf_burst_to_msg,
)
from spin_att_nodes.io.typestore import deserialize, serialize, stamp_ns


def test_time_conversion() -> None:
    assert gps_s_to_ns(1325030400.25) == 1325030400_250000000
    assert gps_s_to_ns(0.5e-9) in (0, 1)
    assert ns_to_gps_s(1325030400_250000000) == 1325030400.25
    for t in (0.0, 962409600.0, 1325030400.123456, 1e9 + 1e-3):
        assert ns_to_gps_s(gps_s_to_ns(t)) == t


def test_ephemeris_round_trip_through_cdr() -> None:
    for eph in read_rinex_nav(SHIPPED_NAV_DIR / "brdc1820.10n")[:40]:
        msg = deserialize(serialize(ephemeris_to_msg(eph), GPS_EPHEMERIS), GPS_EPHEMERIS)
        assert stamp_ns(msg) == gps_s_to_ns(eph.toe_gps_s)
        assert ephemeris_from_msg(msg) == eph


def test_ephemeris_from_duck_typed_message() -> None:
    eph = read_rinex_nav(SHIPPED_NAV_DIR / "brdc0010.22n")[5]
    fake = SimpleNamespace(**{k: (np.uint8(v) if k == "prn" else v) for k, v in dataclasses.asdict(eph).items()})
    assert ephemeris_from_msg(fake) == eph
    fake.prn = 0
    with pytest.raises(EphemerisError, match="prn"):
        ephemeris_from_msg(fake)


def test_receiver_state_round_trip() -> None:
    cov = np.arange(9.0).reshape(3, 3)
    msg = receiver_state_to_msg(1325030400_000000007, [1, 2, 3], [4, 5, 6], 1e-4, 2e-9, cov, cov * 0.01)
    state = receiver_state_from_msg(deserialize(serialize(msg, RECEIVER_STATE), RECEIVER_STATE))
    assert state.t_gps_s == ns_to_gps_s(1325030400_000000007)
    np.testing.assert_array_equal(state.position_ecef_m, [1, 2, 3])
    np.testing.assert_array_equal(state.velocity_ecef_m_s, [4, 5, 6])
    np.testing.assert_array_equal(state.position_covariance_m2, cov)  # row-major, not transposed
    np.testing.assert_array_equal(state.velocity_covariance_m2_s2, cov * 0.01)
    assert (state.clock_bias_s, state.clock_drift_s_s) == (1e-4, 2e-9)
    with pytest.raises(ValueError, match="pos_cov_m2"):
        receiver_state_to_msg(0, [1, 2, 3], [4, 5, 6], 0, 0, np.eye(2), np.eye(3))


@pytest.mark.parametrize("shape, encoding", [((2, 30), 0), ((2, 30, 2), 1)])
def test_rf_burst_round_trip(shape: tuple[int, ...], encoding: int) -> None:
    samples = np.random.default_rng(5).integers(-3, 4, size=shape).astype(np.int8)
    msg = rf_burst_to_msg(5, 7, 1.0, 4e6, 1575.42e6, 0.0, 2, ["A", "B"], [[0, 0, 1], [0, 0, -1]], samples)
    back = deserialize(serialize(msg, RF_BURST), RF_BURST)
    assert back.encoding == encoding and back.samples_per_antenna == 30
    np.testing.assert_array_equal(rf_burst_samples(back), samples)
    np.testing.assert_array_equal(back.antenna_positions_body_m, [0, 0, 1, 0, 0, -1])
    back.samples_per_antenna = 31
    with pytest.raises(ValueError, match="samples: RfBurst 7 holds"):
        rf_burst_samples(back)
    with pytest.raises(ValueError, match="samples: expected int8"):
        rf_burst_to_msg(5, 7, 1.0, 4e6, 1575.42e6, 0.0, 2, ["A"], [[0, 0, 1]], samples)
