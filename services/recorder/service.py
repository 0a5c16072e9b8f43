"""The recorder's logic: every sample of the bus into the session's MCAP files.

Threads: Zenoh's receive thread only looks the key up and queues ``(topic, receive time,
payload)`` (:class:`SampleQueue`); one :class:`WriterThread` validates, writes and flushes, at
least every ``flush_period_s``, so a SIGKILL loses only what arrived since the last flush (and
whatever was still queued). :func:`run` stops on its ``stop`` event, in this order: stop taking
samples, drain the queue into the file, finish the file (summary and footer), then leave the
bus (the liveliness token disappears only once the file is complete).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path

from schemas.topics import ALL_TOPICS, BY_KEY, Topic
from services.bus.node import Node
from services.recorder.config import RecorderConfig
from services.recorder.errors import RecorderError
from services.recorder.pipeline import RecordPipeline
from services.recording.writer import LogTimeAssigner, SessionWriter

log = logging.getLogger("recorder")

_STOP = object()
_BATCH = 1024  # samples taken from the queue per wake-up


class SampleQueue:
    """Unbounded FIFO of ``(topic, received_ns, payload)``; counts what it took and what was written.

    ``received``/``processed`` are what ``query_stats`` reports for the recorder: a message is
    processed once it was written to the file or dropped as invalid.
    """

    def __init__(self) -> None:
        # not SimpleQueue: its timed get can hang for good when a signal interrupts it (CPython 3.11)
        self._queue: queue.Queue[object] = queue.Queue()
        self._lock = threading.Lock()
        self.received = 0
        self.processed = 0

    def put(self, item: tuple[Topic, int, bytes]) -> None:
        with self._lock:
            self.received += 1
        self._queue.put(item)

    def close(self) -> None:
        self._queue.put(_STOP)

    def get(self, timeout_s: float) -> object | None:
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def get_nowait(self) -> object | None:
        try:
            return self._queue.get_nowait()
        except queue.Empty:
            return None

    def mark_processed(self, n: int) -> None:
        with self._lock:
            self.processed += n


class WriterThread(threading.Thread):
    """Drains the queue into the session writer, flushing at least every ``flush_period_s``."""

    def __init__(
        self,
        samples: SampleQueue,
        pipeline: RecordPipeline,
        writer: SessionWriter,
        *,
        flush_period_s: float,
        log_times: LogTimeAssigner,
        on_failure: Callable[[BaseException], None],
    ) -> None:
        super().__init__(name="recorder-writer", daemon=True)
        self._samples = samples
        self._pipeline = pipeline
        self._writer = writer
        self._flush_period_s = flush_period_s
        self._log_times = log_times
        self._on_failure = on_failure

    def run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - reported to the main thread, which exits
            self._on_failure(exc)

    def _loop(self) -> None:
        next_flush = time.monotonic() + self._flush_period_s
        while True:
            item = self._samples.get(max(0.0, next_flush - time.monotonic()))
            done = 0
            while item is not None:
                if item is _STOP:
                    self._samples.mark_processed(done)
                    return
                self._write(item)  # type: ignore[arg-type]
                done += 1
                if done >= _BATCH:
                    break
                item = self._samples.get_nowait()
            if done:
                self._samples.mark_processed(done)
            now = time.monotonic()
            if now >= next_flush:
                self._writer.flush()
                next_flush = now + self._flush_period_s

    def _write(self, item: tuple[Topic, int, bytes]) -> None:
        topic, received_ns, payload = item
        records = self._pipeline.handle(topic, payload)
        if not records:
            return
        for record in records:  # derived Foxglove records follow their source, 1 ns apart
            self._writer.write(
                record.channel,
                record.data,
                log_time_ns=self._log_times.assign(received_ns),
                publish_time_ns=record.publish_time_ns,
                sequence=record.sequence,
            )


def run(cfg: RecorderConfig, stop: threading.Event, *, clock_ns: Callable[[], int] = time.time_ns) -> list[Path]:
    """Record until ``stop`` is set; returns the files written. ``clock_ns`` stamps log times."""
    failure: list[BaseException] = []

    def on_failure(exc: BaseException) -> None:
        failure.append(exc)
        stop.set()

    with Node("recorder", cfg.bus) as node:
        pipeline = RecordPipeline(with_foxglove=cfg.foxglove, invalid=node.invalid)
        samples = SampleQueue()
        node.track_inbox(samples)
        writer = SessionWriter(
            directory=cfg.output_dir,
            session_id=cfg.session_id,
            channels=pipeline.channels,
            rotate_size_bytes=cfg.rotate_size_bytes,
            chunk_size_bytes=cfg.chunk_size_bytes,
            compression=cfg.compression,
        )
        accepting = threading.Event()
        ignored: set[str] = set()

        def on_sample(key: str, payload: bytes) -> None:
            if not accepting.is_set():
                return
            topic = BY_KEY.get(key)
            if topic is None:  # control replies, benchmark keys, ...: not part of the wire contract
                if key not in ignored:
                    ignored.add(key)
                    log.debug("ignoring %s: not in the topic table", key)
                return
            samples.put((topic, time.time_ns(), payload))

        with writer:
            thread = WriterThread(
                samples,
                pipeline,
                writer,
                flush_period_s=cfg.flush_period_s,
                log_times=LogTimeAssigner(clock_ns),
                on_failure=on_failure,
            )
            thread.start()
            accepting.set()
            node.subscribe_raw(ALL_TOPICS, on_sample)
            log.info("recorder ready (session %s, flushing every %.2f s)", cfg.session_id, cfg.flush_period_s)
            try:
                stop.wait()
            finally:
                accepting.clear()
                samples.close()
                thread.join()
        paths = list(writer.paths)
        if failure:
            raise RecorderError(f"writing the recording failed: {failure[0]}") from failure[0]
        log.info(
            "recorded %d messages (%d invalid dropped) into %s",
            writer.messages_written,
            node.invalid.total(),
            ", ".join(str(p) for p in paths),
        )
    return paths
