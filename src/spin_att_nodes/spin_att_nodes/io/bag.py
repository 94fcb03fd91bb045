"""Streaming rosbag2 MCAP bag I/O (metadata.yaml version 9, zstd chunk compression) with rosbags.

Messages are typestore instances (:mod:`spin_att_nodes.io.typestore`); times are int ns.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.interfaces import ConnectionExtRosbag2  # noqa: F401  (re-exported type for users)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.highlevel import AnyReader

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

    def __enter__(self) -> "BagWriter":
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

    def __enter__(self) -> "BagReader":
        try:
            self._reader = AnyReader([self.path], default_typestore=typestore())
            self._reader.open()
        except Exception as exc:  # rosbags raises several unrelated types
            raise BagError(f"{self.path}: cannot open bag: {exc}") from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._reader is not None:
            self._reader.close()

    @property
    def topics(self) -> dict[str, tuple[str, int]]:
        """topic -> (typename, message count)."""
        assert self._reader is not None
        out: dict[str, tuple[str, int]] = {}
        for c in self._reader.connections:
            name, count = out.get(c.topic, (c.msgtype, 0))
            out[c.topic] = (name, count + c.msgcount)
        return out

    @property
    def start_ns(self) -> int:
        assert self._reader is not None
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        assert self._reader is not None
        return int(self._reader.end_time)

    def raw_messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """Yield (topic, typename, log_time_ns, cdr_bytes) in log-time order.

        ``topics``: only these (None = all). ``start_ns`` <= log time < ``stop_ns`` (None = open).
        """
        assert self._reader is not None
        wanted = None if topics is None else set(topics)
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        try:
            for conn, t_ns, data in self._reader.messages(connections=conns, start=start_ns, stop=stop_ns):
                yield conn.topic, conn.msgtype, int(t_ns), bytes(data)
        except Exception as exc:
            raise BagError(f"{self.path}: cannot read bag: {exc}") from None

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, Any]]:
        """Yield (topic, typename, log_time_ns, typestore message); arguments as :meth:`raw_messages`."""
        for topic, typename, t_ns, data in self.raw_messages(topics, start_ns, stop_ns):
            yield topic, typename, t_ns, deserialize(data, typename)
