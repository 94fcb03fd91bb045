"""io/gpstime.py: GPS time <-> ROS time (UTC, Unix epoch) with the IERS leap-second list."""
from __future__ import annotations

from datetime import UTC, datetime

import pytest

from spin_att_nodes.gnss.ephemeris import SHIPPED_NAV_DIR, rinex_leap_seconds
from spin_att_nodes.io.gpstime import (
    LeapSecondError,
    gps_minus_utc_s,
    gps_to_ros_ns,
    leap_second_table,
    leap_seconds_for,
    parse_leap_seconds_list,
    ros_to_gps_ns,
    utc_datetime,
    utc_to_gps_ns,
)

S = 1_000_000_000
# Published GPS times (s since 1980-01-06) of UTC instants, e.g. the US Naval Observatory's and
# every GPS-time converter: 2017-01-01 00:00:00 UTC = GPS 1167264018 (GPS - UTC = 18 s).
GPS_2017 = 1_167_264_018
UNIX_2017 = 1_483_228_800  # 2017-01-01 00:00:00 UTC in POSIX seconds
UNIX_2022 = 1_640_995_200  # 2022-01-01 00:00:00 UTC


def test_gps_minus_utc_is_18_s_on_2022_01_01() -> None:
    t_gps = (UNIX_2022 - 315_964_800 + 18) * S + 3_600 * S + 123
    assert gps_minus_utc_s(t_gps) == 18
    assert gps_to_ros_ns(t_gps) == (UNIX_2022 + 3_600) * S + 123
    assert utc_datetime(gps_to_ros_ns(t_gps)) == datetime(2022, 1, 1, 1, 0, 0, tzinfo=UTC)
    assert ros_to_gps_ns(gps_to_ros_ns(t_gps)) == t_gps


def test_the_leap_second_at_the_end_of_2016() -> None:
    assert utc_to_gps_ns(datetime(2017, 1, 1)) == GPS_2017 * S
    assert utc_to_gps_ns(datetime(2016, 12, 31, 23, 59, 59)) == (GPS_2017 - 2) * S  # 23:59:60 lies between
    assert gps_minus_utc_s((GPS_2017 - 2) * S) == 17
    assert gps_minus_utc_s(GPS_2017 * S) == 18
    # the inserted second 23:59:60 has no POSIX time: it maps onto 23:59:59 a second time
    assert gps_to_ros_ns((GPS_2017 - 2) * S + S // 2) == (UNIX_2017 - 1) * S + S // 2
    assert gps_to_ros_ns((GPS_2017 - 1) * S + S // 2) == (UNIX_2017 - 1) * S + S // 2
    assert gps_to_ros_ns(GPS_2017 * S) == UNIX_2017 * S
    # and back: every POSIX time outside it is exact both ways
    for t_ros in ((UNIX_2017 - 2) * S + 7, (UNIX_2017 - 1) * S, UNIX_2017 * S, UNIX_2017 * S + 1):
        assert gps_to_ros_ns(ros_to_gps_ns(t_ros)) == t_ros
    assert ros_to_gps_ns((UNIX_2017 - 1) * S) == (GPS_2017 - 2) * S  # the first 23:59:59


def test_the_table_is_the_iers_list() -> None:
    table = leap_second_table()
    assert utc_datetime(table.expires_unix_s * S).date().isoformat() == "2026-06-28"
    steps = dict(zip((utc_datetime(int(t) * S).date().isoformat() for t in table.utc_unix_s), table.gps_minus_utc_s,
                     strict=True))
    assert steps["1981-07-01"] == 1 and steps["2015-07-01"] == 17 and steps["2017-01-01"] == 18
    assert len(steps) == 19  # 1980-01-01 (0 s) and the 18 leap seconds since
    assert gps_minus_utc_s(0) == 0 and gps_minus_utc_s(-S) == 0
    with pytest.raises(LeapSecondError, match=r"x\.list: no leap-second lines"):
        parse_leap_seconds_list("# nothing\n", "x.list")


@pytest.mark.parametrize("name, expected", [("brdc0010.22n", 18), ("brdc1820.10n", 15)])
def test_rinex_leap_seconds_agree_with_the_table(name: str, expected: int) -> None:
    path = SHIPPED_NAV_DIR / name
    assert rinex_leap_seconds(path) == expected
    day = {"brdc0010.22n": datetime(2022, 1, 1, 12), "brdc1820.10n": datetime(2010, 7, 1, 12)}[name]
    leap, source = leap_seconds_for(utc_to_gps_ns(day), rinex_leap_seconds(path), name)
    assert (leap, source) == (expected, f"{name} LEAP SECONDS (agrees with the IERS table)")


def test_a_rinex_value_that_disagrees_is_refused() -> None:
    t = utc_to_gps_ns(datetime(2022, 1, 1))
    with pytest.raises(LeapSecondError, match=r"^nav.rnx: LEAP SECONDS 19 disagrees with the leap-second table \(18 s"):
        leap_seconds_for(t, 19, "nav.rnx")
    assert leap_seconds_for(t, None)[0] == 18


def test_a_rinex_header_without_leap_seconds(tmp_path) -> None:
    text = (SHIPPED_NAV_DIR / "brdc0010.22n").read_text().splitlines()
    (tmp_path / "n.22n").write_text("\n".join(line for line in text if "LEAP SECONDS" not in line) + "\n")
    assert rinex_leap_seconds(tmp_path / "n.22n") is None
