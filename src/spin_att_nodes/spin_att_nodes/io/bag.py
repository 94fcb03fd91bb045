"""Streaming rosbag2 MCAP bag I/O (metadata.yaml version 9, zstd chunk compression) with rosbags.

Messages are typestore instances (:mod:`spin_att_nodes.io.typestore`); times are int ns.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from spin_att_nodes.io.typestore import deserialize, serialize, typestore


class BagError(RuntimeError):
    """A bag could not be read or written; the message names the path and the problem."""


class BagWriter:
    """Write a rosbag2 MCAP bag. Use as a context manager so it is always finalized."""

    def __init__(self, path: str | Path, compress: bool = True) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: output bag already exists")
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Finalize the bag (writes the MCAP summary and metadata.yaml). Idempotent."""
        if self._writer is not None:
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

    def __enter__(self) -> BagReader:
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            raise BagError(f"{self.path}: not a finalized bag: metadata.yaml is missing{_recover_hint(self.path)}")
        try:
            self._reader = AnyReader([self.path], default_typestore=typestore())
            if self.path.is_dir() and not self._reader.is2:
                # AnyReader takes any path ending in ".bag" for a ROS 1 bag; a rosbag2 bag is a directory.
                self._reader.is2, self._reader.readers = True, [Rosbag2Reader(self.path)]
            self._reader.open()
        except Exception as exc:  # rosbags raises several unrelated types
            raise BagError(f"{self.path}: cannot open bag: {_one_line(exc)}{_recover_hint(self.path)}") from None
        return self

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
        """Log time of the first message, int ns."""
        return int(self._open().start_time)

    @property
    def end_ns(self) -> int:
        """Log time of the last message, int ns (rosbags' ``end_time`` is one past it)."""
        return int(self._open().end_time) - 1

    def raw_messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """Yield (topic, typename, log_time_ns, cdr_bytes) in log-time order.

        ``topics``: only these (None = all). ``start_ns`` <= log time < ``stop_ns`` (None = open).
        """
        reader = self._open()
        wanted = None if topics is None else set(topics)
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        try:
            for conn, t_ns, data in reader.messages(connections=conns, start=start_ns, stop=stop_ns):
                yield conn.topic, conn.msgtype, int(t_ns), bytes(data)
        except Exception as exc:
            raise BagError(f"{self.path}: cannot read bag: {_one_line(exc)}{_recover_hint(self.path)}") from None

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, Any]]:
        """Yield (topic, typename, log_time_ns, typestore message); arguments as :meth:`raw_messages`."""
        for topic, typename, t_ns, data in self.raw_messages(topics, start_ns, stop_ns):
            yield topic, typename, t_ns, deserialize(data, typename)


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
