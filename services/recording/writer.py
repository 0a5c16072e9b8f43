"""Writing a recording session into MCAP files: rotation by size, periodic flushing, log times.

Files are laid out as :mod:`services.recording.layout` describes (names, encodings, channels,
the ``lfd.session`` and ``lfd.channels`` metadata); chunks are compressed with zstd by default.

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
record at the end), but no summary and no footer: :mod:`services.recording.reader` reads it.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO, Callable

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from schemas.base import SCHEMA_VERSION
from services.recording.errors import McapWriteError
from services.recording.layout import CHANNELS_METADATA, SCHEMA_ENCODING, SESSION_METADATA, ChannelSpec, session_file_path

log = logging.getLogger(__name__)

#: the Header record's ``library`` field
LIBRARY = f"lfd-recorder (schema {SCHEMA_VERSION}); {LIBRARY_IDENTIFIER}"

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_UINT32 = 0xFFFFFFFF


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
