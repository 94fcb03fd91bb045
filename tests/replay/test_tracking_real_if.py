"""Real captures (tests/data/if, see its README): acquisition on peregrine, tracking on PocketSDR."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from spin_att_nodes.cli import main
from spin_att_nodes.gnss.acquisition import acquire, detection_threshold
from spin_att_nodes.gnss.correlators import baseband
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.io.convert import rf_burst_samples
from spin_att_nodes.pipeline.tracker import STATUS_TRACKED, TrackerConfig, TrackerStage

DATA = Path(__file__).resolve().parent.parent / "data" / "if"
PEREGRINE = DATA / "peregrine" / "test_samples.dat"
POCKET_IQ = DATA / "pocketsdr" / "L1_20211202_084700_4MHz_IQ.bin"
# PocketSDR README table for the 4 MHz IQ capture (first 10 ms, I - jQ): PRN -> (COFF ms, Doppler Hz, C/N0)
POCKET_STRONG = {26: (0.89975, 609.0, 47.4), 31: (0.28975, -227.0, 46.8), 29: (0.41325, -2208.0, 44.1),
                 16: (0.98950, 2566.0, 44.0), 32: (0.69150, -3210.0, 40.8)}


def _bursts(bag: Path) -> list:
    with BagReader(bag) as reader:
        return [m for _, _, _, m in reader.messages(["/rf/bursts"])]


def _published_peregrine() -> dict[int, tuple[float, float]]:
    with open(DATA / "peregrine" / "test_acq_results.csv") as fh:
        return {int(r["prn"]): (float(r["doppler_hz"]), float(r["code_phase_chips"]))
                for r in csv.DictReader(fh) if r["status"] == "A"}


def test_acquisition_finds_peregrine_published_satellites(tmp_path: Path) -> None:
    bag = tmp_path / "per"
    assert main(["import-if", str(PEREGRINE), "--sample-rate-hz", "16.368e6", "--if-hz", "4.092e6",
                 "--encoding", "real-int8", "--start-gps-s", "1000000000", "--out", str(bag)]) == 0
    (msg,) = _bursts(bag)
    z = baseband(rf_burst_samples(msg)[0].astype(np.float32), msg.sample_rate_hz, msg.if_frequency_hz)
    prns = list(range(1, 33))
    results = {r.prn: r for r in acquire(z, msg.sample_rate_hz, prns, np.zeros(32), np.full(32, 6000.0), 10)}
    published = _published_peregrine()
    assert sorted(published) == [2, 9, 15, 24]
    threshold = detection_threshold(TrackerConfig().acquisition_false_alarm_probability, 10, results[2].n_cells)
    for prn, (doppler_hz, epoch_chips) in published.items():
        r = results[prn]
        assert r.metric > threshold, prn
        assert abs(r.doppler_hz - doppler_hz) < 100.0, (prn, r.doppler_hz, doppler_hz)
        # peregrine gives where a code epoch starts (chips after the first sample); ours is the
        # code phase received at the first sample: the two add up to 1023 (mod 1023)
        err = (r.code_phase_chips + epoch_chips) % 1023.0
        assert min(err, 1023.0 - err) < 0.5, (prn, r.code_phase_chips, epoch_chips)
    # the four published satellites are the four strongest
    ranked = sorted(results.values(), key=lambda r: -r.metric)
    assert {r.prn for r in ranked[:4]} == set(published)


@pytest.fixture(scope="module")
def pocket_tracks(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[int, int], object]:
    bag = tmp_path_factory.mktemp("pocket") / "iq"
    assert main(["import-if", str(POCKET_IQ), "--sample-rate-hz", "4e6", "--if-hz", "0",
                 "--encoding", "complex-int8-iq-conj", "--start-utc", "2021-12-02T08:47:00",
                 "--burst-length-s", "0.0228", "--burst-period-s", "0.1", "--out", str(bag)]) == 0
    stage = TrackerStage(TrackerConfig(unaided_doppler_halfwidth_hz=5000.0, acquisition_doppler_step_hz=500.0))
    out = []
    for msg in _bursts(bag):
        out += stage.on_message("/rf/bursts", msg, 0)
    out += stage.finish()
    return {(int(o.msg.burst_index), int(o.msg.prn)): o.msg for o in out}


def test_pocketsdr_strong_prns_tracked_with_smoothed_phase(pocket_tracks: dict) -> None:
    bursts = sorted({b for b, _ in pocket_tracks})
    assert len(bursts) == 5
    assert {p for _, p in pocket_tracks} == set(range(1, 33))  # unaided: every PRN is reported
    for prn, (coff_ms, doppler_hz, cn0_dbhz) in POCKET_STRONG.items():
        for b in bursts:
            m = pocket_tracks[(b, prn)]
            assert m.status == STATUS_TRACKED, (b, prn, m.status_reason)
            assert abs(m.cn0_dbhz - cn0_dbhz) < 5.0  # PocketSDR estimates C/N0 over 10 ms only, (b, prn, m.cn0_dbhz)
            assert abs(np.mean(m.doppler_hz) - doppler_hz) < 100.0, (b, prn, np.mean(m.doppler_hz))
            assert len(m.t_rel_s) >= 20 and np.all(np.diff(m.t_rel_s) > 0)
            assert np.all(np.asarray(m.carrier_phase_sigma_cycles) < 0.05)
            # the phase history is continuous (no half-cycle jumps): over the burst it advances
            # as the reported Doppler says, to a few Hz (the clock's white FM makes it wander)
            span = m.t_rel_s[-1] - m.t_rel_s[0]
            slope = (m.carrier_phase_cycles[-1] - m.carrier_phase_cycles[0]) / span
            assert abs(slope - np.mean(m.doppler_hz)) < 5.0, (b, prn, slope, np.mean(m.doppler_hz))
        # code phase at the first burst: COFF is where a code epoch starts (ms after the first sample)
        m0 = pocket_tracks[(bursts[0], prn)]
        epoch_chips = coff_ms * 1023.0
        err = (m0.code_phase_chips[0] - m0.t_rel_s[0] * 1.023e6 + epoch_chips) % 1023.0
        assert min(err, 1023.0 - err) < 0.5, (prn, m0.code_phase_chips[0])
    # the weak PRN 18 (37 dB-Hz in the README) is found as well
    assert sum(pocket_tracks[(b, 18)].status == STATUS_TRACKED for b in bursts) >= 4
