"""Each finding of issue 16's "Why", reproduced: these failed on main before the fix.

In the order of the issue: silent loss, undetectable corruption, ``info`` on corrupt bags,
tracebacks in ``recover`` and ``import-if``, silent emptiness, duplicated bursts, parameters,
a full disk, leftovers and noise, the hidden data file. (Signals and orphans, which need real
processes: ``test_signals.py``.)
"""
from __future__ import annotations

import copy
import errno
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from faultlib import LEGACY_BAG, SMALL_BAG, Faults

from spin_att_nodes.cli import main
from spin_att_nodes.io import mcap_scan
from spin_att_nodes.io.bag import BagError, BagIncomplete, BagReader, BagWriter, check_bag
from spin_att_nodes.io.typestore import deserialize, serialize
from spin_att_nodes.pipeline.process import ProcessAborted, read_run_info, run_process
from spin_att_nodes.pipeline.tracker import TrackerConfig, TrackerStage

HEAD_FLIPS = ((1069, 64), (1652, 16), (1967, 32))
"""Three bit flips near the head of the legacy mica_small.mcap (written without CRCs, as every
bag was) that make rosbags skip the whole first chunk without an error: 355 of 2929 messages."""
RF = "spin_att_msgs/msg/RfBurst"


def _copy_with(bag: Path, tmp_path: Path, name: str, edit: Any) -> Path:
    out = tmp_path / name
    shutil.copytree(bag, out)
    mcap = next(out.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    edit(data)
    mcap.write_bytes(bytes(data))
    return out


def _head_flipped(tmp_path: Path) -> Path:
    def flip(data: bytearray) -> None:
        for pos, bit in HEAD_FLIPS:
            data[pos] ^= bit
    return _copy_with(LEGACY_BAG, tmp_path, "flipped", flip)


# -- silent loss ---------------------------------------------------------------------------------

def test_a_chunk_skipped_by_the_reader_is_an_error_naming_the_topics(tmp_path: Path, faults: Faults) -> None:
    bag = _head_flipped(tmp_path)
    with pytest.raises(ProcessAborted) as info:
        run_process(bag, tmp_path / "out", [])
    line = str(info.value)
    assert "messages missing" in line and "/rf/bursts read 17 of 20" in line and "spin-att recover" in line
    assert read_run_info(tmp_path / "out")["complete"] is False  # finalized, and says so
    faults.clear_error(line)


def test_allow_partial_goes_on_and_records_the_shortfall(tmp_path: Path, faults: Faults) -> None:
    warnings: list[str] = []
    result = run_process(_head_flipped(tmp_path), tmp_path / "out", [], warn=warnings.append, allow_partial=True)
    info = read_run_info(tmp_path / "out")
    assert info["complete"] is False and result.complete is False
    assert info["missing"]["/rf/bursts"] == [17, 20]
    assert len([w for w in warnings if "messages missing" in w]) == 1
    faults.complete()


def _overcounted(crc_bag: Path, tmp_path: Path) -> Path:
    """crc_bag whose metadata.yaml claims one /rf/bursts message more than the files hold."""
    bag = tmp_path / "overcounted"
    shutil.copytree(crc_bag, bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    for entry in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if entry["topic_metadata"]["name"] == "/rf/bursts":
            entry["message_count"] += 1
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    return bag


def test_process_cli_exit_2_then_allow_partial(
    crc_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _overcounted(crc_bag, tmp_path)
    assert main(["process", str(bag), str(tmp_path / "a"), "--stages", "diff_phase"]) == 2
    err = capsys.readouterr().err
    assert "/rf/bursts read 6 of 7" in err and "--allow-partial" in err and "Traceback" not in err
    assert main(["process", str(bag), str(tmp_path / "b"), "--stages", "diff_phase", "--allow-partial"]) == 0
    assert "INCOMPLETE" in capsys.readouterr().out
    assert read_run_info(tmp_path / "b")["missing"] == {"/rf/bursts": [6, 7]}


def test_report_and_export_if_refuse_a_short_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _head_flipped(tmp_path)
    assert main(["export-if", str(bag), "--out", str(tmp_path / "raw")]) == 2
    assert "messages missing" in capsys.readouterr().err and not (tmp_path / "raw").exists()


def test_the_fallback_reads_an_intact_data_section_when_the_summary_is_damaged(
    crc_bag: Path, crc_messages: list[tuple[str, int, bytes]], tmp_path: Path
) -> None:
    size = next(crc_bag.glob("*.mcap")).stat().st_size

    def break_summary(data: bytearray) -> None:  # the footer points the summary elsewhere
        data[size - 8 - 29 + 9: size - 8 - 29 + 17] = (size + 10).to_bytes(8, "little")

    bag = _copy_with(crc_bag, tmp_path, "nosummary", break_summary)
    with BagReader(bag) as reader:
        assert "read chunk by chunk" in reader.fallback
        got = sorted((t, n, d) for t, _, n, d in reader.raw_messages())
    assert got == sorted(crc_messages)


# -- corruption detected ---------------------------------------------------------------------------

def test_bags_carry_chunk_data_and_summary_crcs(crc_bag: Path) -> None:
    result = mcap_scan.ScanResult()
    n = sum(1 for _ in mcap_scan.scan(next(crc_bag.glob("*.mcap")), result))
    assert n > 0 and result.chunks >= 2 and result.chunks_with_crc == result.chunks
    assert result.data_crc and result.data_crc_ok is True and result.summary_crc_ok is True


def test_a_payload_flip_is_an_error_not_another_attitude(crc_bag: Path, tmp_path: Path, faults: Faults) -> None:
    mcap = next(crc_bag.glob("*.mcap"))
    bag = _copy_with(crc_bag, tmp_path, "flip", lambda d: d.__setitem__(len(d) // 2, d[len(d) // 2] ^ 4))
    with pytest.raises(BagError, match="CRC") as info, BagReader(bag) as reader:
        list(reader.raw_messages())
    assert mcap.stat().st_size == next(bag.glob("*.mcap")).stat().st_size
    faults.clear_error(str(info.value))


def test_info_check_fails_on_a_corrupt_bag_and_passes_a_good_one(
    crc_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["info", str(crc_bag), "--check"]) == 0
    assert "check passed" in capsys.readouterr().out
    bag = _copy_with(crc_bag, tmp_path, "flip", lambda d: d.__setitem__(len(d) // 2, d[len(d) // 2] ^ 1))
    assert main(["info", str(bag), "--check"]) == 2
    captured = capsys.readouterr()
    assert "CRC" in captured.out and "check failed" in captured.err


def test_info_check_finds_an_undecodable_message(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag") as writer:
        writer.write_raw("/rf/bursts", RF, b"\x00\x01\x00\x00" + b"\x07" * 5, 1)
    problems, _ = check_bag(tmp_path / "bag")
    assert problems == ["/rf/bursts: 1 messages do not decode"]


# -- recover never crashes ---------------------------------------------------------------------------

def test_recover_skips_a_zstd_corrupt_chunk_and_keeps_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], faults: Faults
) -> None:
    bag = _copy_with(LEGACY_BAG, tmp_path, "zstd", lambda d: d.__setitem__(1_000_000, d[1_000_000] ^ 0xFF))
    with pytest.raises(BagError), BagReader(bag) as reader:  # reading it is an error...
        list(reader.raw_messages())
    assert main(["recover", str(bag), "-o", str(tmp_path / "rec")]) == 0  # ...recover salvages the rest
    out = capsys.readouterr().out
    assert "skipped: " in out and "log times" in out and "topics /" in out
    with BagReader(tmp_path / "rec") as reader:
        assert 2000 < sum(n for _, n in reader.topics.values()) < 2929
    faults.complete()


@pytest.mark.parametrize("size", [0, 10, 8, 50])
def test_recover_of_a_file_too_short_is_one_line(
    size: int, tmp_path: Path, capsys: pytest.CaptureFixture[str], faults: Faults
) -> None:
    path = tmp_path / "short.mcap"
    path.write_bytes(SMALL_BAG.joinpath("mica_small.mcap").read_bytes()[:size])
    assert main(["recover", str(path), "-o", str(tmp_path / "rec")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("spin-att: error: ") and "\n" not in err and not (tmp_path / "rec").exists()
    faults.clear_error(err)


# -- import-if --sidecar ------------------------------------------------------------------------------

@pytest.fixture
def exported(crc_bag: Path, tmp_path: Path) -> Path:
    assert main(["export-if", str(crc_bag), "--out", str(tmp_path / "raw")]) == 0
    return tmp_path / "raw"


@pytest.mark.parametrize(("key", "value"), [
    ("sample_rate_hz", "fast"), ("sample_rate_hz", None), ("bits_per_sample", 2.5), ("bursts", []),
    ("bursts", [{"burst_index": 0}]), ("antennas", [{"id": 1}]), ("eci_epoch_gps_s", [1]), ("encoding", 7),
])
def test_import_if_sidecar_with_a_wrong_value_is_one_line_and_leaves_nothing(
    key: str, value: Any, exported: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], faults: Faults
) -> None:
    side = json.loads((exported / "rawif.json").read_text())
    side[key] = value
    (exported / "rawif.json").write_text(json.dumps(side))
    out = tmp_path / "imported"
    status = main(["import-if", *map(str, sorted(exported.glob("*.bin"))), "--sidecar", str(exported / "rawif.json"),
                   "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 2 and key in err and "\n" not in err and not out.exists()
    faults.clear_error(err)


# -- silent emptiness -------------------------------------------------------------------------------

def _bad_bursts(crc_bag: Path, tmp_path: Path, spoil: Any) -> Path:
    out = tmp_path / "bad_bursts"
    with BagReader(crc_bag) as reader, BagWriter(out) as writer:
        for topic, typename, t_ns, raw in reader.raw_messages(stop_ns=reader.start_ns + 1_600_000_000):
            if topic == "/rf/bursts":
                msg = deserialize(raw, typename)
                spoil(msg)
                raw = serialize(msg, typename)
            writer.write_raw(topic, typename, raw, t_ns)
    return out


def _set(**values: Any) -> Any:
    def spoil(msg: Any) -> None:
        for k, v in values.items():
            setattr(msg, k, v)
    return spoil


SPOILED = {
    "nan sample rate": (_set(sample_rate_hz=float("nan")), "bad sample rate"),
    "zero sample rate": (_set(sample_rate_hz=0.0), "bad sample rate"),
    "length mismatch": (lambda m: setattr(m, "samples", m.samples[:-10]), "declared"),
    "unknown encoding": (_set(encoding=9), "unknown encoding"),
    "all-zero samples": (lambda m: setattr(m, "samples", np.zeros_like(m.samples)), "no signal"),
    "more antenna ids than antennas": (lambda m: setattr(m, "antenna_ids", [*m.antenna_ids, "C"]), "declared"),
}


@pytest.mark.parametrize("case", sorted(SPOILED))
def test_unusable_bursts_give_one_warning_a_summary_and_exit_3(
    case: str, crc_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], faults: Faults
) -> None:
    spoil, reason = SPOILED[case]
    bag = _bad_bursts(crc_bag, tmp_path, spoil)
    status = main(["process", str(bag), str(tmp_path / "out"), "--stages", "tracker,diff_phase,attitude"])
    err = capsys.readouterr().err
    assert status == 3, err
    first = [line for line in err.splitlines() if "spin-att: warning:" in line and reason in line]
    assert first and len(first) == len(set(first)), err  # 4 bursts: one line per cause (per antenna at most)
    assert "warning cause(s):" in err and "4 x tracker: burst 0" in err
    assert "spin-att: no attitude: 0 converged batches" in err and reason in err.splitlines()[-1]
    faults.clear_error(err.splitlines()[-1])


# -- duplicated and out-of-order bursts ----------------------------------------------------------------

def test_duplicate_bursts_are_dropped_with_a_warning_and_out_of_order_ones_reordered(crc_bag: Path) -> None:
    with BagReader(crc_bag) as reader:
        msgs = list(reader.messages(stop_ns=reader.start_ns + 1_100_000_000))
    bursts = [m for m in msgs if m[0] == "/rf/bursts"]
    context = [m for m in msgs if m[0] != "/rf/bursts"]
    assert len(bursts) == 3

    def run(order: list[int]) -> tuple[list[Any], list[str]]:
        stage = TrackerStage(TrackerConfig())
        outs = []
        for topic, _, t_ns, msg in context:
            outs += stage.on_message(topic, msg, t_ns)
        for i in order:
            topic, _, t_ns, msg = bursts[i]
            outs += stage.on_message(topic, copy.deepcopy(msg), t_ns)
        return outs + stage.finish(), stage.causes

    plain, causes = run([0, 1, 2])
    assert causes == []
    twice, causes = run([0, 1, 1, 2])
    assert len(twice) == len(plain) and [c for c in causes if "duplicate burst 1" in c]
    swapped, causes = run([0, 2, 1])
    assert [c for c in causes if "burst 1 out of order" in c]
    key = [(int(o.msg.burst_index), o.msg.antenna_id, int(o.msg.prn), int(o.msg.status)) for o in plain]
    assert [(int(o.msg.burst_index), o.msg.antenna_id, int(o.msg.prn), int(o.msg.status)) for o in swapped] == key


# -- parameters ------------------------------------------------------------------------------------

@pytest.mark.parametrize(("text", "needle"), [
    ("trackr:\n  ros__parameters:\n    detection_cn0_dbhz: 30.0\n", "unknown section(s) 'trackr'"),
    ("tracker:\n  ros__parameters:\n    detection_cn0_dbhz: .inf\n", "'detection_cn0_dbhz' must be finite"),
])
def test_misspelled_section_and_infinite_value_are_errors(
    text: str, needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "p.yaml").write_text(text)
    assert main(["process", str(SMALL_BAG), str(tmp_path / "out"), "--params", str(tmp_path / "p.yaml")]) == 2
    assert needle in capsys.readouterr().err


# -- a full disk ------------------------------------------------------------------------------------

def _disk_full_after(monkeypatch: pytest.MonkeyPatch, writes: int, close_fails: bool) -> None:
    from spin_att_nodes.io import bag as bag_module

    calls = {"n": 0}
    real_write, real_close = bag_module._Rosbag2McapWriter.write, bag_module._Rosbag2McapWriter.close

    def write(self: Any, *args: Any) -> None:
        calls["n"] += 1
        if calls["n"] > writes:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_write(self, *args)

    def close(self: Any, *args: Any) -> None:
        if close_fails:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_close(self, *args)

    monkeypatch.setattr(bag_module._Rosbag2McapWriter, "write", write)
    monkeypatch.setattr(bag_module._Rosbag2McapWriter, "close", close)


@pytest.mark.parametrize("close_fails", [False, True])
def test_a_full_disk_names_the_path_and_the_recover_hint(
    close_fails: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    faults: Faults
) -> None:
    _disk_full_after(monkeypatch, 500, close_fails)
    out = tmp_path / "out"
    assert main(["process", str(SMALL_BAG), str(out), "--stages", "tracker"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(out) in err and "No space left on device" in err
    if close_fails:
        assert "spin-att recover" in err and not (out / "metadata.yaml").exists()
    else:
        assert "finalized and readable" in err
        with BagReader(out) as reader:
            assert sum(n for _, n in reader.topics.values()) == 500
    faults.clear_error(err)


# -- leftovers and noise ----------------------------------------------------------------------------

def test_failed_report_and_export_if_leave_no_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], crc_bag: Path
) -> None:
    bag = _head_flipped(tmp_path)
    assert main(["report", str(bag), "--out", str(tmp_path / "rep")]) == 2
    assert not (tmp_path / "rep").exists()
    assert main(["export-if", str(crc_bag), "--out", str(tmp_path / "raw"), "--topic", "/mag/field"]) == 2
    assert not (tmp_path / "raw").exists()
    (tmp_path / "empty").mkdir()
    assert main(["export-if", str(bag), "--out", str(tmp_path / "empty")]) == 2
    assert (tmp_path / "empty").is_dir() and not any((tmp_path / "empty").iterdir())
    assert "Traceback" not in capsys.readouterr().err


def test_numpy_warnings_never_reach_the_user(
    crc_bag: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    bag = _bad_bursts(crc_bag, tmp_path, _set(if_frequency_hz=float("inf")))
    main(["process", str(bag), str(tmp_path / "out"), "--stages", "tracker"])
    err = capfd.readouterr().err
    assert "RuntimeWarning" not in err and "Traceback" not in err


# -- the hidden data file -----------------------------------------------------------------------------

def test_a_simulated_bag_carries_its_final_name(tmp_path: Path) -> None:
    from spin_att_nodes.sim.scenario import load_scenario
    from spin_att_nodes.sim.simulate import simulate_in_place

    sc = load_scenario().replace("window", duration_s=0.5)
    simulate_in_place(sc, tmp_path / "flight")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight"]
    assert sorted(p.name for p in (tmp_path / "flight").iterdir()) == ["flight.mcap", "metadata.yaml"]
    with BagReader(tmp_path / "flight") as reader:
        assert reader.topics


def test_bag_incomplete_is_a_bag_error() -> None:
    assert issubclass(BagIncomplete, BagError)
