"""MCAP files of a recording session: a rotating writer and a salvaging reader.

Writing
-------
Schema encoding ``jsonschema`` (from each model's ``model_json_schema()``), message encoding
``json`` (the payload bytes exactly as they travelled on the bus), one channel per topic key,
chunks compressed with zstd. Every channel of the topic table is registered when a file is
opened, and a ``lfd.channels`` metadata record (written outside any chunk) maps channel ids to
topics, so a reader can still attribute messages if the chunk that carried the channel records
is lost.

Times:

* ``publish_time`` is the message's own ``stamp_ns`` (sim time).
* ``log_time`` is the recorder's wall-clock receive time in ns since the Unix epoch, forced to be
  strictly increasing (:class:`LogTimeAssigner`). It is therefore unique and follows the order in
  which the recorder received the messages, whatever their sim time: replay sorts by it, so
  messages with equal stamps keep their recorded order, and tools that display log time
  (Foxglove) show a sensible timeline.

Flushing: mcap 1.6.0's ``Writer.flush()`` finishes the open chunk (writes it, with its message
indexes) and flushes the stream. The recorder calls :meth:`SessionWriter.flush` at least every
``flush_period_s``; the bytes are then in the OS page cache, which survives a SIGKILL of the
process. A killed writer leaves a data section of complete chunks (and possibly one partial
record at the end), but no summary and no footer.

Reading
-------
:func:`read_recording` walks the file record by record from the start, without seeking to a
summary (a killed or truncated file has none). It returns every message it can decode and a
:class:`ReadReport` of what was lost: a partial last record, chunks whose CRC or compression is
broken (their messages are counted from the message indexes that follow them), garbage between
records (it resynchronises on the next chunk whose CRC checks out), messages whose channel is
unknown.
"""

from __future__ import annotations

import io
import json
import logging
import mmap
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, MessageIndex, Metadata, Schema, Statistics
from mcap.records import Message as McapMessage
from mcap.stream_reader import breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from schemas.base import SCHEMA_MAJOR, SCHEMA_VERSION
from services.recorder.errors import McapReadError, McapWriteError, SchemaVersionError

log = logging.getLogger(__name__)

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
#: Metadata record mapping channel id -> {"topic", "schema"}: lets a reader attribute messages
#: whose channel records were lost with a damaged chunk.
CHANNELS_METADATA = "lfd.channels"
#: Metadata record describing the recording: session id, wire-contract version, file index.
SESSION_METADATA = "lfd.session"
LIBRARY = f"lfd-recorder (schema {SCHEMA_VERSION}); {LIBRARY_IDENTIFIER}"

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_UINT32 = 0xFFFFFFFF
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


# --------------------------------------------------------------------------- writing


class LogTimeAssigner:
    """Assigns MCAP ``log_time``: ``max(clock_ns(), previous + 1)``.

    Strictly increasing, so sorting by log time reproduces the order of :meth:`assign` calls
    even when the clock stalls, steps back, or two messages arrive within one clock tick.
    """

    def __init__(self, clock_ns: Callable[[], int]) -> None:
        self._clock_ns = clock_ns
        self._last = -1

    def assign(self, received_ns: int | None = None) -> int:
        """The log time of the next message; ``received_ns`` overrides reading the clock."""
        now = self._clock_ns() if received_ns is None else received_ns
        self._last = max(now, self._last + 1)
        return self._last

    @property
    def last_ns(self) -> int:
        return self._last


@dataclass(frozen=True)
class ChannelSpec:
    """A channel to register in every file: topic name and its JSON Schema."""

    topic: str
    schema_name: str
    schema: dict
    message_encoding: str = MESSAGE_ENCODING


def session_file_path(directory: Path, session_id: str, index: int) -> Path:
    """``<dir>/<session>.mcap`` for index 0, then ``<dir>/<session>.001.mcap``, ..."""
    if index == 0:
        return directory / f"{session_id}.mcap"
    return directory / f"{session_id}.{index:03d}.mcap"


class SessionWriter:
    """Writes one session into ``<dir>/<session>.mcap``, rotating by size to ``<session>.001.mcap``...

    Existing files are never overwritten: a session id that was used before continues with the
    next free index. Not thread-safe: one writer thread owns it. Use as a context manager.
    """

    #: check the file size every this many messages (tell() is a syscall)
    _SIZE_CHECK_EVERY = 512

    def __init__(
        self,
        *,
        directory: Path,
        session_id: str,
        channels: Sequence[ChannelSpec],
        rotate_size_bytes: int,
        chunk_size_bytes: int = 1024 * 1024,
        compression: str = "zstd",
    ) -> None:
        if compression not in _COMPRESSION:
            raise McapWriteError(f"unknown compression {compression!r}; choose one of {', '.join(_COMPRESSION)}")
        if rotate_size_bytes <= 0:
            raise McapWriteError(f"rotate size must be positive, got {rotate_size_bytes} bytes")
        self.directory = Path(directory)
        self.session_id = session_id
        self._specs = list(channels)
        topics = [c.topic for c in self._specs]
        if len(set(topics)) != len(topics):
            raise McapWriteError("channel topics must be unique")
        self._rotate_size_bytes = rotate_size_bytes
        self._chunk_size_bytes = chunk_size_bytes
        self._compression = compression
        self._index = 0
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        self._channel_ids: dict[str, int] = {}
        self._since_size_check = 0
        #: every file this writer created, in order
        self.paths: list[Path] = []
        self.messages_written = 0
        self.payload_bytes_written = 0

    # ---------------------------------------------------------------- lifecycle
    def open(self) -> None:
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise McapWriteError(f"cannot create the recording folder {self.directory}: {exc.strerror}") from None
        self._open_next()

    def _open_next(self) -> None:
        while session_file_path(self.directory, self.session_id, self._index).exists():
            log.warning(
                "%s exists; not overwriting it, continuing with the next index",
                session_file_path(self.directory, self.session_id, self._index),
            )
            self._index += 1
        path = session_file_path(self.directory, self.session_id, self._index)
        try:
            self._file = open(path, "xb")  # noqa: SIM115 - closed in _finish_current
        except OSError as exc:
            raise McapWriteError(f"cannot create {path}: {exc.strerror}") from None
        writer = Writer(
            self._file,
            chunk_size=self._chunk_size_bytes,
            compression=_COMPRESSION[self._compression],
        )
        writer.start(profile="", library=LIBRARY)
        writer.add_metadata(
            SESSION_METADATA,
            {"session_id": self.session_id, "schema_version": SCHEMA_VERSION, "file_index": str(self._index)},
        )
        channel_ids: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for spec in self._specs:
            if spec.schema_name not in schema_ids:
                schema_ids[spec.schema_name] = writer.register_schema(
                    spec.schema_name, SCHEMA_ENCODING, json.dumps(spec.schema, separators=(",", ":")).encode()
                )
            channel_ids[spec.topic] = writer.register_channel(
                spec.topic, spec.message_encoding, schema_ids[spec.schema_name]
            )
        writer.add_metadata(
            CHANNELS_METADATA,
            {
                str(cid): json.dumps({"topic": spec.topic, "schema": spec.schema_name})
                for spec, cid in zip(self._specs, channel_ids.values(), strict=True)
            },
        )
        self._writer = writer
        self._channel_ids = channel_ids
        self._since_size_check = 0
        self.paths.append(path)
        log.info("recording to %s", path)

    def _finish_current(self) -> None:
        if self._writer is None or self._file is None:
            return
        try:
            self._writer.finish()
            self._file.flush()
        except OSError as exc:
            raise McapWriteError(f"finishing {self.paths[-1]} failed: {exc.strerror or exc}") from None
        finally:
            self._file.close()
            self._writer = None
            self._file = None

    def close(self) -> None:
        """Finish the current file (summary, footer) and close it."""
        self._finish_current()

    def __enter__(self) -> "SessionWriter":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- writing
    @property
    def current_path(self) -> Path | None:
        return self.paths[-1] if self._writer is not None else None

    def write(self, topic: str, data: bytes, *, log_time_ns: int, publish_time_ns: int, sequence: int) -> None:
        """Append one message to ``topic``'s channel. ``sequence`` is stored modulo 2**32."""
        if self._writer is None:
            raise McapWriteError("the session writer is not open")
        try:
            channel_id = self._channel_ids[topic]
        except KeyError:
            raise McapWriteError(f"no channel registered for {topic!r}") from None
        try:
            self._writer.add_message(
                channel_id, log_time=log_time_ns, data=data, publish_time=publish_time_ns, sequence=sequence & _UINT32
            )
        except OSError as exc:
            raise McapWriteError(f"writing {self.paths[-1]} failed: {exc.strerror or exc}") from None
        self.messages_written += 1
        self.payload_bytes_written += len(data)
        self._since_size_check += 1
        if self._since_size_check >= self._SIZE_CHECK_EVERY:
            self._since_size_check = 0
            self._maybe_rotate()

    def flush(self) -> None:
        """Write the open chunk (if any) and hand every byte to the OS."""
        if self._writer is None or self._file is None:
            return
        try:
            self._writer.flush()
        except OSError as exc:
            raise McapWriteError(f"writing {self.paths[-1]} failed: {exc.strerror or exc}") from None
        self._maybe_rotate()

    def _maybe_rotate(self) -> None:
        assert self._file is not None
        if self._file.tell() >= self._rotate_size_bytes:
            self._finish_current()
            self._index += 1
            self._open_next()


# --------------------------------------------------------------------------- reading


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

