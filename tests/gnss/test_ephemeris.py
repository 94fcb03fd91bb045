"""RINEX nav reading, record selection and the IS-GPS-200 broadcast orbit, against RTKLIB and IGS SP3."""
from __future__ import annotations

import csv
import dataclasses
import logging
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from spin_att_nodes.constants import C_M_S, OMEGA_EARTH_RAD_S, SECONDS_PER_WEEK
from spin_att_nodes.gnss.ephemeris import (
    SHIPPED_NAV_DIR,
    EphemerisError,
    EphemerisSet,
    light_time_solution,
    read_rinex_nav,
    satellite_state,
)
from spin_att_nodes.gnss.frames import geodetic_to_ecef

DATA = Path(__file__).resolve().parents[1] / "data" / "ephemeris"
NAV_2010 = SHIPPED_NAV_DIR / "brdc1820.10n"
NAV_2022 = SHIPPED_NAV_DIR / "brdc0010.22n"


def _gps_s(iso: str) -> float:
    return (datetime.fromisoformat(iso) - datetime(1980, 1, 6)).total_seconds()


@pytest.fixture(scope="module")
def sets() -> dict[str, EphemerisSet]:
    return {p.name: EphemerisSet(read_rinex_nav(p)) for p in (NAV_2010, NAV_2022)}


@pytest.mark.parametrize("nav", ["brdc1820.10n", "brdc0010.22n"])
def test_positions_velocities_clocks_match_rtklib(sets: dict[str, EphemerisSet], nav: str) -> None:
    """RTKLIB satpos(EPHOPT_BRDC): ECEF at the given time, no Sagnac, clock incl. relativity, no TGD.

    RTKLIB's velocity is a 1 ms forward difference (error ~ a dt / 2 = 3e-4 m/s), hence 2e-3 m/s.
    """
    eph_set = sets[nav]
    checked = 0
    with open(DATA / f"ref_satpos_rtklib_{nav}.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            t = _gps_s(row["epoch_gpst"])
            eph = eph_set.select(int(row["prn"]), t)
            if row["svh"] != "0" or (nav == "brdc1820.10n" and row["prn"] == "1"):
                assert eph is None, row  # unhealthy all day, or the bogus PRN 1 record RTKLIB picked
                continue
            assert eph is not None, row
            pos, vel, clk, drift = satellite_state(eph, t)
            ref_pos = [float(row[k]) for k in ("x_m", "y_m", "z_m")]
            ref_vel = [float(row[k]) for k in ("vx_mps", "vy_mps", "vz_mps")]
            assert np.linalg.norm(pos[0] - ref_pos) < 0.01, row
            assert np.linalg.norm(vel[0] - ref_vel) < 2e-3, row
            assert abs(clk[0] + eph.tgd_s - float(row["clk_bias_s"])) < 1e-12, row
            assert abs(drift[0] - float(row["clk_drift"])) < 1e-14, row
            checked += 1
    assert checked >= 58 if nav == "brdc0010.22n" else checked >= 120


def _sp3(path: Path) -> list[tuple[float, int, np.ndarray]]:
    rows, t = [], None
    for line in path.read_text().splitlines():
        if line.startswith("*  "):
            y, mo, d, h, mi = map(int, line[3:].split()[:5])
            t = (datetime(y, mo, d, h, mi) - datetime(1980, 1, 6)).total_seconds()
        elif line.startswith("PG") and t is not None:
            x, y_, z, clk_us = map(float, line[4:60].split())
            if clk_us < 999999.0:  # 999999.999999 = no clock, satellite excluded
                rows.append((t, int(line[2:4]), np.array([x, y_, z]) * 1e3))
    return rows


def test_broadcast_orbit_vs_igs_sp3(sets: dict[str, EphemerisSet]) -> None:
    """Broadcast vs IGS final orbit for every 15-min SP3 epoch of 2010-07-01.

    Tolerance: 3-D max 8 m, median 2.5 m. The SP3 is the satellite centre of mass (IGS05), the
    broadcast orbit the antenna phase centre (offsets up to ~2.6 m for Block IIA, not applied),
    and the broadcast orbit itself has a URA of about 2 m; a wrong orbit algorithm is off by km.
    """
    eph_set = sets["brdc1820.10n"]
    errs = []
    for t, prn, ref in _sp3(DATA / "igs15904.sp3"):
        eph = eph_set.select(prn, t)
        if eph is not None:
            errs.append(np.linalg.norm(satellite_state(eph, t)[0][0] - ref))
    errs_a = np.array(errs)
    assert errs_a.size > 2500
    assert np.median(errs_a) < 2.5
    assert errs_a.max() < 8.0


def test_unhealthy_and_bogus_records_rejected(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        ephs = read_rinex_nav(NAV_2010)
    prns = {e.prn for e in ephs}
    assert 1 not in prns and 25 not in prns
    assert all(e.health == 0 for e in ephs)
    assert "rejected bogus ephemeris PRN 1 toe week 1590 sow 367200 (IODE 90" in caplog.text
    assert "unhealthy ephemeris record(s) of PRN 25" in caplog.text
    # every other record is kept once (421 records in the file, duplicates removed)
    assert len({(e.prn, e.toe_gps_s, e.iode) for e in ephs}) == len(ephs) > 350


def _to_rinex3(rinex2: str, with_glonass: bool) -> str:
    """Rewrite a RINEX 2 GPS nav file as RINEX 3.04 (4-digit years, 'Gnn', 4X continuation)."""
    lines = rinex2.splitlines()
    end = next(i for i, line in enumerate(lines) if "END OF HEADER" in line)
    out = [f"{'3.04':>9}{'':11}{'N: GNSS NAV DATA':20}{'M: MIXED' if with_glonass else 'G: GPS':20}RINEX VERSION / TYPE",
           f"{'':60}END OF HEADER"]
    for line in lines[end + 1:]:
        if line[:2].strip():
            prn, yy, mo, d, h, mi, sec = int(line[0:2]), *(int(line[p:p + 3]) for p in (2, 5, 8, 11, 14)), float(line[17:22])
            if with_glonass and prn == 6:  # a 4-line GLONASS record between GPS records
                out.append("R01 2010 07 01 00 15 00-0.123456789012D-04 0.000000000000D+00 0.000000000000D+00")
                out.extend("    " + " 0.000000000000D+00" * 4 for _ in range(3))
            out.append(f"G{prn:02d} {2000 + yy:04d} {mo:02d} {d:02d} {h:02d} {mi:02d} {int(sec):02d}" + line[22:79])
        else:
            out.append(" " + line)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("with_glonass", [False, True])
def test_rinex3_gives_the_same_records(tmp_path: Path, with_glonass: bool) -> None:
    path = tmp_path / "brdc1820.10p"
    path.write_text(_to_rinex3(NAV_2010.read_text(), with_glonass))
    assert read_rinex_nav(path) == read_rinex_nav(NAV_2010)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(EphemerisError, match=r"missing\.n: cannot read"):
        read_rinex_nav(tmp_path / "missing.n")
    bad = tmp_path / "bad.n"
    lines = NAV_2010.read_text().splitlines()
    lines[12] = lines[12][:22] + "0.4XXX0000000D+05" + lines[12][39:]
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(EphemerisError, match=r"bad\.n:13: cannot parse number"):
        read_rinex_nav(bad)
    short = tmp_path / "short.n"
    short.write_text("\n".join(NAV_2010.read_text().splitlines()[:13]) + "\n")
    with pytest.raises(EphemerisError, match=r"short\.n:9: navigation record has 5 lines"):
        read_rinex_nav(short)
    nohdr = tmp_path / "nohdr.n"
    nohdr.write_text("garbage\n")
    with pytest.raises(EphemerisError, match=r"nohdr\.n:1: no END OF HEADER"):
        read_rinex_nav(nohdr)
    obs = tmp_path / "obs.o"
    obs.write_text(f"{'2.11':>9}{'':11}{'OBSERVATION DATA':20}{'G':20}RINEX VERSION / TYPE\n")
    with pytest.raises(EphemerisError, match=r"obs\.o:1: not a GPS navigation file"):
        read_rinex_nav(obs)


def test_week_taken_from_toc_when_the_file_gives_the_transmission_week(tmp_path: Path) -> None:
    lines = NAV_2022.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if "END OF HEADER" in line) + 1
    assert "0.219000000000D+04" in lines[first + 5]
    lines[first + 5] = lines[first + 5].replace("0.219000000000D+04", "0.218900000000D+04")
    path = tmp_path / "week.22n"
    path.write_text("\n".join(lines) + "\n")
    assert read_rinex_nav(path)[0].week == read_rinex_nav(NAV_2022)[0].week == 2190


def test_field_validation() -> None:
    eph = read_rinex_nav(NAV_2022)[0]
    with pytest.raises(EphemerisError, match="prn"):
        dataclasses.replace(eph, prn=0)
    with pytest.raises(EphemerisError, match="eccentricity"):
        dataclasses.replace(eph, eccentricity=1.2)
    with pytest.raises(EphemerisError, match="af0_s"):
        dataclasses.replace(eph, af0_s=float("nan"))


def test_selection_nearest_toe_inside_fit(sets: dict[str, EphemerisSet]) -> None:
    eph_set = sets["brdc0010.22n"]
    t0 = 2190 * SECONDS_PER_WEEK + 518400.0  # 2022-01-01 00:00 GPST
    a = eph_set.select(2, t0 + 3000.0)
    b = eph_set.select(2, t0 + 4000.0)
    assert a is not None and b is not None
    assert a.toe_gps_s == t0 and b.toe_gps_s == t0 + 7200.0
    assert eph_set.select(2, t0 - 7300.0) is None  # before the first record's fit interval
    assert eph_set.select(11, t0) is None  # unhealthy all day
    lo, hi = eph_set.span_gps_s()
    assert lo == t0 - 7200.0 and hi >= 2191 * SECONDS_PER_WEEK  # the file runs past the week rollover
    assert 11 not in eph_set.prns() and len(eph_set.prns()) == 29
    # a tie goes to the later toe; a repeated (PRN, toe, IODE) replaces the old record
    tie = EphemerisSet([a, b]).select(2, t0 + 3600.0)
    assert tie is b
    newer = dataclasses.replace(a, af0_s=a.af0_s + 1e-9)
    s2 = EphemerisSet([a])
    s2.add(newer)
    assert len(s2) == 1 and s2.select(2, t0) == newer
    with pytest.raises(EphemerisError, match="no healthy record"):
        EphemerisSet().span_gps_s()


def test_clock_week_crossover_and_tgd() -> None:
    """toc in the previous week (toe at sow 0): dt = t - toc must be +16 s, not -604784 s."""
    base = read_rinex_nav(NAV_2022)[0]
    eph = dataclasses.replace(base, week=2191, toe_s=0.0, toc_s=604784.0)
    t = 2191 * SECONDS_PER_WEEK
    assert eph.toc_gps_s == t - 16.0
    circular = dataclasses.replace(eph, eccentricity=0.0)  # no relativistic term: the polynomial alone
    _, _, clk, drift = satellite_state(circular, [t])
    assert abs(clk[0] - (base.af0_s + base.af1_s_s * 16.0 + base.af2_s_s2 * 256.0 - base.tgd_s)) < 1e-18
    assert abs(drift[0] - (base.af1_s_s + 2 * base.af2_s_s2 * 16.0)) < 1e-20


def test_velocity_is_derivative_of_position(sets: dict[str, EphemerisSet]) -> None:
    eph = sets["brdc1820.10n"].select(8, _gps_s("2010-07-01T12:00:00"))
    assert eph is not None
    t = eph.toe_gps_s + np.array([-5000.0, 0.0, 3000.0])
    h = 0.5  # exact in float at 1e9 s; the truncation error ~ jerk h^2 / 6 is < 1e-5 m/s
    _, vel, _, drift = satellite_state(eph, t)
    p_plus, _, c_plus, _ = satellite_state(eph, t + h)
    p_minus, _, c_minus, _ = satellite_state(eph, t - h)
    np.testing.assert_allclose(vel, (p_plus - p_minus) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(drift, (c_plus - c_minus) / (2 * h), atol=1e-16)


def test_light_time_and_sagnac(sets: dict[str, EphemerisSet]) -> None:
    eph = sets["brdc1820.10n"].select(8, _gps_s("2010-07-01T12:00:00"))
    assert eph is not None
    rx = geodetic_to_ecef(np.radians([65.12, 65.12]), np.radians([-147.48, -147.48]), [0.0, 3.25e5])
    t_rx = np.array([eph.toe_gps_s, eph.toe_gps_s + 1.0])
    lt = light_time_solution(eph, rx, t_rx)
    np.testing.assert_allclose(lt.range_m, np.linalg.norm(lt.sat_ecef_m - rx, axis=1), rtol=0, atol=1e-6)
    # t_tx is an absolute float: resolution 2^-23 s ~ 1.2e-7 s at 1e9 s (that is why range_m is returned)
    np.testing.assert_allclose(t_rx - lt.t_tx_gps_s, lt.range_m / C_M_S, rtol=0, atol=1.2e-7)
    pos_tx, vel_tx, clk, _ = satellite_state(eph, lt.t_tx_gps_s)
    tau = t_rx - lt.t_tx_gps_s
    for k in range(2):
        a = -OMEGA_EARTH_RAD_S * tau[k]
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        np.testing.assert_allclose(lt.sat_ecef_m[k], rot @ pos_tx[k], atol=1e-6)
        np.testing.assert_allclose(lt.sat_vel_ecef_m_s[k], rot @ vel_tx[k], atol=1e-9)
        # first-order Sagnac correction: omega (x_s y_r - y_s x_r) / c
        sagnac = OMEGA_EARTH_RAD_S * (pos_tx[k, 0] * rx[k, 1] - pos_tx[k, 1] * rx[k, 0]) / C_M_S
        assert abs(lt.range_m[k] - np.linalg.norm(pos_tx[k] - rx[k]) - sagnac) < 0.01
    np.testing.assert_array_equal(lt.sat_clock_s, clk)


def test_stacked_records_equal_one_record_at_a_time(sets: dict[str, EphemerisSet]) -> None:
    """One call for S satellites (issue 14) gives each record's own single-record result.

    To 1e-13 relative (a few ulp: 3 um at the orbit's 2.6e7 m): the stacked Kepler iteration
    runs until the slowest record converges, a pass more for some.

    Shared times (N,), one time row per record (S, N), and the light-time solution with one
    receiver position per record (S, N, 3), as the tracker and diff_phase call them.
    """
    t0 = _gps_s("2010-07-01T12:00:00")
    ephs = [e for e in (sets["brdc1820.10n"].select(p, t0) for p in range(1, 33)) if e is not None]
    assert len(ephs) > 20
    t = t0 + np.array([0.0, 0.0228, 300.0])
    rows = t[None] + 1e-3 * np.arange(len(ephs))[:, None]
    for times, stacked in ((t, satellite_state(ephs, t)), (rows, satellite_state(ephs, rows))):
        for i, eph in enumerate(ephs):
            one = satellite_state(eph, times if times.ndim == 1 else times[i])
            for a, b in zip(stacked, one, strict=True):
                np.testing.assert_allclose(a[i], b, rtol=1e-13, atol=1e-12)
    rx = geodetic_to_ecef(np.radians([65.12, 65.2, 65.3]), np.radians([-147.48, -147.4, -147.3]), [0.0, 1e5, 3.25e5])
    lt_shared = light_time_solution(ephs, rx, t)
    lt_rows = light_time_solution(ephs, np.broadcast_to(rx, (len(ephs), 3, 3)), rows)
    for i, eph in enumerate(ephs):
        for stacked, times in ((lt_shared, t), (lt_rows, rows[i])):
            for a, b in zip(stacked, light_time_solution(eph, rx, times), strict=True):
                np.testing.assert_allclose(a[i], b, rtol=1e-13, atol=1e-12)
