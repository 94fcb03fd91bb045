"""Streaming rosbag2 MCAP bag I/O (metadata.yaml version 9, zstd chunk compression) with rosbags.

Messages are typestore instances (:mod:`spin_att_nodes.io.typestore`); times are int ns of ROS
time (UTC since 1970-01-01, :mod:`spin_att_nodes.io.gpstime`), header stamps and log times alike.

What rosbag2's own MCAP plugin (``rosbag2_storage_mcap``) writes and these bags have too: the
``ros2`` profile, one schema per type (``ros2msg`` text), channels with the
``offered_qos_profiles`` and ``topic_type_hash`` (RIHS01) metadata entries, the ``rosbag2``
metadata record (``serialized_metadata``: the bag's metadata, ``custom_data`` included), chunk
indexes and statistics, and ``metadata.yaml``. Every bag written here records its time base in
``custom_data`` (:data:`~spin_att_nodes.io.gpstime.TIME_BASE_KEY`). A bag of this writer
(``ros_distro: rosbags``) without that record was written before the stamps became ROS time (GPS time on the 1980 epoch): :class:`BagReader`
converts its header stamps and log times to ROS time as it reads (``legacy_gps_stamps``).

Nothing is lost silently and nothing damaged passes for good: :class:`BagWriter` writes the MCAP
chunk, data and summary CRC-32s (rosbags writes 0), :class:`BagReader` checks them and compares
the messages it read with the bag's own counts (:class:`BagIncomplete`), :func:`check_bag` is
``spin-att info --check`` and :func:`recover_bag` salvages what is readable (:mod:`.mcap_scan`).
"""
from __future__ import annotations

import json
import shutil
import struct
import sys
import zlib
from array import array
from collections import defaultdict
from collections.abc import Iterable, Iterator
from functools import partial
from io import BytesIO
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from backports import zstd
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, PendingChunk, write_channel, write_string

from spin_att_nodes.io import mcap_scan, yaml_safe
from spin_att_nodes.io.gpstime import (
    ROS_TIME_BASE,
    TIME_BASE_KEY,
    gps_minus_utc_s,
    gps_to_ros_ns,
    leap_second_table,
    ros_to_gps_ns,
)
from spin_att_nodes.io.typestore import cdr_restamp, cdr_stamp_ns, deserialize, has_header, serialize, typestore

OP_MESSAGE = 0x05
"""MCAP opcode of a Message record."""
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""A Message record up to its data: opcode, record length, channel id, sequence, log time, publish time."""
ZSTD_LEVEL = 1
"""zstd level of the chunks: the RF bursts (most of a raw bag) compress to 30.1 % of their size at
level 1 and to 29.7 % at rosbags' default 3, in 0.74x the CPU time (``process`` writes 31 MB)."""
CHUNK_SIZE = 1 << 20
"""A chunk is closed once its uncompressed records pass this many bytes (rosbags' size)."""


class BagError(RuntimeError):
    """A bag could not be read or written; the message names the path and the problem."""


class _Rosbag2McapWriter(McapWriter):
    """rosbags' MCAP storage, with each channel's ``topic_type_hash`` as rosbag2's plugin writes it,
    and the CRC-32 of each chunk (rosbags writes 0); the data and summary CRCs are filled in after
    close (:func:`mcap_scan.seal_crcs`). Chunks are compressed at :data:`ZSTD_LEVEL`."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        if self.compression:
            self.compressor = partial(zstd.compress, level=ZSTD_LEVEL)

    def add_connection(self, connection: Any, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        write_string(metadata, "offered_qos_profiles")
        write_string(metadata, offered_qos_profiles)
        write_string(metadata, "topic_type_hash")
        write_string(metadata, connection.digest)
        ext = connection.ext
        self.channels.append(Channel(connection.id, connection.msgtype, connection.topic, ext.serialization_format,
                                     metadata.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        """rosbags' ``McapWriter.write`` (the same Message record, index entry and statistics, the
        chunk closed past 1 MiB), with the record's header packed at once: a third of its cost."""
        chunk, cid = self.chunk, connection.id
        bio = chunk.bio
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
            self.message_start_time = min(timestamp, self.message_start_time)
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
            self.message_end_time = max(timestamp, self.message_end_time)
        self.channel_stats[cid] += 1
        chunk.msgs[cid].append((timestamp, bio.tell()))
        bio.write(_MESSAGE_HEAD.pack(OP_MESSAGE, _MESSAGE_HEAD.size - 9 + len(data), cid, 0, timestamp, timestamp))
        bio.write(data)
        if bio.tell() > CHUNK_SIZE:
            self.close_chunk()

    def close_chunk(self) -> None:
        """rosbags' ``McapWriter.close_chunk`` (the Chunk record, one MessageIndex record per
        channel, the ChunkIndex kept for the summary; the same bytes), with the chunk's CRC-32
        (rosbags writes 0) and each message index packed at once."""
        chunk, bio = self.chunk, self.bio
        body = chunk.bio.getvalue()
        compressed = self.compressor(body) if self.compression else body
        compression = self.compression.encode()
        head = struct.pack("<QQQI", chunk.message_start_time, chunk.message_end_time, len(body), zlib.crc32(body))
        chunk_start = bio.tell()
        bio.write(struct.pack("<BQ", 0x06, len(head) + 4 + len(compression) + 8 + len(compressed)) + head
                  + struct.pack("<I", len(compression)) + compression + struct.pack("<Q", len(compressed)))
        bio.write(compressed)
        chunk_end = bio.tell()
        offsets = []
        for cid, msgs in chunk.msgs.items():
            offsets.append((cid, bio.tell()))
            entries = array("Q", [v for entry in msgs for v in entry])
            if sys.byteorder != "little":
                entries.byteswap()
            bio.write(struct.pack("<BQHI", 0x07, 6 + len(entries) * 8, cid, len(entries) * 8) + entries.tobytes())
        rec = BytesIO()
        rec.write(struct.pack("<QQQQI", chunk.message_start_time, chunk.message_end_time, chunk_start,
                              chunk_end - chunk_start, len(offsets) * 10))
        rec.write(b"".join(struct.pack("<HQ", cid, offset) for cid, offset in offsets))
        rec.write(struct.pack("<QI", bio.tell() - chunk_end, len(compression)) + compression
                  + struct.pack("<QQ", len(compressed), len(body)))
        self.chunks.append(rec)
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def close(self, version: int, metadata: str) -> None:
        super().close(version, metadata)
        mcap_scan.seal_crcs(self.path)


class _Writer(Writer):
    STORAGE_PLUGINS = {StoragePlugin.MCAP: _Rosbag2McapWriter}

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        """rosbags' ``Writer.write`` for chunk compression or none, without its check that
        ``connection`` is one of the bag's (a comparison with each; :class:`BagWriter` only
        passes its own)."""
        if self.storage is None or self.compression_mode == CompressionMode.MESSAGE:
            super().write(connection, timestamp, data)
            return
        self.storage.write(connection, timestamp, data)
        self.counts[connection.id] += 1
        if timestamp < self.min_timestamp:
            self.min_timestamp = timestamp
        if timestamp > self.max_timestamp:
            self.max_timestamp = timestamp


def _time_base_record(start_ns: int | None, leap_seconds_source: str) -> str:
    """The time base record (:data:`TIME_BASE_KEY`) of a bag whose first log time is ``start_ns`` (None: no message)."""
    start_gps_ns = ros_to_gps_ns(start_ns) if start_ns is not None else None
    return json.dumps({
        "stamps": ROS_TIME_BASE,
        "gps_minus_utc_s": gps_minus_utc_s(start_gps_ns) if start_gps_ns is not None else None,
        "leap_seconds_source": leap_seconds_source,
    }, sort_keys=True)


def _legacy_gps_stamps(custom_data: dict[str, str], written_by: str) -> bool:
    """See :attr:`BagReader.legacy_gps_stamps`."""
    return TIME_BASE_KEY not in custom_data and written_by == "rosbags"


class BagWriter:
    """Write a rosbag2 MCAP bag. Use as a context manager so it is always finalized.

    Every chunk, the data section and the summary carry their CRC-32, so that a reader can tell
    a damaged bag from a good one. Log times are ROS time. On close the time base record (:data:`TIME_BASE_KEY`) goes into
    ``custom_data``, with GPS - UTC at the bag start and its source (``leap_seconds_source``,
    default the shipped table; simulate and import-if give the RINEX header's when it has one).
    """

    def __init__(self, path: str | Path, compress: bool = True) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: output bag already exists")
        self._writer = _Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.leap_seconds_source = leap_second_table().source

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def set_custom_data(self, key: str, value: str) -> None:
        """Store ``key: value`` in the bag's ``custom_data`` (metadata.yaml and the MCAP ``rosbag2`` record)."""
        self._writer.set_custom_data(key, value)

    def close(self) -> None:
        """Finalize the bag (writes the MCAP summary and metadata.yaml). Idempotent.

        Raises:
            BagError: the bag cannot be finalized (a full disk): names the path, with the recover hint.
        """
        writer: _Writer | None = self._writer
        self._writer = None  # type: ignore[assignment]
        if writer is None:
            return
        start_ns = writer.min_timestamp if any(self.counts.values()) else None
        writer.set_custom_data(TIME_BASE_KEY, _time_base_record(start_ns, self.leap_seconds_source))
        try:
            writer.close()
        except OSError as exc:
            raise BagError(f"{self.path}: cannot finalize the bag: {exc.strerror or exc}"
                           f"{recover_hint(self.path)}") from None

    def _connection(self, topic: str, typename: str, qos: str = "") -> Any:
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, typename, typestore=typestore(), offered_qos_profiles=[])
            self._connections[topic] = conn
            self.counts[topic] = 0
        return conn

    def write(self, topic: str, typename: str, msg: Any, log_time_ns: int) -> None:
        """Serialize and write one message."""
        self.write_raw(topic, typename, serialize(msg, typename), log_time_ns)

    def write_raw(self, topic: str, typename: str, data: bytes, log_time_ns: int) -> None:
        """Write one already-serialized CDR message (an OSError, e.g. a full disk, is a BagError naming the bag)."""
        try:
            self._writer.write(self._connection(topic, typename), int(log_time_ns), data)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot write: {exc.strerror or exc}") from None
        self.counts[topic] += 1


class BagIncomplete(BagError):
    """Fewer messages could be read than the bag's own counts say it holds.

    ``missing`` maps topic -> (messages read, messages the bag's metadata or MCAP summary count).
    """

    def __init__(self, path: Path, missing: dict[str, tuple[int, int]]) -> None:
        self.missing = missing
        super().__init__(f"{path}: messages missing: {describe_missing(missing)}{recover_hint(path)}; "
                         "--allow-partial goes on with what can be read")


def describe_missing(missing: dict[str, tuple[int, int]]) -> str:
    """``/rf/bursts read 18 of 20, /mag/field read 0 of 1000`` (sorted by topic)."""
    return ", ".join(f"{t} read {got} of {want}" for t, (got, want) in sorted(missing.items()))


class BagReader:
    """Stream messages from a rosbag2 bag in log-time order without loading it whole.

    Nothing is lost silently. On open, the data-section CRC of every MCAP file is checked (when
    its writer computed one, as :class:`BagWriter` does); chunk CRCs are checked as chunks are
    read. Reading every message of a topic (no time window) and getting fewer than the bag's
    own counts (metadata.yaml and the MCAP summary statistics, the larger) raises
    :class:`BagIncomplete` at the end, unless ``allow_partial``: then ``missing`` records the
    shortfall. When rosbags cannot open a bag whose data section is intact (a damaged summary
    or index), the messages are read chunk by chunk from the data section instead
    (:func:`mcap_scan.scan`, file order) and ``fallback`` says why.
    """

    def __init__(self, path: str | Path, allow_partial: bool = False) -> None:
        self.path = Path(path)
        self.allow_partial = allow_partial
        self.missing: dict[str, tuple[int, int]] = {}
        self.fallback = ""
        self._reader: Rosbag2Reader | None = None
        """rosbags' rosbag2 reader (not ``AnyReader``: the messages are deserialized with this
        project's typestore, so the type definitions that ``AnyReader`` parses from the bag and
        registers in one of its own on every open, 0.07-0.1 CPU s for the 60 s flight's 21 types,
        would go unused; and it takes any path ending in ".bag" for a ROS 1 bag)."""
        self.custom_data: dict[str, str] = {}
        """The bag's metadata ``custom_data`` (string -> string)."""
        self._written_by = ""
        self._scanned: dict[str, tuple[str, int]] | None = None
        self._span = (0, -1)
        self._expected: dict[str, int] = {}

    def __enter__(self) -> BagReader:
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            raise BagError(f"{self.path}: not a finalized bag: metadata.yaml is missing{recover_hint(self.path)}")
        for file in mcap_files(self.path):
            try:
                good = mcap_scan.check_data_crc(file)
            except (OSError, mcap_scan.McapFormatError):
                continue  # no usable footer: rosbags' error below says so
            if good is False:
                raise BagError(f"{file}: damaged: the data section's CRC does not match{recover_hint(self.path)}")
        try:
            self._reader = Rosbag2Reader(self.path)
            self._reader.open()
            meta = _metadata(self.path)
        except Exception as exc:  # rosbags raises several unrelated types
            self._reader = None
            reason = _one_line(exc)
            if not self._open_by_scan():
                raise BagError(f"{self.path}: cannot open bag: {reason}{recover_hint(self.path)}") from None
            self.fallback = f"rosbags cannot open it ({reason}); read chunk by chunk"
            return self
        self.custom_data = dict(meta.get("custom_data") or {})
        self._written_by = str(meta.get("ros_distro", ""))
        for c in self._reader.connections:
            self._expected[c.topic] = self._expected.get(c.topic, 0) + c.msgcount
        for topic, count in _summary_counts(self.path).items():
            self._expected[topic] = max(self._expected.get(topic, 0), count)
        return self

    def _open_by_scan(self) -> bool:
        """Index a bag by scanning its data section; False when that finds nothing trustworthy."""
        topics: dict[str, tuple[str, int]] = {}
        first, last = 1 << 64, -1
        for file in mcap_files(self.path):
            result = mcap_scan.ScanResult()
            try:
                for m in mcap_scan.scan(file, result):
                    typename, count = topics.get(m.topic, (m.typename, 0))
                    topics[m.topic] = (typename, count + 1)
                    first, last = min(first, m.log_time_ns), max(last, m.log_time_ns)
            except (OSError, mcap_scan.McapFormatError):
                return False
            if result.skipped or result.data_crc_ok is not True:
                return False  # only a CRC-checked, undamaged data section stands in for the index
        if not topics:
            return False
        try:
            meta = _metadata(self.path)
        except Exception:  # a damaged metadata.yaml: the time base is then unknown, taken as ROS time
            meta = {}
        self.custom_data = dict(meta.get("custom_data") or {}) if isinstance(meta, dict) else {}
        self._written_by = str(meta.get("ros_distro", "")) if isinstance(meta, dict) else ""
        self._scanned = topics
        self._span = (first, last)
        self._expected = {t: n for t, (_, n) in topics.items()}
        for topic, count in _summary_counts(self.path).items():
            self._expected[topic] = max(self._expected.get(topic, 0), count)
        return True

    @property
    def legacy_gps_stamps(self) -> bool:
        """True for a bag that spin_att wrote (with rosbags: ``ros_distro: rosbags``) without the
        time base record: its stamps and log times are GPS time (the 1980 epoch), as spin_att wrote
        them before; they are converted to ROS time on reading. A bag another recorder wrote
        (``ros2 bag record``: its distribution) is ROS time already."""
        return _legacy_gps_stamps(self.custom_data, self._written_by)

    @property
    def leap_seconds_source(self) -> str | None:
        """Where the bag's GPS - UTC came from (its time base record), None for a legacy bag."""
        if self.legacy_gps_stamps:
            return None
        return str(json.loads(self.custom_data[TIME_BASE_KEY]).get("leap_seconds_source", "")) or None

    def _to_ros(self, t_ns: int) -> int:
        return gps_to_ros_ns(t_ns) if self.legacy_gps_stamps else t_ns

    def _from_ros(self, t_ns: int | None) -> int | None:
        return ros_to_gps_ns(t_ns) if self.legacy_gps_stamps and t_ns is not None else t_ns

    def __exit__(self, *exc: object) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None
        self._scanned = None

    def _open(self) -> Rosbag2Reader | None:
        if self._reader is None and self._scanned is None:
            raise BagError(f"{self.path}: bag is not open (use `with BagReader(path) as reader:`)")
        return self._reader

    @property
    def topics(self) -> dict[str, tuple[str, int]]:
        """topic -> (typename, message count)."""
        reader = self._open()
        if reader is None:
            return dict(self._scanned or {})
        out: dict[str, tuple[str, int]] = {}
        for c in reader.connections:
            name, count = out.get(c.topic, (c.msgtype, 0))
            out[c.topic] = (name, count + c.msgcount)
        return out

    @property
    def expected_counts(self) -> dict[str, int]:
        """topic -> messages the bag says it holds (metadata.yaml or MCAP statistics, the larger)."""
        self._open()
        return dict(self._expected)

    @property
    def start_ns(self) -> int:
        """Log time of the first message, int ns of ROS time."""
        reader = self._open()
        return self._to_ros(int(reader.start_time) if reader is not None else self._span[0])

    @property
    def end_ns(self) -> int:
        """Log time of the last message, int ns of ROS time (rosbags' ``end_time`` is one past it)."""
        reader = self._open()
        return self._to_ros(int(reader.end_time) - 1 if reader is not None else self._span[1])

    def _stored(
        self, wanted: set[str], start: int | None, stop: int | None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, typename, stored log time, bytes) from rosbags or, in fallback, the chunk scan."""
        reader = self._open()
        if reader is not None:
            conns = [c for c in reader.connections if c.topic in wanted]
            for conn, t_ns, data in reader.messages(connections=conns, start=start, stop=stop):
                yield conn.topic, conn.msgtype, int(t_ns), bytes(data)
            return
        lo, hi = (start if start is not None else -1), (stop if stop is not None else 1 << 64)
        for file in mcap_files(self.path):
            for m in mcap_scan.scan(file, mcap_scan.ScanResult()):
                if m.topic in wanted and lo <= m.log_time_ns < hi:
                    yield m.topic, m.typename, m.log_time_ns, m.data

    def raw_messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """Yield (topic, typename, log_time_ns, cdr_bytes) in log-time order, times in ROS time.

        ``topics``: only these (None = all). ``start_ns`` <= log time < ``stop_ns`` (None = open).
        A legacy bag's header stamps and log times are converted from GPS time to ROS time here.

        Raises:
            BagError: the bag cannot be read (damaged chunk, CRC mismatch).
            BagIncomplete: after the last message, when fewer were read than the bag counts
                (whole time span only; not with ``allow_partial``, see ``missing``).
        """
        wanted = set(self.topics) if topics is None else set(topics) & set(self.topics)
        if not wanted:
            return
        whole = (start_ns is None or start_ns <= self.start_ns) and (stop_ns is None or stop_ns > self.end_ns)
        seen = dict.fromkeys(wanted, 0)
        legacy = self.legacy_gps_stamps
        try:
            for topic, typename, t_ns, raw in self._stored(wanted, self._from_ros(start_ns), self._from_ros(stop_ns)):
                seen[topic] += 1
                if not legacy:
                    yield topic, typename, t_ns, raw
                    continue
                if has_header(typename):
                    raw = cdr_restamp(raw, typename, gps_to_ros_ns(cdr_stamp_ns(raw, typename) or 0))
                yield topic, typename, gps_to_ros_ns(t_ns), raw
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{self.path}: cannot read bag: {_one_line(exc)}{recover_hint(self.path)}") from None
        if whole:
            missing = {t: (n, self._expected.get(t, 0)) for t, n in seen.items() if n < self._expected.get(t, 0)}
            if missing and not self.allow_partial:
                raise BagIncomplete(self.path, missing)
            self.missing.update(missing)

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, Any]]:
        """Yield (topic, typename, log_time_ns, typestore message); arguments as :meth:`raw_messages`."""
        for topic, typename, t_ns, data in self.raw_messages(topics, start_ns, stop_ns):
            yield topic, typename, t_ns, deserialize(data, typename)

def read_custom_data(bag: str | Path) -> dict[str, str]:
    """A bag's ``custom_data``: from its metadata.yaml, or for an .mcap file from the file's
    ``rosbag2`` metadata record ({} when there is none)."""
    return dict(_metadata(bag).get("custom_data") or {})


def _metadata(bag: str | Path) -> dict[str, Any]:
    """The bag's rosbag2 metadata (metadata.yaml, or an .mcap file's ``rosbag2`` record; {} if none)."""
    bag = Path(bag)
    if bag.is_file():
        with bag.open("rb") as stream:
            records = [dict(m.metadata) for m in make_reader(stream).iter_metadata() if m.name == "rosbag2"]
        text = records[-1].get("serialized_metadata", "") if records else ""
        body = yaml_safe.safe_load(text) if text else {}
    else:
        path = bag / "metadata.yaml"
        if not path.is_file():
            return {}
        body = yaml_safe.safe_load(path.read_text()).get("rosbag2_bagfile_information", {})
    return dict(body or {})


def rewrite_with_custom_data(bag: str | Path, items: dict[str, str], leap_seconds_source: str | None = None) -> None:
    """Set ``items`` in a finalized bag's ``custom_data``, in metadata.yaml and in the MCAP ``rosbag2``
    record alike; every message, chunk and index stays as it was, byte for byte.

    For data known only after the writer closed (``spin-att graph``'s run information, written
    once ``record`` exited); a writer that knows it before closing uses :meth:`BagWriter.set_custom_data`.
    ``leap_seconds_source`` replaces that of the time base record (default: kept). The .mcap
    file is copied with its ``rosbag2`` record replaced (:func:`mcap_scan.copy_with_metadata`:
    on the 60 s flight's graph output 0.10 CPU s, where decoding and re-encoding every message
    took 0.8-1.0 s), metadata.yaml written beside it, and the new bag replaces the old one.

    Raises:
        BagError: a legacy bag (GPS-time stamps), or a bag not laid out as :class:`BagWriter`
            writes it (one .mcap file ending in the ``rosbag2`` record); the bag is then unchanged.
    """
    bag = Path(bag)
    work = bag.with_name(f".{bag.name}.rewrite")
    tmp = work / bag.name
    if work.exists():
        raise BagError(f"{work}: exists (a previous rewrite was interrupted); remove it")
    files = mcap_files(bag)
    meta_path = bag / "metadata.yaml"
    if len(files) != 1 or not meta_path.is_file():
        raise BagError(f"{bag}: custom data not stored: not a finalized bag of one .mcap file")
    meta = yaml_safe.safe_load(meta_path.read_text())
    info = meta["rosbag2_bagfile_information"]
    custom = dict(info.get("custom_data") or {})
    if _legacy_gps_stamps(custom, str(info.get("ros_distro", ""))):
        raise BagError(f"{bag}: a bag with GPS-time stamps is not rewritten; reprocess it instead")
    if not leap_seconds_source and TIME_BASE_KEY in custom:
        leap_seconds_source = json.loads(custom[TIME_BASE_KEY]).get("leap_seconds_source")
    start_ns = int(info["starting_time"]["nanoseconds_since_epoch"]) if info.get("message_count") else None
    custom.update(items)
    custom[TIME_BASE_KEY] = _time_base_record(start_ns, leap_seconds_source or leap_second_table().source)
    info["custom_data"] = custom
    work.mkdir()
    try:
        tmp.mkdir()
        # the rosbag2 record holds the metadata without its top-level key, as rosbags writes it
        mcap_scan.copy_with_metadata(files[0], tmp / files[0].name, "rosbag2",
                                     {"serialized_metadata": _yaml_text(info).strip()})
        (tmp / "metadata.yaml").write_text(_yaml_text(meta))
    except BaseException as exc:  # a full disk, another layout, Ctrl-C: the bag stays as it was
        shutil.rmtree(work, ignore_errors=True)
        if isinstance(exc, (OSError, mcap_scan.McapFormatError)):
            raise BagError(f"{bag}: custom data not stored ({_one_line(exc)}); the bag itself is unchanged") from None
        raise
    old = bag.with_name(f".{bag.name}.old")
    bag.rename(old)
    tmp.rename(bag)
    work.rmdir()
    for file in old.iterdir():
        file.unlink()
    old.rmdir()


def _yaml_text(data: dict[str, Any]) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)


def _summary_counts(path: Path) -> dict[str, int]:
    """topic -> message count from the MCAP summary statistics of the bag's files ({} where unreadable)."""
    out: dict[str, int] = {}
    for file in mcap_files(path):
        try:
            with file.open("rb") as stream:
                channels, counts, _ = mcap_scan.read_summary(stream, file.stat().st_size)
        except OSError:
            continue
        for cid, count in (counts or {}).items():
            topic = channels.get(cid, ("", ""))[0]
            if topic:
                out[topic] = out.get(topic, 0) + count
    return out


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def mcap_files(path: str | Path) -> list[Path]:
    """The .mcap files of a bag directory (sorted), or ``[path]`` for an .mcap file."""
    path = Path(path)
    if path.is_dir():
        return sorted(path.glob("*.mcap"))
    return [path] if path.suffix == ".mcap" and path.is_file() else []


def recover_hint(path: Path) -> str:
    if not mcap_files(path):
        return ""
    return f" (damaged, unfinished or killed? `spin-att recover {path}` rewrites every readable chunk)"


def recover_bag(src: str | Path, dst: str | Path, compress: bool = True) -> tuple[dict[str, int], list[str]]:
    """Rewrite every readable message of a damaged MCAP bag into a new valid bag at ``dst``.

    ``src`` is a bag directory (metadata.yaml may be missing, as after a killed writer) or an
    .mcap file. Each file is walked record by record (:func:`mcap_scan.scan`): a chunk that does
    not decode (zstd error, bad length, CRC mismatch, truncated header) is skipped and the walk
    goes on, so everything else is kept. Messages keep their topics, types, log times and bytes.

    Returns:
        (messages written per topic, one line per skipped part: byte range, log times, topics, why).

    Raises:
        BagError: ``src`` has no .mcap file, or none of its files is an MCAP file.
    """
    files = mcap_files(src)
    if not files:
        raise BagError(f"{src}: no .mcap file to recover")
    notes: list[str] = []
    unknown: dict[str, int] = {}
    with BagWriter(dst, compress=compress) as writer:
        for file in files:
            result = mcap_scan.ScanResult()
            try:
                for m in mcap_scan.scan(file, result):
                    if m.typename not in typestore().types:
                        key = f"{m.topic} ({m.typename or 'no schema'})"
                        unknown[key] = unknown.get(key, 0) + 1
                        continue
                    writer.write_raw(m.topic, m.typename, m.data, m.log_time_ns)
            except mcap_scan.McapFormatError as exc:
                notes.append(str(exc))
            notes += [s.describe(file) for s in result.skipped]
    notes += [f"{topic}: {n} messages of an unknown type skipped" for topic, n in sorted(unknown.items())]
    if not writer.counts:
        shutil.rmtree(dst, ignore_errors=True)
        raise BagError(f"{src}: no readable message: " + ("; ".join(notes) or "the files hold none"))
    return dict(writer.counts), notes


def check_bag(path: str | Path) -> tuple[list[str], list[str]]:
    """Validate a bag completely (``spin-att info --check``); returns (problems, notes).

    Problems: a file that is not MCAP, any part of a file that does not decode (chunk CRC,
    zstd, framing), a data or summary CRC mismatch, per-topic counts that differ between what
    the files hold, their MCAP summary statistics and metadata.yaml, a message whose bytes do
    not decode as its type. Notes: what could not be checked (a writer that computed no CRC).
    """
    path = Path(path)
    problems: list[str] = []
    notes: list[str] = []
    files = mcap_files(path)
    if not files:
        return [f"{path}: no .mcap file"], notes
    read: dict[str, int] = {}
    summary: dict[str, int] = {}
    undecodable: dict[str, int] = {}
    for file in files:
        result = mcap_scan.ScanResult()
        try:
            for m in mcap_scan.scan(file, result):
                read[m.topic] = read.get(m.topic, 0) + 1
                try:
                    deserialize(m.data, m.typename)
                except Exception:  # any decoder failure is the finding
                    undecodable[m.topic] = undecodable.get(m.topic, 0) + 1
        except mcap_scan.McapFormatError as exc:
            problems.append(str(exc))
            continue
        problems += [s.describe(file) for s in result.skipped]
        if result.data_crc is None:
            problems.append(f"{file}: no DataEnd record (unfinished or truncated file)")
        elif result.data_crc_ok is False:
            problems.append(f"{file}: data section CRC mismatch")
        elif result.data_crc_ok is None:
            notes.append(f"{file}: no data CRC (written without one): damage outside chunks is not detectable")
        if result.chunks > result.chunks_with_crc:
            notes.append(f"{file}: {result.chunks - result.chunks_with_crc} of {result.chunks} chunks carry no CRC")
        if result.summary_counts is None:
            problems.append(f"{file}: no readable summary section")
        else:
            if result.summary_crc_ok is False:
                problems.append(f"{file}: summary CRC mismatch")
            for cid, count in result.summary_counts.items():
                topic = result.channels.get(cid, (f"channel {cid}", ""))[0]
                summary[topic] = summary.get(topic, 0) + count
    problems += [f"{t}: {n} messages do not decode" for t, n in sorted(undecodable.items())]
    if files and summary:
        problems += [f"{t}: {read.get(t, 0)} messages readable, the MCAP summary counts {n}"
                     for t, n in sorted(summary.items()) if read.get(t, 0) != n]
    if path.is_dir():
        try:
            meta = yaml_safe.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
            counted = {e["topic_metadata"]["name"]: int(e["message_count"]) for e in meta["topics_with_message_count"]}
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            problems.append(f"{path}/metadata.yaml: unreadable: {_one_line(exc)}")
        else:
            problems += [f"{t}: {read.get(t, 0)} messages readable, metadata.yaml counts {n}"
                         for t, n in sorted(counted.items()) if read.get(t, 0) != n]
            problems += [f"{t}: {n} messages in the files, not in metadata.yaml"
                         for t, n in sorted(read.items()) if t not in counted]
    return problems, notes
