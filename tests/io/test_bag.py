"""Bag I/O (io/bag.py): round trips of every message type, format checks, damaged bags, recovery."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from spin_att_nodes.io.bag import BagError, BagReader, BagWriter, recover_bag
from spin_att_nodes.io.samplebag import field_differences, random_message, sample_messages
from spin_att_nodes.io.typestore import typestore

SPIN_ATT_TYPES = sorted(t for t in typestore().types if t.startswith("spin_att_msgs/"))
STANDARD_TYPES = [
    "sensor_msgs/msg/MagneticField",
    "geometry_msgs/msg/QuaternionStamped",
    "geometry_msgs/msg/Vector3Stamped",
    "std_msgs/msg/Float64",
    "rosgraph_msgs/msg/Clock",
]


def test_every_project_message_is_registered() -> None:
    names = {t.rsplit("/", 1)[1] for t in SPIN_ATT_TYPES}
    msg_dir = Path(__file__).resolve().parents[2] / "src" / "spin_att_msgs" / "msg"
    assert names == {p.stem for p in msg_dir.glob("*.msg")}


@pytest.mark.parametrize("compress", [True, False])
def test_round_trip_every_type(tmp_path: Path, compress: bool) -> None:
    rng = np.random.default_rng(7)
    written = []
    for i, typename in enumerate(SPIN_ATT_TYPES + STANDARD_TYPES):
        for j in range(3):  # several per topic, including empty sequences
            written.append((f"/t/{typename.replace('/', '_')}", typename, 1_000 + 10 * i + j,
                            random_message(typename, rng, seq_len=6 * j)))
    bag = tmp_path / "bag"
    with BagWriter(bag, compress=compress) as writer:
        for topic, typename, t_ns, msg in written:
            writer.write(topic, typename, msg, t_ns)
    with BagReader(bag) as reader:
        read = list(reader.messages())
        assert reader.start_ns == 1_000
        assert reader.end_ns == 1_000 + 10 * (len(SPIN_ATT_TYPES + STANDARD_TYPES) - 1) + 2
        assert {t: c for t, (_, c) in reader.topics.items()} == {w[0]: 3 for w in written}
    assert [(t, n, ts) for t, n, ts, _ in read] == [(t, n, ts) for t, n, ts, _ in written]
    for (_, typename, _, got), (_, _, _, want) in zip(read, written, strict=True):
        assert field_differences(got, want, typename) == [], typename


@pytest.mark.parametrize("compress", [True, False])
def test_format_rosbag2_v9_mcap_readable_by_mcap(tmp_path: Path, compress: bool) -> None:
    bag = tmp_path / "bag"
    messages = sample_messages(30, seed=3)
    with BagWriter(bag, compress=compress) as writer:
        for topic, typename, t_ns, msg in messages:
            writer.write(topic, typename, msg, t_ns)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["message_count"] == 30
    (mcap_file,) = bag.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        compressions = {c.compression for c in summary.chunk_indexes}
        got = [(ch.topic, sc.name, m.log_time, m.data) for sc, ch, m in reader.iter_messages()]
    assert compressions == ({"zstd"} if compress else {""})
    with BagReader(bag) as rosbags_reader:
        want = list(rosbags_reader.raw_messages())
    assert [(t, n, ts, bytes(d)) for t, n, ts, d in got] == want


def test_stream_selected_topics_and_time_window(sample_bag: Path) -> None:
    with BagReader(sample_bag) as reader:
        t0 = reader.start_ns
        got = list(reader.raw_messages(["/rf/bursts", "/mag/field"], t0 + 20_000_000, t0 + 60_000_000))
    # sample bag: 1 ms per message cycling over 10 topics; /rf/bursts index 0, /mag/field index 3
    assert [(t, ts - t0) for t, _, ts, _ in got] == [
        ("/rf/bursts", 20_000_000), ("/mag/field", 23_000_000),
        ("/rf/bursts", 30_000_000), ("/mag/field", 33_000_000),
        ("/rf/bursts", 40_000_000), ("/mag/field", 43_000_000),
        ("/rf/bursts", 50_000_000), ("/mag/field", 53_000_000),
    ]


def test_existing_output_is_refused(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    with pytest.raises(BagError, match=r"bag: output bag already exists"):
        BagWriter(tmp_path / "bag")


def _big_bag(path: Path, n: int) -> list[tuple[str, str, int, bytes]]:
    """Bursts of ~200 kB so the bag has several ~1 MiB chunks."""
    rng = np.random.default_rng(5)
    with BagWriter(path) as writer:
        for i in range(n):
            msg = random_message("spin_att_msgs/msg/RfBurst", rng, seq_len=2)
            msg.samples = rng.integers(-3, 4, size=200_000).astype(np.int8)
            writer.write("/rf/bursts", "spin_att_msgs/msg/RfBurst", msg, 10 + i)
    with BagReader(path) as reader:
        return list(reader.raw_messages())


def test_truncated_mcap_one_line_error_and_recover(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    original = _big_bag(bag, 30)
    (mcap_file,) = bag.glob("*.mcap")
    size = mcap_file.stat().st_size
    with mcap_file.open("r+b") as f:
        f.truncate(size * 2 // 3)
    with pytest.raises(BagError) as err, BagReader(bag):
        pass
    message = str(err.value)
    assert "\n" not in message and str(bag) in message and "spin-att recover" in message

    counts, notes = recover_bag(bag, tmp_path / "fixed")
    assert len(notes) == 1 and str(mcap_file) in notes[0]
    with BagReader(tmp_path / "fixed") as reader:
        recovered = list(reader.raw_messages())
    # everything up to the last complete chunk: a prefix of the original, at least half of it
    assert counts == {"/rf/bursts": len(recovered)}
    assert len(original) // 2 <= len(recovered) < len(original)
    assert recovered == original[: len(recovered)]


def test_missing_metadata_one_line_error(tmp_path: Path, sample_bag: Path) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(sample_bag, bag)
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"^\S*bag: not a finalized bag: metadata.yaml is missing .*spin-att recover"):
        BagReader(bag).__enter__()
    counts, notes = recover_bag(bag, tmp_path / "fixed")
    assert notes == [] and sum(counts.values()) == 200
    with BagReader(tmp_path / "fixed") as fixed, BagReader(sample_bag) as orig:
        assert list(fixed.raw_messages()) == list(orig.raw_messages())


def test_missing_bag_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"nope: cannot open bag: .*missing"):
        BagReader(tmp_path / "nope").__enter__()


def test_a_rosbag2_directory_named_dot_bag_reads(tmp_path: Path, sample_bag: Path) -> None:
    """rosbags' AnyReader takes any '*.bag' path for ROS 1; our reader must not."""
    named = tmp_path / "flight.bag"
    shutil.copytree(sample_bag, named)
    with BagReader(sample_bag) as ref, BagReader(named) as reader:
        assert reader.topics == ref.topics
        assert list(reader.raw_messages()) == list(ref.raw_messages())
