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

import zenoh

from schemas import messages as m
from schemas.topics import ALIVE_PREFIX, ALL_TOPICS, BY_KEY, RECORDING_GAP, Topic
from services.bus.node import Node, encode
from services.recorder.config import DEFAULT_OBJECT_SHAPES, RecorderConfig
from services.recorder.errors import RecorderError
from services.recorder.foxglove_scene import Shapes, ShapesError
from services.recorder.pipeline import RecordPipeline
from services.recording.layout import MAGIC, session_file_path
from services.recording.writer import LogTimeAssigner, SessionWriter

log = logging.getLogger("recorder")

_STOP = object()
_BATCH = 1024  # samples taken from the queue per wake-up


class GapMark:
    """A :class:`~schemas.messages.RecordingGap` to write, queued in order with the samples;
    the writer thread stamps it with the latest sim time it has written."""

    def __init__(self, kind: str, detail: str, wall_time_s: float) -> None:
        self.kind, self.detail, self.wall_time_s = kind, detail, wall_time_s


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
        #: sim time of the latest message written (what a gap mark is stamped with)
        self.last_stamp_ns = 0
        self.gaps_marked = 0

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

    def _write(self, item: tuple[Topic, int, bytes | GapMark]) -> None:
        topic, received_ns, payload = item
        if isinstance(payload, GapMark):
            gap = m.RecordingGap(stamp_ns=self.last_stamp_ns, kind=payload.kind, detail=payload.detail, wall_time_s=payload.wall_time_s)  # type: ignore[arg-type]
            payload = encode(gap)
            self.gaps_marked += 1
            log.warning("recording gap: %s %s", gap.kind, gap.detail)
        records = self._pipeline.handle(topic, payload)
        if not records:
            return
        self.last_stamp_ns = max(self.last_stamp_ns, records[0].publish_time_ns)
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

    shapes = _shapes(cfg)  # before joining the bus: a bad shapes file stops the recorder at once
    with Node("recorder", cfg.bus) as node:
        pipeline = RecordPipeline(with_foxglove=cfg.foxglove, invalid=node.invalid, shapes=shapes)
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

        gap_open = threading.Event()  # this recorder lost its router and has heard nothing since
        gap_lock = threading.Lock()

        def on_sample(key: str, payload: bytes) -> None:
            if not accepting.is_set():
                return
            if gap_open.is_set():
                with gap_lock:
                    if gap_open.is_set():
                        gap_open.clear()
                        samples.put((RECORDING_GAP, time.time_ns(), GapMark("router_back", "messages arrive again", time.time())))  # type: ignore[arg-type]
            topic = BY_KEY.get(key)
            if topic is None:  # control replies, benchmark keys, ...: not part of the wire contract
                if key not in ignored:
                    ignored.add(key)
                    log.debug("ignoring %s: not in the topic table", key)
                return
            samples.put((topic, time.time_ns(), payload))

        with writer:
            earlier = _earlier_part(writer)
            if earlier is not None:  # a part before this one: the recorder was started again
                path, finished = earlier
                state = "finished" if finished else "unfinished: the recorder was killed or crashed"
                samples.put((RECORDING_GAP, time.time_ns(), GapMark("recorder_restarted", f"continuing after {path.name} ({state})", time.time())))  # type: ignore[arg-type]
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
            routers: set[str] = set()
            remote_lost: set[str] = set()

            def on_router(sample) -> None:  # noqa: ANN001 - a zenoh.Sample
                # Liveliness of the routers. When this process's own link goes, every token
                # goes (its router's with it) and the gap ends with the first message or token
                # after it; another host's router going leaves ours, and its gap ends when it
                # is back.
                name = str(sample.key_expr).rsplit("/", 1)[-1]
                now = time.time()
                with gap_lock:
                    if sample.kind == zenoh.SampleKind.DELETE:
                        routers.discard(name)
                        if routers:
                            remote_lost.add(name)
                            mark = GapMark("router_lost", f"router {name} (another host's: its messages are missing)", now)
                        else:
                            gap_open.set()
                            mark = GapMark("router_lost", f"router {name} (this recorder's link)", now)
                    else:
                        routers.add(name)
                        if name in remote_lost:
                            remote_lost.discard(name)
                            mark = GapMark("router_back", f"router {name}", now)
                        elif gap_open.is_set():
                            gap_open.clear()
                            mark = GapMark("router_back", f"router {name}", now)
                        else:
                            return
                    samples.put((RECORDING_GAP, time.time_ns(), mark))  # type: ignore[arg-type]

            node.watch_liveliness(f"{ALIVE_PREFIX}/router/*", on_router)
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


def _shapes(cfg: RecorderConfig) -> Shapes:
    """The object shapes of the Foxglove scene: a named file must load; the default may be absent."""
    if not cfg.foxglove:
        return Shapes()
    try:
        if cfg.object_shapes is not None:
            return Shapes.load(cfg.object_shapes)
        if DEFAULT_OBJECT_SHAPES.exists():
            return Shapes.load(DEFAULT_OBJECT_SHAPES)
    except ShapesError as exc:
        raise RecorderError(str(exc)) from exc
    log.warning("no %s here: the Foxglove scene draws objects as grey cubes (--object-shapes FILE)", DEFAULT_OBJECT_SHAPES)
    return Shapes()


def _earlier_part(writer: SessionWriter) -> tuple[Path, bool] | None:
    """The session's part before the one just opened, and whether it was finished (it ends
    with MCAP's magic); ``None`` for a session's first part."""
    current = writer.current_path
    if current is None:
        return None
    previous = None
    index = 0
    while (path := session_file_path(current.parent, writer.session_id, index)) != current:
        if path.exists():
            previous = path
        index += 1
    if previous is None:
        return None
    try:
        with open(previous, "rb") as f:
            f.seek(-len(MAGIC), 2)
            finished = f.read() == MAGIC
    except OSError:
        finished = False
    return previous, finished
