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
"""
from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from io import BytesIO
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string

from spin_att_nodes.io.gpstime import (
    ROS_TIME_BASE,
    TIME_BASE_KEY,
    gps_minus_utc_s,
    gps_to_ros_ns,
    leap_second_table,
    ros_to_gps_ns,
)
from spin_att_nodes.io.typestore import cdr_restamp, cdr_stamp_ns, deserialize, has_header, serialize, typestore


class BagError(RuntimeError):
    """A bag could not be read or written; the message names the path and the problem."""


class _Rosbag2McapWriter(McapWriter):
    """rosbags' MCAP storage, with each channel's ``topic_type_hash`` as rosbag2's plugin writes it."""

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


class _Writer(Writer):
    STORAGE_PLUGINS = {StoragePlugin.MCAP: _Rosbag2McapWriter}


class BagWriter:
    """Write a rosbag2 MCAP bag. Use as a context manager so it is always finalized.

    Log times are ROS time. On close the time base record (:data:`TIME_BASE_KEY`) goes into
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
        """Finalize the bag (writes the MCAP summary and metadata.yaml). Idempotent."""
        if self._writer is not None:
            start_gps_ns = ros_to_gps_ns(self._writer.min_timestamp) if any(self.counts.values()) else None
            self._writer.set_custom_data(TIME_BASE_KEY, json.dumps({
                "stamps": ROS_TIME_BASE,
                "gps_minus_utc_s": gps_minus_utc_s(start_gps_ns) if start_gps_ns is not None else None,
                "leap_seconds_source": self.leap_seconds_source,
            }, sort_keys=True))
            self._writer.close()
            self._writer = None  # type: ignore[assignment]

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
        """Write one already-serialized CDR message."""
        self._writer.write(self._connection(topic, typename), int(log_time_ns), data)
        self.counts[topic] += 1


class BagReader:
    """Stream messages from a rosbag2 bag in log-time order without loading it whole."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._reader: AnyReader | None = None
        self.custom_data: dict[str, str] = {}
        """The bag's metadata ``custom_data`` (string -> string)."""
        self._written_by = ""

    def __enter__(self) -> BagReader:
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            raise BagError(f"{self.path}: not a finalized bag: metadata.yaml is missing{_recover_hint(self.path)}")
        try:
            self._reader = AnyReader([self.path], default_typestore=typestore())
            if self.path.is_dir() and not self._reader.is2:
                # AnyReader takes any path ending in ".bag" for a ROS 1 bag; a rosbag2 bag is a directory.
                self._reader.is2, self._reader.readers = True, [Rosbag2Reader(self.path)]
            self._reader.open()
            meta = _metadata(self.path)
            self.custom_data = dict(meta.get("custom_data") or {})
            self._written_by = str(meta.get("ros_distro", ""))
        except Exception as exc:  # rosbags raises several unrelated types
            raise BagError(f"{self.path}: cannot open bag: {_one_line(exc)}{_recover_hint(self.path)}") from None
        return self

    @property
    def legacy_gps_stamps(self) -> bool:
        """True for a bag that spin_att wrote (with rosbags: ``ros_distro: rosbags``) without the
        time base record: its stamps and log times are GPS time (the 1980 epoch), as spin_att wrote
        them before; they are converted to ROS time on reading. A bag another recorder wrote
        (``ros2 bag record``: its distribution) is ROS time already."""
        return TIME_BASE_KEY not in self.custom_data and self._written_by == "rosbags"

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

    def _open(self) -> AnyReader:
        if self._reader is None:
            raise BagError(f"{self.path}: bag is not open (use `with BagReader(path) as reader:`)")
        return self._reader

    @property
    def topics(self) -> dict[str, tuple[str, int]]:
        """topic -> (typename, message count)."""
        out: dict[str, tuple[str, int]] = {}
        for c in self._open().connections:
            name, count = out.get(c.topic, (c.msgtype, 0))
            out[c.topic] = (name, count + c.msgcount)
        return out

    @property
    def start_ns(self) -> int:
        """Log time of the first message, int ns of ROS time."""
        return self._to_ros(int(self._open().start_time))

    @property
    def end_ns(self) -> int:
        """Log time of the last message, int ns of ROS time (rosbags' ``end_time`` is one past it)."""
        return self._to_ros(int(self._open().end_time) - 1)

    def raw_messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """Yield (topic, typename, log_time_ns, cdr_bytes) in log-time order, times in ROS time.

        ``topics``: only these (None = all). ``start_ns`` <= log time < ``stop_ns`` (None = open).
        A legacy bag's header stamps and log times are converted from GPS time to ROS time here.
        """
        reader = self._open()
        wanted = None if topics is None else set(topics)
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        legacy = self.legacy_gps_stamps
        try:
            for conn, t_ns, data in reader.messages(connections=conns, start=self._from_ros(start_ns),
                                                    stop=self._from_ros(stop_ns)):
                if not legacy:
                    yield conn.topic, conn.msgtype, int(t_ns), bytes(data)
                    continue
                raw = bytes(data)
                if has_header(conn.msgtype):
                    raw = cdr_restamp(raw, conn.msgtype, gps_to_ros_ns(cdr_stamp_ns(raw, conn.msgtype) or 0))
                yield conn.topic, conn.msgtype, gps_to_ros_ns(int(t_ns)), raw
        except Exception as exc:
            raise BagError(f"{self.path}: cannot read bag: {_one_line(exc)}{_recover_hint(self.path)}") from None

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
        body = yaml.safe_load(text) if text else {}
    else:
        path = bag / "metadata.yaml"
        if not path.is_file():
            return {}
        body = yaml.safe_load(path.read_text()).get("rosbag2_bagfile_information", {})
    return dict(body or {})


def rewrite_with_custom_data(bag: str | Path, items: dict[str, str], leap_seconds_source: str | None = None) -> None:
    """Set ``items`` in a finalized bag's ``custom_data``, in metadata.yaml and in the MCAP ``rosbag2``
    record alike: the bag is copied (same topics, types, bytes and log times) and replaced.

    For data known only after the writer closed (``spin-att graph``'s run information, written
    once ``record`` exited); a writer that knows it before closing uses :meth:`BagWriter.set_custom_data`.
    ``leap_seconds_source`` replaces that of the time base record (default: kept).
    """
    bag = Path(bag)
    work = bag.with_name(f".{bag.name}.rewrite")
    tmp = work / bag.name  # the .mcap file keeps the bag's name
    if work.exists():
        raise BagError(f"{work}: exists (a previous rewrite was interrupted); remove it")
    with BagReader(bag) as reader:
        if reader.legacy_gps_stamps:
            raise BagError(f"{bag}: a bag with GPS-time stamps is not rewritten; reprocess it instead")
    work.mkdir()
    with BagReader(bag) as reader, BagWriter(tmp) as writer:
        for key, value in {**reader.custom_data, **items}.items():
            writer.set_custom_data(key, value)
        writer.leap_seconds_source = leap_seconds_source or reader.leap_seconds_source or writer.leap_seconds_source
        for topic, typename, t_ns, data in reader.raw_messages():
            writer.write_raw(topic, typename, data, t_ns)
    old = bag.with_name(f".{bag.name}.old")
    bag.rename(old)
    tmp.rename(bag)
    work.rmdir()
    for file in old.iterdir():
        file.unlink()
    old.rmdir()


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def mcap_files(path: str | Path) -> list[Path]:
    """The .mcap files of a bag directory (sorted), or ``[path]`` for an .mcap file."""
    path = Path(path)
    if path.is_dir():
        return sorted(path.glob("*.mcap"))
    return [path] if path.suffix == ".mcap" and path.is_file() else []


def _recover_hint(path: Path) -> str:
    if not mcap_files(path):
        return ""
    return f" (an unfinished or killed recording? `spin-att recover {path}` rewrites its complete chunks)"


def recover_bag(src: str | Path, dst: str | Path, compress: bool = True) -> tuple[dict[str, int], list[str]]:
    """Rewrite every complete message of a damaged MCAP bag into a new valid bag at ``dst``.

    ``src`` is a bag directory (metadata.yaml may be missing, as after a killed writer) or an
    .mcap file. The MCAP files are read as a stream, so everything up to the last complete chunk
    is kept; the unreadable tail is reported. Messages keep their topics, types, log times and
    bytes.

    Returns:
        (messages written per topic, one note per file whose tail could not be read).

    Raises:
        BagError: ``src`` has no .mcap file, or a message type is unknown to the typestore.
    """
    files = mcap_files(src)
    if not files:
        raise BagError(f"{src}: no .mcap file to recover")
    notes: list[str] = []
    with BagWriter(dst, compress=compress) as writer:
        for file in files:
            with file.open("rb") as stream:
                try:
                    for schema, channel, message in NonSeekingReader(stream).iter_messages(log_time_order=False):
                        typename = schema.name if schema is not None else ""
                        if typename not in typestore().types:
                            raise BagError(f"{file}: topic {channel.topic}: unknown message type {typename!r}")
                        writer.write_raw(channel.topic, typename, message.data, message.log_time)
                except (McapError, EOFError) as exc:
                    notes.append(f"{file}: unreadable from byte {stream.tell()} on: {_one_line(exc)}")
    return dict(writer.counts), notes
