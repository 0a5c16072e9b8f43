"""Reading recording sessions back: finished, unfinished (killed writer) and damaged MCAP files.

:func:`read_recording` walks each file record by record from the start, without seeking to a
summary (a killed or truncated file has none). It returns every message it can decode and a
:class:`ReadReport` per file of what was lost: a partial last record, chunks whose CRC or
compression is broken (their messages are counted from the message indexes that follow them),
garbage between records (it resynchronises on the next chunk whose CRC checks out), messages
whose channel is unknown (channels come from the channel records, else from the
``lfd.channels`` metadata, see :mod:`services.recording.layout`).

Versions: a file whose ``lfd.session`` metadata names another major version of the wire
contract is refused (:class:`~services.recording.errors.SchemaVersionError`); another minor
version is read, with a warning.
"""

from __future__ import annotations

import io
import json
import logging
import mmap
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, MessageIndex, Metadata, Schema, Statistics
from mcap.records import Message as McapMessage
from mcap.stream_reader import breakup_chunk

from schemas.base import SCHEMA_MAJOR, SCHEMA_VERSION
from services.recording.errors import McapReadError, SchemaVersionError
from services.recording.layout import CHANNELS_METADATA, MAGIC, MESSAGE_ENCODING, SESSION_METADATA

log = logging.getLogger(__name__)

_RECORD_HEADER = struct.Struct("<BQ")  # opcode, length
_CHUNK_FIXED = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
#: opcodes 0x80-0xff are reserved for application extensions; readers skip them
_FIRST_USER_OPCODE = 0x80
#: records that carry no message: losing one at the end of a file loses no data
_NO_MESSAGES_INSIDE = frozenset(
    int(op)
    for op in (
        Opcode.MESSAGE_INDEX,
        Opcode.CHUNK_INDEX,
        Opcode.DATA_END,
        Opcode.STATISTICS,
        Opcode.SUMMARY_OFFSET,
        Opcode.FOOTER,
        Opcode.SCHEMA,
        Opcode.CHANNEL,
        Opcode.METADATA_INDEX,
        Opcode.ATTACHMENT_INDEX,
    )
)


@dataclass(frozen=True)
class ChannelInfo:
    channel_id: int
    topic: str
    schema_name: str
    message_encoding: str = MESSAGE_ENCODING


@dataclass(frozen=True)
class RecordedMessage:
    """One message as recorded. ``data`` is the payload exactly as it travelled on the bus."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass
class ReadReport:
    """What reading a file found: whether it was finished, and everything that was lost."""

    path: Path
    size_bytes: int
    library: str = ""
    finished: bool = False
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages_read: int = 0
    #: message count stated by the file's summary (finished files only)
    messages_expected: int | None = None
    #: messages known to be lost (counted from the message indexes of damaged chunks)
    messages_lost: int = 0
    #: bytes that could not be parsed and were skipped
    bytes_lost: int = 0
    chunks_read: int = 0
    chunks_lost: int = 0
    #: one line per problem where data was lost
    damage: list[str] = field(default_factory=list)
    #: things worth saying that lost no message (e.g. a partial message index at the end)
    notes: list[str] = field(default_factory=list)

    @property
    def intact(self) -> bool:
        """Nothing was lost (the file may still be unfinished: a clean kill between chunks)."""
        return not self.damage

    def status_line(self) -> str:
        if self.finished and self.intact:
            return "finished"
        parts = ["finished" if self.finished else "unfinished (no summary or footer: the writer was stopped hard)"]
        if not self.intact:
            lost = f"{self.messages_lost} messages known lost" if self.messages_lost else "some messages may be lost"
            parts.append(f"damaged: {lost}, {self.bytes_lost} bytes skipped")
        return "; ".join(parts)

    def lines(self) -> list[str]:
        out = [f"{self.path}: {self.status_line()}", f"  {self.messages_read} messages read"]
        if self.messages_expected is not None and self.messages_expected != self.messages_read:
            out.append(f"  the summary states {self.messages_expected} messages")
        out.extend(f"  {line}" for line in self.damage + self.notes)
        return out


@dataclass
class Recording:
    """Everything readable in one or more files of a session, in log-time order."""

    messages: list[RecordedMessage]
    channels: dict[str, ChannelInfo]
    reports: list[ReadReport]

    @property
    def intact(self) -> bool:
        return all(r.intact for r in self.reports)


@dataclass
class _Parse:
    """Mutable state of one file walk."""

    report: ReadReport
    schemas: dict[int, str] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    meta_channels: dict[int, ChannelInfo] = field(default_factory=dict)
    raw: list[tuple[int, int, int, int, bytes]] = field(default_factory=list)  # channel, log, publish, seq, data
    #: a damaged chunk was just skipped: count the messages of the message indexes that follow it
    counting_lost_index: bool = False


def read_recording(paths: Path | str | Iterable[Path | str]) -> Recording:
    """Read one or more MCAP files (e.g. a session and its rotated parts), salvaging damage.

    Messages come back sorted by log time (stable: file order breaks ties). Raises
    :class:`McapReadError` only when a file cannot be read at all.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    messages: list[RecordedMessage] = []
    channels: dict[str, ChannelInfo] = {}
    reports: list[ReadReport] = []
    for path in paths:
        file_messages, file_channels, report = read_file(Path(path))
        messages.extend(file_messages)
        channels.update(file_channels)
        reports.append(report)
    messages.sort(key=lambda msg: msg.log_time_ns)
    return Recording(messages=messages, channels=channels, reports=reports)


def read_file(path: Path) -> tuple[list[RecordedMessage], dict[str, ChannelInfo], ReadReport]:
    """Every readable message of one file (file order), its channels by topic, and the report."""
    try:
        with open(path, "rb") as fh:
            size = _file_size(fh)
            if size < len(MAGIC) or fh.read(len(MAGIC)) != MAGIC:
                raise McapReadError(f"{path} is not an MCAP file (it does not start with the MCAP magic)")
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
                state = _Parse(report=ReadReport(path=path, size_bytes=size))
                _walk(buf, state)
    except FileNotFoundError:
        raise McapReadError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise McapReadError(f"{path} is a folder, not an MCAP file") from None
    except PermissionError:
        raise McapReadError(f"{path}: permission denied") from None
    _check_version(state.report)
    return _resolve(state)


def _file_size(fh: BinaryIO) -> int:
    fh.seek(0, 2)
    size = fh.tell()
    fh.seek(0)
    return size


def _check_version(report: ReadReport) -> None:
    version = report.metadata.get(SESSION_METADATA, {}).get("schema_version")
    if version is None:
        return
    try:
        major, minor = (int(p) for p in version.split(".")[:2])
    except ValueError:
        return
    if major != SCHEMA_MAJOR:
        raise SchemaVersionError(
            f"{report.path} was recorded with wire contract v{version}; this build reads v{SCHEMA_VERSION} "
            "(major versions differ)"
        )
    if f"{major}.{minor}" != ".".join(SCHEMA_VERSION.split(".")[:2]):
        log.warning("%s was recorded with wire contract v%s, this build is v%s", report.path, version, SCHEMA_VERSION)


def _walk(buf: mmap.mmap, state: _Parse) -> None:
    size = len(buf)
    report = state.report
    pos = len(MAGIC)
    while pos < size:
        if size - pos < _RECORD_HEADER.size:
            _lost_tail(state, pos, size, "a record header")
            return
        opcode, length = _RECORD_HEADER.unpack_from(buf, pos)
        end = pos + _RECORD_HEADER.size + length
        if opcode >= _FIRST_USER_OPCODE and end <= size:  # an application extension record: skip it
            state.counting_lost_index = False
            pos = end
            continue
        if opcode not in _KNOWN_OPCODES or end > size:
            nxt = _find_next_chunk(buf, pos + 1)
            if nxt is None:
                if opcode in _NO_MESSAGES_INSIDE:
                    report.notes.append(
                        f"the file ends inside a {_opcode_name(opcode)} record at offset {pos} "
                        f"({size - pos} bytes); it holds no messages, nothing was lost"
                    )
                    return
                what = f"a {_opcode_name(opcode)} record" if opcode in _KNOWN_OPCODES else "garbage"
                _lost_tail(state, pos, size, what)
                return
            report.damage.append(f"unreadable bytes at offset {pos}..{nxt} skipped (resynchronised on the next chunk)")
            report.bytes_lost += nxt - pos
            state.counting_lost_index = False
            pos = nxt
            continue
        body = buf[pos + _RECORD_HEADER.size : end]
        if opcode != Opcode.MESSAGE_INDEX:
            state.counting_lost_index = False
        try:
            ok = _handle(opcode, body, state, pos)
        except (McapError, struct.error, ValueError, UnicodeDecodeError, KeyError) as exc:
            report.damage.append(f"{_opcode_name(opcode)} record at offset {pos} unreadable ({_short(exc)}); skipped")
            report.bytes_lost += end - pos
            ok = False
        if not ok and not _plausible_record_at(buf, end, size):
            # the length field itself may be damaged: look for the next good chunk after this record's start
            nxt = _find_next_chunk(buf, pos + 1)
            if nxt is None:
                _lost_tail(state, end, size, "unreadable data")
                return
            if nxt > end:
                report.damage.append(f"unreadable bytes at offset {end}..{nxt} skipped (resynchronised on the next chunk)")
                report.bytes_lost += nxt - end
            state.counting_lost_index = False
            pos = nxt
            continue
        pos = end
        if opcode == Opcode.FOOTER:
            if buf[pos : pos + len(MAGIC)] == MAGIC:
                report.finished = True
            else:
                report.damage.append("the footer is not followed by the closing magic")
            return


def _lost_tail(state: _Parse, pos: int, size: int, what: str) -> None:
    state.report.damage.append(
        f"the file ends inside {what} at offset {pos}: the last {size - pos} bytes are a partial record and were dropped"
    )
    state.report.bytes_lost += size - pos


def _opcode_name(opcode: int) -> str:
    return Opcode(opcode).name.lower() if opcode in _KNOWN_OPCODES else f"opcode {opcode:#x}"


def _plausible_record_at(buf: mmap.mmap, pos: int, size: int) -> bool:
    """Whether a record header that fits in the file starts at ``pos`` (or the file ends there)."""
    if pos == size:
        return True
    if pos + _RECORD_HEADER.size > size:
        return False
    opcode, length = _RECORD_HEADER.unpack_from(buf, pos)
    return opcode in _KNOWN_OPCODES and pos + _RECORD_HEADER.size + length <= size


def _handle(opcode: int, body: bytes, state: _Parse, offset: int) -> bool:
    """Take one record; ``False`` when it was a damaged chunk (already reported)."""
    report = state.report
    if opcode == Opcode.CHUNK:
        try:
            chunk = Chunk.read(_stream(body))
            records = breakup_chunk(chunk, validate_crc=True)
        except Exception as exc:  # noqa: BLE001 - decompressors raise their own types (ZstdError, ...)
            report.chunks_lost += 1
            report.bytes_lost += len(body)
            report.damage.append(f"chunk at offset {offset} is damaged ({_short(exc)}); its messages are lost")
            state.counting_lost_index = True
            return False
        report.chunks_read += 1
        for record in records:
            _take(record, state)
    elif opcode == Opcode.MESSAGE_INDEX:
        if state.counting_lost_index:
            index = MessageIndex.read(_stream(body))
            report.messages_lost += len(index.records)
    elif opcode == Opcode.MESSAGE:
        _take(McapMessage.read(_stream(body), len(body)), state)
    elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
        record = Schema.read(_stream(body)) if opcode == Opcode.SCHEMA else Channel.read(_stream(body))
        _take(record, state)
    elif opcode == Opcode.HEADER:
        report.library = Header.read(_stream(body)).library
    elif opcode == Opcode.METADATA:
        meta = Metadata.read(_stream(body))
        report.metadata[meta.name] = dict(meta.metadata)
        if meta.name == CHANNELS_METADATA:
            for cid, text in meta.metadata.items():
                desc = json.loads(text)
                state.meta_channels[int(cid)] = ChannelInfo(int(cid), desc["topic"], desc["schema"])
    elif opcode == Opcode.STATISTICS:
        report.messages_expected = Statistics.read(_stream(body)).message_count
    # chunk indexes, summary offsets, data end, footer, attachments: nothing to take
    return True


def _take(record: object, state: _Parse) -> None:
    if isinstance(record, Schema):
        state.schemas[record.id] = record.name
    elif isinstance(record, Channel):
        state.channels[record.id] = ChannelInfo(
            record.id, record.topic, state.schemas.get(record.schema_id, ""), record.message_encoding
        )
    else:  # a Message
        state.raw.append((record.channel_id, record.log_time, record.publish_time, record.sequence, record.data))


def _resolve(state: _Parse) -> tuple[list[RecordedMessage], dict[str, ChannelInfo], ReadReport]:
    channels = {**state.meta_channels, **state.channels}
    out: list[RecordedMessage] = []
    unknown: dict[int, int] = {}
    for channel_id, log_time, publish_time, sequence, data in state.raw:
        info = channels.get(channel_id)
        if info is None:
            unknown[channel_id] = unknown.get(channel_id, 0) + 1
            continue
        out.append(RecordedMessage(info.topic, info.schema_name, log_time, publish_time, sequence, data))
    report = state.report
    if unknown:
        n = sum(unknown.values())
        report.damage.append(f"{n} messages on channels {sorted(unknown)} whose channel records were lost; dropped")
        report.messages_lost += n
    report.messages_read = len(out)
    return out, {c.topic: c for c in channels.values()}, report


def _find_next_chunk(buf: mmap.mmap, start: int) -> int | None:
    """Offset of the next record at or after ``start`` that is a chunk whose CRC checks out."""
    size = len(buf)
    pos = start
    while True:
        pos = buf.find(bytes((Opcode.CHUNK,)), pos)
        if pos < 0:
            return None
        if _valid_chunk_at(buf, pos, size):
            return pos
        pos += 1


def _valid_chunk_at(buf: mmap.mmap, pos: int, size: int) -> bool:
    head = pos + _RECORD_HEADER.size
    if head + _CHUNK_FIXED.size > size:
        return False
    _, length = _RECORD_HEADER.unpack_from(buf, pos)
    if head + length > size:
        return False
    start_ns, end_ns, _usize, crc, clen = _CHUNK_FIXED.unpack_from(buf, head)
    if start_ns > end_ns or crc == 0 or clen > 8:
        return False
    compression = bytes(buf[head + _CHUNK_FIXED.size : head + _CHUNK_FIXED.size + clen])
    if compression not in (b"", b"zstd", b"lz4"):
        return False
    data_len_at = head + _CHUNK_FIXED.size + clen
    if data_len_at + 8 > size:
        return False
    (data_len,) = struct.unpack_from("<Q", buf, data_len_at)
    if data_len != length - (_CHUNK_FIXED.size + clen + 8):
        return False
    try:
        chunk = Chunk.read(_stream(buf[head : head + length]))
        breakup_chunk(chunk, validate_crc=True)
    except Exception:  # noqa: BLE001 - any failure means "not a chunk here"
        return False
    return True


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _short(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return text.splitlines()[0][:160]
