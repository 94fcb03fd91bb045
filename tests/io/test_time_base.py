"""Bags written before ROS-time stamps (GPS time on the 1980 epoch, no time base record) are still
read, replayed and processed: ``BagReader`` converts their stamps and log times as it reads.

``bags/mica_small_gps_stamps`` is ``bags/mica_small`` as the code before issue 11 wrote it; the
current ``bags/mica_small`` is the same simulation written with ROS-time stamps (plus /tf).
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from spin_att_nodes.cli import main
from spin_att_nodes.io.bag import BagError, BagReader, read_custom_data, rewrite_with_custom_data
from spin_att_nodes.io.gpstime import TIME_BASE_KEY, gps_to_ros_ns
from spin_att_nodes.io.samplebag import write_sample_bag

BAGS = Path(__file__).resolve().parents[2] / "bags"
LEGACY, CURRENT = BAGS / "mica_small_gps_stamps", BAGS / "mica_small"
NEW_TOPICS = {"/tf", "/tf_static"}


def _raw(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with BagReader(bag) as reader:
        for topic, _, t_ns, data in reader.raw_messages():
            out.setdefault(topic, []).append((t_ns, data))
    return out


def test_a_legacy_bag_reads_as_the_same_bag_in_ros_time() -> None:
    with BagReader(LEGACY) as legacy, BagReader(CURRENT) as current:
        assert legacy.legacy_gps_stamps and not current.legacy_gps_stamps
        assert (legacy.start_ns, legacy.end_ns) == (current.start_ns, current.end_ns)
        # the file itself holds GPS time: 18 s of leap seconds and the 1980 epoch away
        raw_start = int(legacy._open().start_time)
        assert gps_to_ros_ns(raw_start) == legacy.start_ns and legacy.start_ns - raw_start == (315_964_800 - 18) * 10**9
    old, new = _raw(LEGACY), _raw(CURRENT)
    assert set(new) - set(old) == NEW_TOPICS
    for topic in old:  # every byte and log time, after the conversion
        assert old[topic] == new[topic], topic


def test_a_window_of_a_legacy_bag_is_given_in_ros_time() -> None:
    with BagReader(LEGACY) as legacy, BagReader(CURRENT) as current:
        start = current.start_ns + 2 * 10**9
        window = [(t, d) for _, _, t, d in legacy.raw_messages(["/mag/field"], start, start + 10**9)]
        assert window == [(t, d) for _, _, t, d in current.raw_messages(["/mag/field"], start, start + 10**9)]
        assert len(window) == 100


def test_info_notes_the_time_base(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(LEGACY)]) == 0
    out = capsys.readouterr().out
    assert "time base: GPS-time stamps (written before the time base record; converted to ROS time UTC as read" in out
    assert "start:     2022-01-01 00:59:42.000000000 UTC = GPS week 2190, 522000.000000000 s" in out
    assert main(["info", str(CURRENT)]) == 0
    out = capsys.readouterr().out
    assert "time base: ROS time, UTC on the Unix epoch (GPS - UTC = 18 s, from brdc0010.22n LEAP SECONDS" in out
    assert "start:     2022-01-01 00:59:42.000000000 UTC" in out


def test_an_mcap_file_alone_tells_its_time_base_by_its_rosbag2_record(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(CURRENT / "mica_small.mcap")]) == 0
    assert "time base: ROS time, UTC on the Unix epoch" in capsys.readouterr().out
    assert main(["info", str(LEGACY / "mica_small.mcap")]) == 0
    out = capsys.readouterr().out
    assert "time base: GPS-time stamps" in out and "start:     2022-01-01 00:59:42.000000000 UTC" in out


def test_a_bag_recorded_by_rosbag2_is_ros_time_without_the_record(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "bag", n_messages=10)
    meta = bag / "metadata.yaml"
    body = yaml.safe_load(meta.read_text())
    info = body["rosbag2_bagfile_information"]
    info["custom_data"], info["ros_distro"] = None, "kilted"  # as `ros2 bag record` writes it
    meta.write_text(yaml.safe_dump(body))
    with BagReader(bag) as reader:
        assert not reader.legacy_gps_stamps
        assert [t for _, _, t, _ in reader.raw_messages()] == [t for _, _, t, _ in _raw_list(tmp_path)]
    info["ros_distro"] = "rosbags"  # spin_att's writer, without the record: a legacy bag
    meta.write_text(yaml.safe_dump(body))
    with BagReader(bag) as reader:
        assert reader.legacy_gps_stamps


def _raw_list(tmp_path: Path) -> list[tuple[str, str, int, bytes]]:
    with BagReader(write_sample_bag(tmp_path / "again", n_messages=10)) as reader:
        return list(reader.raw_messages())


def test_every_written_bag_records_its_time_base(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "bag", n_messages=20)
    base = json.loads(read_custom_data(bag)[TIME_BASE_KEY])
    assert base["stamps"] == "ros_utc_unix" and base["gps_minus_utc_s"] == 18
    assert base["leap_seconds_source"].startswith("IERS leap-seconds.list")


def test_custom_data_rewrite_keeps_every_message(tmp_path: Path) -> None:
    bag = write_sample_bag(tmp_path / "bag", n_messages=40)
    before = _raw(bag)
    rewrite_with_custom_data(bag, {"k": "v"})
    assert _raw(bag) == before
    custom = read_custom_data(bag)
    assert custom["k"] == "v" and TIME_BASE_KEY in custom
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())
    assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "metadata.yaml"]
    with pytest.raises(BagError, match="GPS-time stamps is not rewritten"):
        rewrite_with_custom_data(LEGACY, {"k": "v"})
    assert sorted(p.name for p in BAGS.iterdir() if p.name.startswith(".")) == []


def test_a_custom_data_rewrite_keeps_the_file_up_to_its_metadata_and_stays_readable_by_every_reader(
        tmp_path: Path) -> None:
    from mcap.reader import make_reader

    from spin_att_nodes.io.bag import check_bag

    bag = write_sample_bag(tmp_path / "bag", n_messages=300)
    mcap = bag / "bag.mcap"
    before, size_before = mcap.read_bytes(), mcap.stat().st_size
    rewrite_with_custom_data(bag, {"k": "v" * 5000}, leap_seconds_source="a source")  # a longer record
    rewrite_with_custom_data(bag, {"k": "w", "k2": "x"})  # and a shorter one, on the rewritten file
    after = mcap.read_bytes()
    with mcap.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        records = [dict(m.metadata) for m in reader.iter_metadata() if m.name == "rosbag2"]
        messages = list(reader.iter_messages())
    # every chunk and message index kept its bytes and offsets: the summary's chunk indexes hold
    first_chunk = min(c.chunk_start_offset for c in summary.chunk_indexes)
    last_index = max(c.message_index_offsets[k] + 1 for c in summary.chunk_indexes for k in c.message_index_offsets)
    assert after[:last_index] == before[:last_index] and first_chunk > 0 and len(after) < size_before + 200
    assert len(messages) == summary.statistics.message_count == 300 and len(records) == 1
    yaml_meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert yaml.safe_load(records[0]["serialized_metadata"]) == yaml_meta
    custom = read_custom_data(bag)
    assert custom["k"] == "w" and custom["k2"] == "x"
    assert json.loads(custom[TIME_BASE_KEY])["leap_seconds_source"] == "a source"  # kept by the second rewrite
    assert check_bag(bag) == ([], [])
    assert len(_raw(bag)["/mag/field"]) > 0


def test_a_custom_data_rewrite_refuses_a_bag_it_cannot_keep_byte_for_byte(tmp_path: Path) -> None:
    from spin_att_nodes.io.mcap_scan import McapFormatError, copy_with_metadata

    bag = write_sample_bag(tmp_path / "bag", n_messages=20)
    with pytest.raises(McapFormatError, match="'other' is not the last record of the data section"):
        copy_with_metadata(bag / "bag.mcap", tmp_path / "copy.mcap", "other", {})
    (bag / "bag_1.mcap").write_bytes((bag / "bag.mcap").read_bytes())
    files = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(BagError, match=r"not a finalized bag of one \.mcap file"):
        rewrite_with_custom_data(bag, {"k": "v"})
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == files
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())
