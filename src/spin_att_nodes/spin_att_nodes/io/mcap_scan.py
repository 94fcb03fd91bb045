"""Record-level MCAP reading and sealing: CRCs, damaged files, salvage.

The MCAP format (https://mcap.dev/spec) frames every record as ``opcode u8, length u64, body``.
A chunk (opcode 0x06) holds schema, channel and message records, zstd-compressed, with the CRC-32
of the uncompressed records; the DataEnd record (0x0F) holds the CRC-32 of every byte before it;
the footer (0x02) the CRC-32 of the summary section. rosbags writes all three as 0 ("not
computed"): :func:`seal_crcs` fills in the data and summary CRCs of a finished file, and
:class:`spin_att_nodes.io.bag.BagWriter` writes each chunk's CRC as it closes it.

:func:`scan` walks a file record by record, without trusting its summary or its index: every
chunk is decompressed and CRC-checked on its own, a damaged chunk is skipped (and reported with
its time range and topics) and the walk goes on at the next record; a damaged record length is
passed by searching for the next chunk. This is what ``spin-att recover`` and ``spin-att info
--check`` use, and what the bag reader falls back to when the summary cannot be read.
"""
from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import zstandard

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_STATISTICS, OP_DATA_END = 0x07, 0x0B, 0x0F
FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
"""The footer record: opcode, length, summary_start, summary_offset_start, summary_crc."""
DATA_END_SIZE = 1 + 8 + 4
CHUNK_CRC_OFFSET = 1 + 8 + 8 + 8 + 8
"""Offset of a chunk record's uncompressed_crc from the record's start."""
MAX_CHUNK_UNCOMPRESSED = 1 << 31
"""A chunk header claiming more than this is damaged (rosbags closes chunks at 1 MiB)."""


class McapFormatError(ValueError):
    """A record cannot be decoded; the message says which and why."""


@dataclass
class Skipped:
    """A part of the file that could not be read: byte range, time range and topics where known."""

    start_byte: int
    end_byte: int
    reason: str
    start_ns: int | None = None
    end_ns: int | None = None
    topics: set[str] = field(default_factory=set)

    def describe(self, path: Path) -> str:
        """One line: where, what and why."""
        span = (f", log times {self.start_ns} to {self.end_ns} ns" if self.start_ns is not None else "")
        topics = f", topics {', '.join(sorted(self.topics))}" if self.topics else ""
        return f"{path}: bytes {self.start_byte}-{self.end_byte} skipped{span}{topics}: {self.reason}"


@dataclass
class ScanResult:
    """What :func:`scan` found besides the messages."""

    skipped: list[Skipped] = field(default_factory=list)
    chunks: int = 0
    chunks_with_crc: int = 0
    data_crc: int | None = None
    """The DataEnd record's CRC field (None: no DataEnd reached)."""
    data_crc_ok: bool | None = None
    """Whether it matches (None: not computed by the writer, or no DataEnd)."""
    summary_counts: dict[int, int] | None = None
    """Statistics' per-channel message counts (None: no readable summary)."""
    summary_crc_ok: bool | None = None
    channels: dict[int, tuple[str, str]] = field(default_factory=dict)
    """channel id -> (topic, schema name)."""


@dataclass(frozen=True)
class ScannedMessage:
    """One message found by :func:`scan`."""

    topic: str
    typename: str
    log_time_ns: int
    data: bytes


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    if pos + 4 + n > len(buf):
        raise McapFormatError("string runs past its record")
    return bytes(buf[pos + 4 : pos + 4 + n]).decode("utf-8"), pos + 4 + n


def _records(buf: memoryview) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body) of the records packed in ``buf`` (a chunk's content)."""
    pos = 0
    while pos < len(buf):
        if pos + 9 > len(buf):
            raise McapFormatError("truncated record header")
        op = buf[pos]
        (n,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + n > len(buf):
            raise McapFormatError(f"record 0x{op:02x} of {n} bytes runs past its chunk")
        yield op, buf[pos + 9 : pos + 9 + n]
        pos += 9 + n


class _Walker:
    """Reads a stream record by record, keeping the running CRC of the data section."""

    def __init__(self, stream: BinaryIO, size: int) -> None:
        self.stream = stream
        self.size = size
        self.pos = 0
        self.crc = 0

    def read(self, n: int) -> bytes:
        data = self.stream.read(n)
        if len(data) != n:
            raise EOFError(f"truncated at byte {self.pos + len(data)}")
        self.crc = zlib.crc32(data, self.crc)
        self.pos += n
        return data

    def seek(self, pos: int) -> None:
        """Jump (resynchronisation): the running CRC no longer means anything."""
        self.stream.seek(pos)
        self.pos = pos
        self.crc = -1

    def find_chunk(self, start: int) -> int | None:
        """The next offset >= ``start`` that plausibly starts a chunk record, else None."""
        self.stream.seek(start)
        window = self.stream.read(self.size - start)
        pos = 0
        while True:
            pos = window.find(b"\x06", pos)
            if pos < 0 or start + pos + 9 + 40 > self.size:
                return None
            (n,) = struct.unpack_from("<Q", window, pos + 1)
            head = window[pos + 9 : pos + 9 + 40]
            if len(head) == 40 and start + pos + 9 + n <= self.size:
                _, _, usize, _, clen = struct.unpack_from("<QQQII", head)
                if usize <= MAX_CHUNK_UNCOMPRESSED and head[32 : 32 + clen] in (b"zstd", b"") and clen in (0, 4):
                    return start + pos
            pos += 1


def _decode_chunk(body: bytes) -> tuple[int, int, int, memoryview]:
    """(start_ns, end_ns, crc field, uncompressed records) of a chunk; raises on any damage."""
    if len(body) < 40:
        raise McapFormatError("chunk header truncated")
    start_ns, end_ns, usize, crc = struct.unpack_from("<QQQI", body)
    view = memoryview(body)
    compression, pos = _string(view, 28)
    (clen,) = struct.unpack_from("<Q", body, pos)
    data = view[pos + 8 : pos + 8 + clen]
    if len(data) != clen:
        raise McapFormatError("chunk data truncated")
    if usize > MAX_CHUNK_UNCOMPRESSED:
        raise McapFormatError(f"chunk claims {usize} uncompressed bytes")
    if compression == "zstd":
        try:
            raw = zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=usize)
        except zstandard.ZstdError as exc:
            raise McapFormatError(f"zstd: {exc}") from None
    elif compression == "":
        raw = bytes(data)
    else:
        raise McapFormatError(f"unsupported chunk compression {compression!r}")
    if len(raw) != usize:
        raise McapFormatError(f"chunk holds {len(raw)} bytes, its header says {usize}")
    if crc and zlib.crc32(raw) != crc:
        raise McapFormatError("chunk CRC mismatch")
    return start_ns, end_ns, crc, memoryview(raw)


def read_summary(stream: BinaryIO, size: int) -> tuple[dict[int, tuple[str, str]], dict[int, int] | None, bool | None]:
    """Channels, per-channel counts and summary CRC validity from the summary section.

    Returns ``({}, None, None)`` when the file has no readable footer or summary.
    """
    try:
        summary_start, summary_crc = _footer(stream, size)
        footer_start = size - len(MAGIC) - FOOTER_SIZE
        stream.seek(summary_start)
        summary = stream.read(footer_start - summary_start)
        crc_ok = None
        if summary_crc:
            crc_ok = _crc_of(stream, summary_start, footer_start + 1 + 8 + 16) == summary_crc
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
        counts: dict[int, int] | None = None
        for op, body in _records(memoryview(summary)):
            if op == OP_SCHEMA:
                (sid,) = struct.unpack_from("<H", body)
                schemas[sid] = _string(body, 2)[0]
            elif op == OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", body)
                channels[cid] = (_string(body, 4)[0], schemas.get(sid, ""))
            elif op == OP_STATISTICS:
                pos = 8 + 2 + 4 * 4 + 16
                (n,) = struct.unpack_from("<I", body, pos)
                counts = {}
                for off in range(pos + 4, pos + 4 + n, 10):
                    cid, count = struct.unpack_from("<HQ", body, off)
                    counts[cid] = count
        return channels, counts, crc_ok
    except (McapFormatError, struct.error, UnicodeDecodeError):
        return {}, None, None


def scan(path: str | Path, result: ScanResult) -> Iterator[ScannedMessage]:
    """Walk one MCAP file record by record, yielding every readable message; fills ``result``.

    Messages come in file order (each chunk's in its stored order: log-time order, as rosbags
    writes them). Nothing is trusted but each record's own framing and CRCs: a damaged chunk is
    skipped and listed in ``result.skipped``, a damaged record length is passed by searching
    for the next chunk.

    Raises:
        McapFormatError: the file does not start with the MCAP magic (too short, or another format).
    """
    path = Path(path)
    size = path.stat().st_size
    with path.open("rb") as stream:
        channels, result.summary_counts, result.summary_crc_ok = read_summary(stream, size)
        result.channels = dict(channels)
        stream.seek(0)
        walker = _Walker(stream, size)
        try:
            magic = walker.read(len(MAGIC))
        except EOFError:
            magic = b""
        if magic != MAGIC:
            raise McapFormatError(f"{path}: not an MCAP file ({size} bytes, no MCAP magic at the start)")
        schemas: dict[int, str] = {}
        messages: list[ScannedMessage] = []

        def take(op: int, body: memoryview) -> None:
            if op == OP_SCHEMA:
                (sid,) = struct.unpack_from("<H", body)
                schemas[sid] = _string(body, 2)[0]
            elif op == OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", body)
                result.channels[cid] = (_string(body, 4)[0], schemas.get(sid, result.channels.get(cid, ("", ""))[1]))
            elif op == OP_MESSAGE:
                cid, _, log_time = struct.unpack_from("<HIQ", body)
                topic, typename = result.channels.get(cid, ("", ""))
                if not topic:
                    raise McapFormatError(f"message on unknown channel {cid}")
                messages.append(ScannedMessage(topic, typename, log_time, bytes(body[22:])))

        while walker.pos < size:
            start, crc_before = walker.pos, walker.crc
            try:
                head = walker.read(9)
                op = head[0]
                (n,) = struct.unpack_from("<Q", head, 1)
                if n > size - walker.pos:
                    raise McapFormatError(f"record 0x{op:02x} claims {n} bytes, past the end of the file")
                if op == OP_DATA_END:
                    body = walker.read(n)
                    result.data_crc = struct.unpack_from("<I", body)[0] if n >= 4 else 0
                    if result.data_crc and crc_before != -1:
                        result.data_crc_ok = crc_before == result.data_crc
                    break
                body = walker.read(n)
            except (EOFError, McapFormatError, struct.error) as exc:
                resume = walker.find_chunk(start + 1)
                result.skipped.append(Skipped(start, resume if resume is not None else size, str(exc)))
                if resume is None:
                    break
                walker.seek(resume)
                continue
            if op == OP_CHUNK:
                result.chunks += 1
                try:
                    _, _, crc, records = _decode_chunk(body)
                    result.chunks_with_crc += bool(crc)
                    bad: list[str] = []
                    lost: set[str] = set()
                    for rop, rbody in _records(records):  # decode the whole chunk before handing anything out
                        if rop == OP_MESSAGE:
                            cid, _, log_time = struct.unpack_from("<HIQ", rbody)
                            if cid not in result.channels:
                                lost.add(f"channel {cid}")
                                continue
                            topic, typename = result.channels[cid]
                            messages.append(ScannedMessage(topic, typename, log_time, bytes(rbody[22:])))
                        else:
                            try:  # a damaged schema or channel record costs only itself
                                take(rop, rbody)
                            except (McapFormatError, struct.error, UnicodeDecodeError) as exc:
                                bad.append(f"record 0x{rop:02x}: {exc}")
                    if bad or lost:
                        t0, t1 = struct.unpack_from("<QQ", body)
                        what = bad + ([f"messages on unknown {', '.join(sorted(lost))} left out"] if lost else [])
                        result.skipped.append(Skipped(start, walker.pos, "; ".join(what), t0, t1, lost))
                except (McapFormatError, struct.error, UnicodeDecodeError) as exc:
                    messages.clear()
                    t0, t1 = struct.unpack_from("<QQ", body) if len(body) >= 16 else (None, None)
                    result.skipped.append(Skipped(start, walker.pos, str(exc), t0, t1))
            elif op == OP_MESSAGE_INDEX and result.skipped and result.skipped[-1].end_byte == start:
                try:  # the index after a skipped chunk says which topic lost messages
                    (cid,) = struct.unpack_from("<H", body)
                    topic = result.channels.get(cid, (f"channel {cid}", ""))[0]
                    result.skipped[-1].topics.add(topic)
                    result.skipped[-1].end_byte = walker.pos
                except struct.error:
                    pass
            else:
                try:
                    take(op, memoryview(body))
                except (McapFormatError, struct.error, UnicodeDecodeError) as exc:
                    result.skipped.append(Skipped(start, walker.pos, f"record 0x{op:02x}: {exc}"))
            yield from messages
            messages.clear()


def _footer(stream: BinaryIO, size: int) -> tuple[int, int]:
    """(summary_start, summary_crc) from the footer; raises McapFormatError without one."""
    if size < 2 * len(MAGIC) + FOOTER_SIZE + DATA_END_SIZE:
        raise McapFormatError(f"{size} bytes: too short for an MCAP file")
    stream.seek(size - len(MAGIC) - FOOTER_SIZE)
    footer = stream.read(FOOTER_SIZE + len(MAGIC))
    if footer[-len(MAGIC):] != MAGIC or footer[0] != OP_FOOTER:
        raise McapFormatError("no MCAP footer at the end (unfinished or truncated file)")
    summary_start, _, summary_crc = struct.unpack_from("<QQI", footer, 9)
    if not len(MAGIC) + DATA_END_SIZE <= summary_start <= size - len(MAGIC) - FOOTER_SIZE:
        raise McapFormatError(f"footer points the summary at byte {summary_start}, outside the file")
    return summary_start, summary_crc


def _crc_of(stream: BinaryIO, start: int, stop: int, crc: int = 0) -> int:
    stream.seek(start)
    left = stop - start
    while left > 0:
        block = stream.read(min(left, 1 << 22))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return crc


def check_data_crc(path: str | Path) -> bool | None:
    """Whether the data section's CRC matches (None: the writer computed none).

    Raises:
        McapFormatError: no footer, or no DataEnd record where the footer says.
    """
    path = Path(path)
    size = path.stat().st_size
    with path.open("rb") as stream:
        summary_start, _ = _footer(stream, size)
        data_end = summary_start - DATA_END_SIZE
        stream.seek(data_end)
        record = stream.read(DATA_END_SIZE)
        if record[0] != OP_DATA_END:
            raise McapFormatError(f"no DataEnd record at byte {data_end}")
        (expected,) = struct.unpack_from("<I", record, 9)
        if not expected:
            return None
        return _crc_of(stream, 0, data_end) == expected


def seal_crcs(path: str | Path) -> None:
    """Fill in the DataEnd (data section) and footer (summary) CRCs of a finished MCAP file.

    rosbags writes both as 0. The data section is everything before the DataEnd record, which
    sits just before the summary; the summary CRC covers the summary section and the footer up
    to the CRC field (MCAP spec).
    """
    path = Path(path)
    size = path.stat().st_size
    with path.open("r+b") as stream:
        summary_start, _ = _footer(stream, size)
        data_end = summary_start - DATA_END_SIZE
        crc = _crc_of(stream, 0, data_end)
        stream.seek(data_end)
        if stream.read(9)[0] != OP_DATA_END:
            raise McapFormatError(f"{path}: no DataEnd record before the summary")
        stream.write(struct.pack("<I", crc))
        footer_start = size - len(MAGIC) - FOOTER_SIZE
        summary_crc = _crc_of(stream, summary_start, footer_start + 1 + 8 + 16)
        stream.seek(footer_start + 1 + 8 + 16)
        stream.write(struct.pack("<I", summary_crc))


OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET = 0x0C, 0x0D, 0x0E


def _mcap_string(text: str) -> bytes:
    raw = text.encode("utf-8")
    return struct.pack("<I", len(raw)) + raw


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def copy_with_metadata(src: str | Path, dst: str | Path, name: str, entries: dict[str, str]) -> None:
    """Copy the MCAP file ``src`` to ``dst`` with its last data record, the Metadata record
    ``name``, replaced by one holding ``entries``; the data and summary CRCs are sealed.

    Everything before that record (header, chunks, message indexes) is copied byte for byte and
    stays where it was, so the summary's chunk indexes still hold; the summary's MetadataIndex
    entry gets the new record's length, its SummaryOffset records and the footer the summary's
    new position. This is the layout :class:`spin_att_nodes.io.bag.BagWriter` (rosbags' MCAP
    storage) writes: ``... chunks, Metadata "rosbag2", DataEnd, summary, footer``. Storing data
    known only after the writer closed then costs a copy of the file, not a decode and
    re-encode of every message.

    Raises:
        McapFormatError: ``src`` does not have that layout (the message says what differs).
    """
    src, dst = Path(src), Path(dst)
    size = src.stat().st_size
    with src.open("rb") as stream:
        summary_start, _ = _footer(stream, size)
        footer_start = size - len(MAGIC) - FOOTER_SIZE
        stream.seek(footer_start)
        footer = stream.read(FOOTER_SIZE)
        (summary_offset_start,) = struct.unpack_from("<Q", footer, 1 + 8 + 8)
        stream.seek(summary_start)
        summary = memoryview(stream.read(footer_start - summary_start))
        data_end = summary_start - DATA_END_SIZE
        indexed = []
        for op, body in _records(summary):
            if op == OP_METADATA_INDEX:
                offset, length = struct.unpack_from("<QQ", body)
                indexed.append((offset, length, _string(body, 16)[0]))
        last = [(offset, length) for offset, length, n in indexed if n == name and offset + length == data_end]
        if len(last) != 1:
            raise McapFormatError(f"{src}: the Metadata record {name!r} is not the last record of the data section")
        metadata_start = last[0][0]
        pairs = b"".join(_mcap_string(k) + _mcap_string(v) for k, v in entries.items())
        record = _record(OP_METADATA, _mcap_string(name) + struct.pack("<I", len(pairs)) + pairs)
        shift = len(record) - last[0][1]
        tail = [record, _record(OP_DATA_END, struct.pack("<I", 0))]
        for op, body in _records(summary):
            kept = bytes(body)
            if op == OP_METADATA_INDEX and struct.unpack_from("<Q", body)[0] == metadata_start:
                kept = struct.pack("<QQ", metadata_start, len(record)) + kept[16:]
            elif op == OP_SUMMARY_OFFSET:
                group, start, length = struct.unpack_from("<BQQ", body)
                kept = struct.pack("<BQQ", group, start + shift, length)
            tail.append(_record(op, kept))
        moved_offsets = summary_offset_start + shift if summary_offset_start else 0
        tail.append(_record(OP_FOOTER, struct.pack("<QQI", summary_start + shift, moved_offsets, 0)) + MAGIC)
        with dst.open("wb") as out:
            stream.seek(0)
            left = metadata_start
            while left > 0:
                block = stream.read(min(left, 1 << 22))
                if not block:
                    raise McapFormatError(f"{src}: ends before its Metadata record")
                out.write(block)
                left -= len(block)
            out.write(b"".join(tail))
    seal_crcs(dst)
