"""Missing topics: each ends in a complete output with a clear reason, never a silent empty run.

The input is 6.6 s of mica_small with its /truth/tracks as /gnss/tracks (tracks of the right
type, so diff_phase -> attitude and mag_hci run without the tracker's cost; the truth has no
noise, so the tracks are given a carrier-phase sigma of 0.02 cycles). With every topic
the run gives attitude batches (exit 0); without a topic a stage needs, it exits 3 ("no
attitude") and says why, or, for a stage that does not need it, runs as before.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from faultlib import SMALL_BAG, Faults

from spin_att_nodes.cli import main
from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.io.typestore import deserialize, serialize

SECONDS = 6.6
TRACK_SIGMA_CYCLES = 0.02
RENAMED = {"/truth/tracks": "/gnss/tracks"}
STAGES = "diff_phase,attitude"
# missing topics -> (stages, expected exit status, what the last line must name)
CASES = {
    "nothing missing": ((), STAGES, 0, ""),
    "/gps/ephemeris": (("/gps/ephemeris",), STAGES, 3, "no ephemeris"),
    "/nav/receiver_state": (("/nav/receiver_state",), STAGES, 3, "no receiver state"),
    "/gnss/tracks": (("/gnss/tracks",), STAGES, 3, "/gnss/tracks 0"),
    "/mag/field for mag_hci": (("/mag/field",), "mag_hci", 3, "no attitude"),
    "/hci/crossings for mag_hci": (("/hci/crossings",), "mag_hci", 3, "no attitude"),
    "/mag/field for attitude": (("/mag/field", "/hci/crossings"), STAGES, 0, ""),
    "every input topic": (("/gnss/tracks", "/gps/ephemeris", "/nav/receiver_state"), STAGES, 3, "/gnss/tracks 0"),
}


def _bag(tmp_path: Path, missing: tuple[str, ...]) -> Path:
    out = tmp_path / "in"
    with BagReader(SMALL_BAG) as reader, BagWriter(out) as writer:
        for topic, typename, t_ns, raw in reader.raw_messages(stop_ns=reader.start_ns + round(SECONDS * 1e9)):
            topic = RENAMED.get(topic, topic)
            if topic == "/gnss/tracks":
                msg = deserialize(raw, typename)
                msg.carrier_phase_sigma_cycles = np.full(len(msg.carrier_phase_cycles), TRACK_SIGMA_CYCLES)
                raw = serialize(msg, typename)
            if topic not in missing:
                writer.write_raw(topic, typename, raw, t_ns)
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_missing_topic(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], faults: Faults) -> None:
    missing, stages, status, reason = CASES[case]
    out = tmp_path / "out"
    assert main(["process", str(_bag(tmp_path, missing)), str(out), "--stages", stages]) == status
    err = capsys.readouterr().err.strip()
    with BagReader(out) as reader:  # finalized, every input topic copied whole
        counts = {t: n for t, (_, n) in reader.topics.items()}
    assert not any(t in counts for t in missing)
    if status:
        assert "no attitude" in err.splitlines()[-1] and reason in err, err
        faults.clear_error(err.splitlines()[-1])
    else:
        assert counts.get("/attitude/batch", 0) >= 1
        faults.complete()


def test_an_empty_bag_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], faults: Faults) -> None:
    with BagWriter(tmp_path / "empty"):
        pass
    status = main(["process", str(tmp_path / "empty"), str(tmp_path / "out"), "--stages", STAGES])
    err = capsys.readouterr().err.strip()
    assert status in (2, 3) and "Traceback" not in err and "internal error" not in err, err
    faults.clear_error(err.splitlines()[-1])
