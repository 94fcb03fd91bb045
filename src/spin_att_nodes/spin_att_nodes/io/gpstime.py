"""GPS time <-> ROS time: the one conversion between the core's time scale and the ROS/bag boundary.

The core computes in GPS time (``t_gps_s``, ``t_gps_ns``: since 1980-01-06 00:00:00, no leap
seconds). ROS defines ``builtin_interfaces/Time`` and bag log times as time since the Unix epoch
(1970-01-01 00:00:00 UTC, POSIX time: leap seconds not counted), so every ``header.stamp`` and log
time written here is UTC on the Unix epoch:

    t_ros = t_gps + GPS_EPOCH_UNIX_S - (GPS - UTC)(t)

GPS - UTC is an integer number of leap seconds (18 s since 2017-01-01). It comes from the IERS
leap-second list shipped in ``data/time/leap-seconds.list`` (IERS Bulletin C, via the IANA tz
database; see ``data/time/README.md``), unless a RINEX navigation header's ``LEAP SECONDS``
says otherwise for the time in question (:func:`leap_seconds_for`).

An inserted leap second (UTC 23:59:60) has no POSIX time of its own: GPS instants inside it map
onto 23:59:59 a second time (the kernel's convention), and :func:`ros_to_gps_ns` takes the first
of the two. Outside that second the conversion is exact, in integer nanoseconds, both ways.

Explicit GPS fields (``eci_epoch_gps_s``, ``toe_s`` and the like) keep their GPS meaning.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from functools import lru_cache
from pathlib import Path

import numpy as np

NS_PER_S = 1_000_000_000
GPS_EPOCH_UNIX_S = 315_964_800
"""1980-01-06 00:00:00 UTC in POSIX seconds (GPS time zero; GPS - UTC was 0 then)."""
NTP_EPOCH_UNIX_S = -2_208_988_800
"""1900-01-01 00:00:00 in POSIX seconds (the time origin of leap-seconds.list)."""
TAI_MINUS_GPS_S = 19
"""TAI - GPS, s (constant by definition of GPS time)."""
LEAP_SECONDS_FILE = Path(__file__).resolve().parent.parent / "data" / "time" / "leap-seconds.list"

TIME_BASE_KEY = "spin_att.time_base"
"""Key, in a bag's metadata ``custom_data``, of the record saying which time scale its stamps use."""
ROS_TIME_BASE = "ros_utc_unix"
"""That record's ``stamps`` value for bags written here: header stamps and log times are ROS time."""


class LeapSecondError(ValueError):
    """A leap-second source disagrees with the table, or cannot be read."""


@dataclass(frozen=True)
class LeapSecondTable:
    """GPS - UTC steps: from POSIX second ``utc_unix_s[i]`` on, GPS - UTC = ``gps_minus_utc_s[i]``."""

    utc_unix_s: np.ndarray
    gps_minus_utc_s: np.ndarray
    expires_unix_s: int
    source: str

    @property
    def gps_start_ns(self) -> np.ndarray:
        """GPS time at which each step is in force, int ns (its leap second included)."""
        return (self.utc_unix_s - GPS_EPOCH_UNIX_S + self.gps_minus_utc_s - 1) * NS_PER_S


def parse_leap_seconds_list(text: str, source: str) -> LeapSecondTable:
    """Parse the IERS/NTP ``leap-seconds.list`` format (NTP seconds, TAI - UTC; ``#@`` expiry).

    Raises:
        LeapSecondError: no leap-second lines.
    """
    steps: list[tuple[int, int]] = []
    expires = 0
    for line in text.splitlines():
        if line.startswith("#@"):
            expires = int(line[2:].split()[0]) + NTP_EPOCH_UNIX_S
        elif line.strip() and not line.startswith("#"):
            ntp_s, tai_minus_utc = line.split()[:2]
            gps_minus_utc = int(tai_minus_utc) - TAI_MINUS_GPS_S
            if gps_minus_utc >= 0:  # the steps before the GPS epoch do not matter for GPS time
                steps.append((int(ntp_s) + NTP_EPOCH_UNIX_S, gps_minus_utc))
    if not steps:
        raise LeapSecondError(f"{source}: no leap-second lines")
    table = np.array(steps, dtype=np.int64)
    return LeapSecondTable(table[:, 0], table[:, 1], expires, source)


@lru_cache(maxsize=1)
def leap_second_table() -> LeapSecondTable:
    """The shipped table (``data/time/leap-seconds.list``); its source names the file's expiry date."""
    table = parse_leap_seconds_list(LEAP_SECONDS_FILE.read_text(), str(LEAP_SECONDS_FILE))
    expires = datetime.fromtimestamp(table.expires_unix_s, tz=UTC).date()
    return replace(table, source=f"IERS leap-seconds.list (expires {expires.isoformat()})")


@lru_cache(maxsize=1)
def _steps() -> tuple[list[int], list[int], list[int]]:
    """The shipped table as plain ints for :func:`bisect_right` (every message stamp passes here:
    no array per call): GPS start ns, POSIX start ns and GPS - UTC s of each step."""
    table = leap_second_table()
    return ([int(t) for t in table.gps_start_ns], [int(t) * NS_PER_S for t in table.utc_unix_s],
            [int(s) for s in table.gps_minus_utc_s])


def gps_minus_utc_s(t_gps_ns: int) -> int:
    """GPS - UTC in seconds at GPS time ``t_gps_ns`` (0 before the first leap second, 1981-07-01)."""
    gps_start_ns, _, leaps = _steps()
    i = bisect_right(gps_start_ns, int(t_gps_ns)) - 1
    return leaps[i] if i >= 0 else 0


def gps_to_ros_ns(t_gps_ns: int) -> int:
    """GPS time (int ns since 1980-01-06) -> ROS time (int ns since 1970-01-01 UTC, POSIX)."""
    t = int(t_gps_ns)
    return t + (GPS_EPOCH_UNIX_S - gps_minus_utc_s(t)) * NS_PER_S


def ros_to_gps_ns(t_ros_ns: int) -> int:
    """ROS time (int ns since 1970-01-01 UTC, POSIX) -> GPS time (int ns since 1980-01-06)."""
    t = int(t_ros_ns)
    _, utc_start_ns, leaps = _steps()
    i = bisect_right(utc_start_ns, t) - 1
    leap = leaps[i] if i >= 0 else 0
    return t - (GPS_EPOCH_UNIX_S - leap) * NS_PER_S


def utc_datetime(t_ros_ns: int) -> datetime:
    """ROS time as an aware UTC datetime (microseconds)."""
    sec, nsec = divmod(int(t_ros_ns), NS_PER_S)
    return datetime.fromtimestamp(sec, tz=UTC).replace(microsecond=nsec // 1000)


def utc_to_gps_ns(utc: datetime) -> int:
    """A UTC datetime (naive = UTC) -> GPS time, int ns."""
    utc = utc.replace(tzinfo=UTC) if utc.tzinfo is None else utc.astimezone(UTC)
    delta = utc - datetime(1970, 1, 1, tzinfo=UTC)
    t_ros = (delta.days * 86400 + delta.seconds) * NS_PER_S + delta.microseconds * 1000
    return ros_to_gps_ns(t_ros)


def leap_seconds_for(t_gps_ns: int, rinex_leap_s: int | None, rinex_source: str = "RINEX header") -> tuple[int, str]:
    """GPS - UTC at ``t_gps_ns`` and where it came from: the RINEX header's LEAP SECONDS when given, else the table.

    The stamps are converted with the table (:func:`gps_to_ros_ns`), so a RINEX value that
    disagrees with it is refused rather than silently giving two time scales in one bag.

    Raises:
        LeapSecondError: ``rinex_leap_s`` differs from the table at ``t_gps_ns``.
    """
    table_s = gps_minus_utc_s(t_gps_ns)
    if rinex_leap_s is None:
        return table_s, leap_second_table().source
    if int(rinex_leap_s) != table_s:
        raise LeapSecondError(
            f"{rinex_source}: LEAP SECONDS {rinex_leap_s} disagrees with the leap-second table "
            f"({table_s} s at {utc_datetime(gps_to_ros_ns(t_gps_ns)):%Y-%m-%d}; {LEAP_SECONDS_FILE})"
        )
    return int(rinex_leap_s), f"{rinex_source} LEAP SECONDS (agrees with the IERS table)"
