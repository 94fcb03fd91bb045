"""The lean MCAP write path of io/bag.py writes the very bytes of rosbags' own writer.

``_Rosbag2McapWriter.write`` / ``close_chunk`` and ``_Writer.write`` repack what rosbags'
``McapWriter`` and ``Writer`` write, per message and per chunk. The reference here is rosbags'
code itself (its ``write`` and ``close_chunk``, with the chunk CRC patched in afterwards, as
io/bag.py did before), so any difference in a record, an index or the summary shows.
"""
from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter

from spin_att_nodes.io import bag as bag_module
from spin_att_nodes.io import mcap_scan
from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.io.samplebag import sample_messages
from spin_att_nodes.io.typestore import serialize


class _RosbagsMcapWriter(bag_module._Rosbag2McapWriter):
    """rosbags' per-message and per-chunk writing, the chunk CRC patched in after it."""

    write = McapWriter.write

    def close_chunk(self) -> None:
        crc = zlib.crc32(self.chunk.bio.getbuffer())
        start = self.bio.tell()
        McapWriter.close_chunk(self)
        end = self.bio.tell()
        self.bio.seek(start + mcap_scan.CHUNK_CRC_OFFSET)
        self.bio.write(struct.pack("<I", crc))
        self.bio.seek(end)


def _write(path: Path, messages: list[tuple[str, str, int, bytes]], compress: bool) -> bytes:
    path.parent.mkdir()
    with BagWriter(path, compress=compress) as writer:
        writer.leap_seconds_source = "test"
        for topic, typename, t_ns, data in messages:
            writer.write_raw(topic, typename, data, t_ns)
    return (path / f"{path.name}.mcap").read_bytes()


def _messages(n: int, big: int) -> list[tuple[str, str, int, bytes]]:
    """``n`` sample messages (times out of order now and then) and ``big`` of 300 kB, so that
    several chunks close."""
    rng = np.random.default_rng(5)
    out = [(topic, typename, int(t_ns) - int(rng.integers(0, 3)) * 1000, serialize(msg, typename))
           for topic, typename, t_ns, msg in sample_messages(n, seed=11)]
    out += [("/big", "std_msgs/msg/String", 10_000 + i, b"\x00\x01\x00\x00" + bytes(rng.integers(0, 4, 300_000, dtype=np.uint8)))
            for i in range(big)]
    return out


@pytest.mark.parametrize("compress", [True, False])
def test_lean_writer_writes_the_bytes_of_rosbags_writer(tmp_path: Path, monkeypatch: Any, compress: bool) -> None:
    messages = _messages(400, 8)
    fast = _write(tmp_path / "fast" / "bag", messages, compress)
    monkeypatch.setattr(bag_module._Writer, "STORAGE_PLUGINS", {StoragePlugin.MCAP: _RosbagsMcapWriter})
    monkeypatch.setattr(bag_module._Writer, "write", Writer.write)
    stock = _write(tmp_path / "stock" / "bag", messages, compress)
    assert len(fast) == len(stock)
    assert fast == stock
    with BagReader(tmp_path / "fast" / "bag") as reader:
        assert [(t, ts, raw) for t, _, ts, raw in reader.raw_messages()] == sorted(
            [(t, ts, raw) for t, _, ts, raw in messages], key=lambda m: m[1])
