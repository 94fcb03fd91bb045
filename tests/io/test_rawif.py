"""Raw IF files: encodings, size checks, export-if / import-if round trip and the real captures."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spin_att_nodes.cli import main
from spin_att_nodes.cli.import_if import periodic_bursts, utc_to_gps_ns
from spin_att_nodes.constants import SECONDS_PER_WEEK
from spin_att_nodes.gnss.ephemeris import SHIPPED_NAV_DIR
from spin_att_nodes.io.bag import BagReader, BagWriter, read_custom_data
from spin_att_nodes.io.convert import (
    RF_BURST,
    ephemeris_from_msg,
    gps_s_to_ns,
    receiver_state_from_msg,
    rf_burst_samples,
    rf_burst_to_msg,
)
from spin_att_nodes.io.gpstime import TIME_BASE_KEY, gps_to_ros_ns
from spin_att_nodes.io.rawif import (
    ENCODINGS,
    RawIfError,
    infer_bits_per_sample,
    read_raw,
    samples_in_file,
    write_raw,
)
from spin_att_nodes.io.typestore import stamp_ns

IF_DATA = Path(__file__).resolve().parents[1] / "data" / "if"
PEREGRINE = IF_DATA / "peregrine" / "test_samples.dat"
POCKET_12 = IF_DATA / "pocketsdr" / "L1_20211125_004000_12MHz_I.bin"
POCKET_24 = IF_DATA / "pocketsdr" / "L1_20211201_054600_24MHz_I.bin"
POCKET_IQ = IF_DATA / "pocketsdr" / "L1_20211202_084700_4MHz_IQ.bin"
GNSS_SDR_SYNTH = IF_DATA / "gnss-sdr" / "GPS_L1_CA_ID_1_Fs_4Msps_2ms.dat"
T0_NS = 1_325_030_400_000_000_000  # 2022-01-01 00:00:00 GPST


@pytest.fixture(autouse=True)
def _plain_progress(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CI", "true")


def _bursts(path: Path) -> list[tuple[int, bytes]]:
    with BagReader(path) as reader:
        return [(t, data) for _, _, t, data in reader.raw_messages(["/rf/bursts"])]


def _messages(path: Path, topic: str) -> list:
    with BagReader(path) as reader:
        return [m for _, _, _, m in reader.messages([topic])]


# ------------------------------------------------------------------ encodings


@pytest.mark.parametrize("name, shape", [("real-int8", (50,)), ("complex-int8", (50, 2))])
def test_write_read_round_trip(tmp_path: Path, name: str, shape: tuple[int, ...]) -> None:
    data = np.random.default_rng(3).integers(-128, 128, size=shape).astype(np.int8)
    path = tmp_path / "x.bin"
    write_raw(path, data[:20], name)
    write_raw(path, data[20:], name, append=True)
    assert path.stat().st_size == data.size
    assert samples_in_file(path, name) == 50
    np.testing.assert_array_equal(read_raw(path, name), data)
    np.testing.assert_array_equal(read_raw(path, name, 10, 7), data[10:17])


def test_iq_conjugate_reading(tmp_path: Path) -> None:
    raw = np.array([[1, 3], [-3, -1], [5, -128]], dtype=np.int8)
    path = tmp_path / "iq.bin"
    path.write_bytes(raw.tobytes())
    got = read_raw(path, "complex-int8-iq-conj")
    np.testing.assert_array_equal(got[:, 0], raw[:, 0])
    np.testing.assert_array_equal(got[:, 1], [-3, 1, 127])  # -(-128) saturates


def test_float_input_is_quantised() -> None:
    ref = np.fromfile(GNSS_SDR_SYNTH, dtype=np.complex64)
    got = read_raw(GNSS_SDR_SYNTH, "complex-float32")
    assert got.shape == (8000, 2) and got.dtype == np.int8
    z = got[:, 0] + 1j * got[:, 1].astype(float)
    corr = abs(np.vdot(ref, z)) / (np.linalg.norm(ref) * np.linalg.norm(z))
    assert corr > 0.999
    assert abs(np.sqrt(np.mean(got.astype(float) ** 2)) - 30.0) < 1.0


def test_size_mismatch_and_bad_requests(tmp_path: Path) -> None:
    odd = tmp_path / "odd.bin"
    odd.write_bytes(b"\x01\x02\x03")
    with pytest.raises(RawIfError, match=r"odd.bin: 3 bytes is not a whole number of complex-int8 samples \(2 bytes"):
        samples_in_file(odd, "complex-int8")
    with pytest.raises(RawIfError, match="complex-float32 samples"):
        read_raw(odd, "complex-float32")
    with pytest.raises(RawIfError, match="unknown raw IF encoding 'int4'"):
        read_raw(odd, "int4")
    with pytest.raises(RawIfError, match="beyond the 3"):
        read_raw(odd, "real-int8", 2, 2)
    with pytest.raises(RawIfError, match="read but not written"):
        write_raw(odd, np.zeros((2, 2), np.int8), "complex-int8-iq-conj")
    with pytest.raises(RawIfError, match=r"needs int8 of shape \(n, 2\)"):
        write_raw(odd, np.zeros(4, np.int8), "complex-int8")
    assert {e.item_type for e in ENCODINGS.values() if e.writable} == {"byte", "ibyte"}


def test_infer_bits() -> None:
    assert infer_bits_per_sample(read_raw(PEREGRINE, "real-int8")) == 3
    assert infer_bits_per_sample(read_raw(POCKET_12, "real-int8", 0, 10000)) == 2
    assert infer_bits_per_sample(np.array([0, 2, -4], np.int8)) == 8


# ------------------------------------------------------------------ burst planning and time


def test_periodic_bursts() -> None:
    plans = periodic_bursts(T0_NS, 4e6, 2_000_000, 0.0228, 0.1)
    assert [p.sample_offset for p in plans] == [0, 400_000, 800_000, 1_200_000, 1_600_000]
    assert {p.samples for p in plans} == {91_200}
    assert [p.start_ns - T0_NS for p in plans] == [0, 100_000_000, 200_000_000, 300_000_000, 400_000_000]
    one = periodic_bursts(T0_NS, 4e6, 50_000, 0.0228, 0.5)
    assert [(p.sample_offset, p.samples) for p in one] == [(0, 50_000)]
    with pytest.raises(ValueError, match="--burst-period-s: must be >= the burst length"):
        periodic_bursts(T0_NS, 4e6, 2_000_000, 0.2, 0.1)


def test_utc_to_gps() -> None:
    # GPS week 2185 began Sunday 2021-11-21; Thursday 00:40:00 UTC + 18 leap seconds
    assert utc_to_gps_ns("2021-11-25T00:40:00") == int((2185 * SECONDS_PER_WEEK + 4 * 86400 + 2400 + 18) * 1e9)
    assert utc_to_gps_ns("1980-01-06T00:00:00Z") == 0
    assert utc_to_gps_ns("2010-07-01T00:00:00") == gps_s_to_ns(1590 * SECONDS_PER_WEEK + 4 * 86400 + 15)


# ------------------------------------------------------------------ export / import round trip


def _write_burst_bag(path: Path, complex_: bool) -> None:
    rng = np.random.default_rng(11)
    shape = (2, 1000, 2) if complex_ else (2, 1000)
    with BagWriter(path) as writer:
        for k in range(4):
            t_ns = T0_NS + k * 500_000_000 + 123  # odd nanoseconds survive the round trip
            samples = rng.choice(np.array([-3, -1, 1, 3], np.int8), size=shape)
            msg = rf_burst_to_msg(t_ns, k, 1.325e9, 5.714e6, 1575.42e6, 1.405e6, 2, ["A", "B"],
                                  [[0.15, 0, 0.5], [-0.15, 0, 0.5]], samples)
            writer.write("/rf/bursts", RF_BURST, msg, gps_to_ros_ns(t_ns))


@pytest.mark.parametrize("complex_", [False, True], ids=["real", "complex"])
def test_export_import_round_trip_is_byte_identical(tmp_path: Path, complex_: bool) -> None:
    bag = tmp_path / "in"
    _write_burst_bag(bag, complex_)
    out = tmp_path / "raw"
    assert main(["export-if", str(bag), "--out", str(out)]) == 0
    side = json.loads((out / "rawif.json").read_text())
    assert side["item_type"] == ("ibyte" if complex_ else "byte")
    assert [b["sample_offset"] for b in side["bursts"]] == [0, 1000, 2000, 3000]
    assert side["contiguous"] is False  # 1000 samples at 5.714 MHz every 0.5 s
    assert (out / "A.bin").stat().st_size == 4000 * (2 if complex_ else 1)
    back = tmp_path / "back"
    assert main(["import-if", str(out / "A.bin"), str(out / "B.bin"), "--sidecar", str(out / "rawif.json"),
                 "--out", str(back)]) == 0
    assert _bursts(back) == _bursts(bag)
    # the same with every setting spelled out and the sidecar only as the burst timing file
    back2 = tmp_path / "back2"
    args = ["import-if", str(out / "A.bin"), str(out / "B.bin"), "--antenna-ids", "A", "B",
            "--antenna-positions-body-m", "0.15", "0", "0.5", "-0.15", "0", "0.5",
            "--sample-rate-hz", "5.714e6", "--if-hz", "1.405e6", "--bits-per-sample", "2",
            "--encoding", side["encoding"], "--eci-epoch-gps-s", "1.325e9",
            "--burst-times", str(out / "rawif.json"), "--out", str(back2)]
    assert main(args) == 0
    assert [d for _, d in _bursts(back2)] == [d for _, d in _bursts(bag)]


def test_export_marks_back_to_back_bursts_contiguous(tmp_path: Path) -> None:
    bag = tmp_path / "cont"
    with BagWriter(bag) as writer:
        for k in range(3):  # 1000 samples at 4 kHz = 0.25 s; stamps 1 ns off still count as contiguous
            t_ns = T0_NS + k * 250_000_000 + (k == 2)
            msg = rf_burst_to_msg(t_ns, k, 0.0, 4000.0, 1575.42e6, 0.0, 8, ["A"], [[0, 0, 0]],
                                  np.full((1, 1000), k, np.int8))
            writer.write("/rf/bursts", RF_BURST, msg, gps_to_ros_ns(t_ns))
    assert main(["export-if", str(bag), "--out", str(tmp_path / "raw")]) == 0
    side = json.loads((tmp_path / "raw" / "rawif.json").read_text())
    assert side["contiguous"] is True
    np.testing.assert_array_equal(read_raw(tmp_path / "raw" / "A.bin", "real-int8"), np.repeat([0, 1, 2], 1000))
    assert main(["export-if", str(bag), "--out", str(tmp_path / "raw")]) == 2  # not empty


def test_burst_times_csv(tmp_path: Path) -> None:
    raw = tmp_path / "a.bin"
    write_raw(raw, np.arange(-100, 100, dtype=np.int8), "real-int8")
    times = tmp_path / "times.csv"
    times.write_text("start_gps_s,sample_offset,samples\n# comment\n1325030400.000000001,0,50\n1325030400.5,100,60\n")
    out = tmp_path / "bag"
    assert main(["import-if", str(raw), "--sample-rate-hz", "1000", "--if-hz", "0", "--encoding", "real-int8",
                 "--burst-times", str(times), "--out", str(out)]) == 0
    msgs = _messages(out, "/rf/bursts")
    assert [m.header.stamp.nanosec for m in msgs] == [1, 500_000_000]
    np.testing.assert_array_equal(rf_burst_samples(msgs[1])[0], np.arange(0, 60, dtype=np.int8))
    assert msgs[0].bits_per_sample == 8


def test_import_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    odd = tmp_path / "odd.bin"
    odd.write_bytes(b"\x00" * 7)
    assert main(["import-if", str(odd), "--sample-rate-hz", "4e6", "--if-hz", "0", "--encoding", "complex-int8",
                 "--start-gps-s", "1e9", "--out", str(tmp_path / "o1")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "spin-att: error:" in err[0] and "7 bytes is not a whole number" in err[0]
    even = tmp_path / "even.bin"
    even.write_bytes(b"\x01" * 8)
    assert main(["import-if", str(odd), str(even), "--sample-rate-hz", "4e6", "--if-hz", "0",
                 "--encoding", "real-int8", "--start-gps-s", "1e9", "--out", str(tmp_path / "o2")]) == 2
    assert "different sample counts" in capsys.readouterr().err
    assert main(["import-if", str(even), "--sample-rate-hz", "4e6", "--if-hz", "0", "--encoding", "real-int8",
                 "--start-gps-s", "1e9", "--nav", str(SHIPPED_NAV_DIR / "brdc0010.22n"),
                 "--out", str(tmp_path / "o3")]) == 2
    assert "no healthy record covers the capture" in capsys.readouterr().err


# ------------------------------------------------------------------ the real captures


def test_import_peregrine(tmp_path: Path) -> None:
    out = tmp_path / "per"
    assert main(["import-if", str(PEREGRINE), "--sample-rate-hz", "16.368e6", "--if-hz", "4.092e6",
                 "--encoding", "real-int8", "--start-gps-s", "1000000000", "--burst-length-s", "0.0228",
                 "--burst-period-s", "0.5", "--out", str(out)]) == 0
    (msg,) = _messages(out, "/rf/bursts")  # 11 ms < one burst: one burst of all samples
    assert msg.samples_per_antenna == 180_048 and msg.encoding == 0 and msg.bits_per_sample == 3
    np.testing.assert_array_equal(rf_burst_samples(msg)[0], np.fromfile(PEREGRINE, dtype=np.int8))
    assert msg.if_frequency_hz == 4.092e6 and msg.sample_rate_hz == 16.368e6
    short = tmp_path / "per5"
    assert main(["import-if", str(PEREGRINE), "--sample-rate-hz", "16.368e6", "--if-hz", "4.092e6",
                 "--encoding", "real-int8", "--start-gps-s", "1000000000", "--burst-length-s", "0.005",
                 "--out", str(short)]) == 0
    assert [m.samples_per_antenna for m in _messages(short, "/rf/bursts")] == [81_840, 81_840]


@pytest.mark.parametrize(
    "path, fs, if_hz, enc, utc, bursts, per_burst",
    [
        (POCKET_12, 12e6, 3e6, "real-int8", "2021-11-25T00:40:00", 2, 273_600),
        (POCKET_24, 24e6, 6e6, "real-int8", "2021-12-01T05:46:00", 2, 547_200),
        (POCKET_IQ, 4e6, 0.0, "complex-int8-iq-conj", "2021-12-02T08:47:00", 10, 91_200),
    ],
    ids=["12MHz", "24MHz", "4MHz-IQ"],
)
def test_import_pocketsdr(tmp_path: Path, path: Path, fs: float, if_hz: float, enc: str, utc: str,
                          bursts: int, per_burst: int) -> None:
    out = tmp_path / "pk"
    assert main(["import-if", str(path), "--sample-rate-hz", str(fs), "--if-hz", str(if_hz), "--encoding", enc,
                 "--start-utc", utc, "--burst-length-s", "0.0228", "--burst-period-s", "0.05",
                 "--out", str(out)]) == 0
    msgs = _messages(out, "/rf/bursts")
    assert len(msgs) == bursts and {m.samples_per_antenna for m in msgs} == {per_burst}
    assert {m.bits_per_sample for m in msgs} == {2}
    start = utc_to_gps_ns(utc)
    assert [stamp_ns(m) - start for m in msgs] == \
        [k * 50_000_000 for k in range(bursts)]
    assert msgs[0].eci_epoch_gps_s == start / 1e9
    raw = np.fromfile(path, dtype=np.int8)
    second = rf_burst_samples(msgs[1])[0]
    offset = round(0.05 * fs)
    if enc.startswith("complex"):
        assert msgs[1].encoding == 1
        np.testing.assert_array_equal(second[:, 0], raw[2 * offset:2 * (offset + per_burst):2])
        np.testing.assert_array_equal(second[:, 1], -raw[2 * offset + 1:2 * (offset + per_burst):2])
    else:
        np.testing.assert_array_equal(second, raw[offset:offset + per_burst])


def test_import_with_nav_and_receiver_state(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = tmp_path / "a.bin"
    write_raw(raw, np.ones(4000, np.int8), "real-int8")
    csv_path = tmp_path / "rx.csv"
    csv_path.write_text("t_gps_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,sigma_pos_m\n"
                        "1325030400.0,-2384210.0,-1520079.0,6058188.0,1.0,2.0,3.0,4.0\n"
                        "1325030401.0,-2384209.0,-1520077.0,6058191.0,1.0,2.0,3.0,\n")
    out = tmp_path / "bag"
    assert main(["import-if", str(raw), "--sample-rate-hz", "1000", "--if-hz", "0", "--encoding", "real-int8",
                 "--start-gps-s", "1325030400", "--nav", str(SHIPPED_NAV_DIR / "brdc0010.22n"),
                 "--receiver-state", str(csv_path), "--out", str(out)]) == 0
    ephs = [ephemeris_from_msg(m) for m in _messages(out, "/gps/ephemeris")]
    # records whose fit interval (toe +- 2 h) overlaps 00:00:00..00:00:04: toe 00:00 (and 23:59:44 uploads)
    assert ephs and all(abs(e.toe_gps_s - 1325030400.0) <= 7200.0 for e in ephs)
    assert {e.prn for e in ephs} >= {1, 2, 3} and 11 not in {e.prn for e in ephs}
    states = [receiver_state_from_msg(m) for m in _messages(out, "/nav/receiver_state")]
    assert [s.t_gps_s for s in states] == [1325030400.0, 1325030401.0]
    np.testing.assert_array_equal(states[1].velocity_ecef_m_s, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(np.diag(states[0].position_covariance_m2), [16.0] * 3)
    np.testing.assert_array_equal(np.diag(states[1].position_covariance_m2), [100.0] * 3)  # default sigma 10 m
    bad = tmp_path / "bad.csv"
    bad.write_text("t_gps_s,x_m,y_m\n1,2,3\n")
    assert main(["import-if", str(raw), "--sample-rate-hz", "1000", "--if-hz", "0", "--encoding", "real-int8",
                 "--start-gps-s", "1325030400", "--receiver-state", str(bad), "--out", str(tmp_path / "b2")]) == 2
    assert "bad.csv: receiver-state CSV lacks column(s) z_m, vx_m_s" in capsys.readouterr().err
    # the RINEX header's LEAP SECONDS is the source recorded in the bag's time base ...
    assert "brdc0010.22n LEAP SECONDS (agrees with the IERS table)" in read_custom_data(out)[TIME_BASE_KEY]
    # ... and one that disagrees with the table is a one-line error, no bag written
    wrong = tmp_path / "wrong.22n"
    wrong.write_text((SHIPPED_NAV_DIR / "brdc0010.22n").read_text().replace(
        "    18                                                      LEAP SECONDS",
        "    19                                                      LEAP SECONDS"))
    assert main(["import-if", str(raw), "--sample-rate-hz", "1000", "--if-hz", "0", "--encoding", "real-int8",
                 "--start-gps-s", "1325030400", "--nav", str(wrong), "--out", str(tmp_path / "b3")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"spin-att: error: {wrong}: LEAP SECONDS 19 disagrees with the leap-second table (18 s at")
    assert err.count("\n") == 1 and not (tmp_path / "b3").exists()
