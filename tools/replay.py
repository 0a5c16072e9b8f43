"""The replay engine: which recorded messages to publish, when, and how outputs compare.

Pure logic; the bus and the files are wired in :mod:`tools.replay_cmd`.

Order: messages are replayed in log order (the recorder's strictly increasing receive time),
so messages with equal stamps keep their recorded order. Pacing: at rate ``R > 0`` a message is
sent ``(stamp - first stamp) / R`` seconds of wall time after the first one, never earlier than
the message before it (stamps that go backwards are sent at once); at rate 0 every message is
sent as soon as the bus takes it. Nothing is ever skipped to keep up: a slow consumer slows the
replay down (Zenoh's blocking congestion control), it never loses messages.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from schemas.base import fields_since, version_tuple
from schemas.topics import BY_KEY, TOPICS, Topic, consumed_by, topic
from services.recording import RecordedMessage


class ReplayError(RuntimeError):
    """A replay that cannot be done as asked. Its message is one readable line (or a short list)."""


@dataclass(frozen=True)
class ReplayItem:
    """One message to publish: its topic, the recorded payload, and its sim time."""

    topic: Topic
    data: bytes
    stamp_ns: int


def select_topics(
    recorded_keys: Iterable[str], *, topics: Sequence[str] | None = None, into: str | None = None
) -> list[Topic]:
    """The topics to replay, in topic-table order.

    ``topics``: these keys (each must be in the topic table); ``into``: what that service
    consumes; neither: every topic-table channel of the file. Raises
    :class:`~schemas.topics.UnknownTopicError` (listing the known ones) for an unknown key or
    service, :class:`ReplayError` when both are given.
    """
    if topics and into:
        raise ReplayError("give either --topics or --into, not both")
    if topics:
        wanted = {topic(key).key for key in topics}
    elif into:
        wanted = {t.key for t in consumed_by(into)}
    else:
        wanted = {key for key in recorded_keys if key in BY_KEY}
    return [t for t in TOPICS if t.key in wanted]


def build_items(messages: Sequence[RecordedMessage], selected: Sequence[Topic], *, start_s: float = 0.0) -> list[ReplayItem]:
    """The messages of ``selected`` topics in log order, from ``start_s`` seconds of sim time
    after the earliest selected stamp on.

    ``messages`` must be in log order (as :func:`~services.recording.reader.read_recording`
    returns them). With ``start_s > 0`` replay begins at the first message (in log order)
    whose stamp reaches the start time; everything after it is replayed, so the order is kept.
    """
    if start_s < 0:
        raise ReplayError(f"--start must be >= 0 s, got {start_s}")
    by_key = {t.key: t for t in selected}
    items = [ReplayItem(by_key[m.topic], m.data, m.publish_time_ns) for m in messages if m.topic in by_key]
    if not items or start_s == 0:
        return items
    start_ns = min(i.stamp_ns for i in items) + round(start_s * 1e9)
    for index, item in enumerate(items):
        if item.stamp_ns >= start_ns:
            return items[index:]
    return []


def send_offsets_s(stamps_ns: Sequence[int], rate: float) -> list[float]:
    """``(N,)`` wall-clock offsets from the first send, in seconds, non-decreasing.

    ``rate`` is a multiple of the recorded sim-time speed; 0 means as fast as possible.
    """
    if rate < 0:
        raise ReplayError(f"--rate must be >= 0, got {rate}")
    if rate == 0 or not stamps_ns:
        return [0.0] * len(stamps_ns)
    first = stamps_ns[0]
    out = []
    latest = 0.0
    for stamp in stamps_ns:
        latest = max(latest, (stamp - first) * 1e-9 / rate)
        out.append(latest)
    return out


class Replayer:
    """Sends items at their offsets. ``send`` blocks while the bus is congested (no drops)."""

    #: longest single sleep, so a stop request is seen quickly
    _MAX_SLEEP_S = 0.1

    def __init__(
        self,
        send: Callable[[ReplayItem], None],
        *,
        clock_s: Callable[[], float] = time.monotonic,
        sleep_s: Callable[[float], None] = time.sleep,
    ) -> None:
        self._send = send
        self._clock_s = clock_s
        self._sleep_s = sleep_s

    def run(
        self, items: Sequence[ReplayItem], *, rate: float, loop: bool = False, stop: threading.Event | None = None
    ) -> int:
        """Send every item (forever with ``loop``, until ``stop``); returns how many were sent."""
        offsets = send_offsets_s([i.stamp_ns for i in items], rate)
        sent = 0
        while True:
            t0 = self._clock_s()
            for item, offset in zip(items, offsets, strict=True):
                if stop is not None and stop.is_set():
                    return sent
                if offset > 0:
                    self._wait_until(t0 + offset, stop)
                    if stop is not None and stop.is_set():
                        return sent
                self._send(item)
                sent += 1
            if not loop or not items:
                return sent

    def _wait_until(self, deadline_s: float, stop: threading.Event | None) -> None:
        while True:
            remaining = deadline_s - self._clock_s()
            if remaining <= 0 or (stop is not None and stop.is_set()):
                return
            self._sleep_s(min(remaining, self._MAX_SLEEP_S))


# --------------------------------------------------------------------------- comparison

_MISSING = "(no message)"
_ABSENT = "(absent)"


@dataclass(frozen=True)
class Difference:
    """One field that differs between a recorded and a replayed output message."""

    topic: str
    index: int
    path: str
    recorded: Any
    replayed: Any

    def line(self) -> str:
        where = f"{self.topic}[{self.index}]" + (f".{self.path}" if self.path else "")
        return f"{where}: recorded {_show(self.recorded)} != replayed {_show(self.replayed)}"


def _show(value: Any) -> str:
    text = value if value in (_MISSING, _ABSENT) else json.dumps(value)
    return text if len(text) <= 120 else text[:117] + "..."


def comparable(t: Topic, payload: bytes, skip: Iterable[str] = ()) -> Any:
    """The JSON of ``payload`` without the model's wall-clock fields (and the fields ``skip``)."""
    doc = json.loads(payload)
    if isinstance(doc, dict):
        for name in (*t.model.WALL_CLOCK_FIELDS, *skip):
            doc.pop(name, None)
    return doc


def not_recorded_fields(topics: Sequence[Topic], recorded_version: str | None) -> dict[str, tuple[str, ...]]:
    """Topic key -> fields its model gained after ``recorded_version`` (the recording's wire
    contract): a recording made before them cannot hold them, so they are not compared."""
    if recorded_version is None:
        return {}
    try:
        return {t.key: f for t in topics if (f := fields_since(t.model, recorded_version))}
    except ValueError:
        return {}


def topics_after(topics: Sequence[Topic], recorded_version: str | None) -> list[Topic]:
    """The topics added to the wire contract after ``recorded_version`` (``Topic.since``): a
    recording made before them cannot hold them, so they are not compared."""
    if recorded_version is None:
        return []
    try:
        recorded = version_tuple(recorded_version)
        return [t for t in topics if version_tuple(t.since) > recorded]
    except ValueError:
        return []


def diff_values(recorded: Any, replayed: Any, path: str = "") -> Iterator[tuple[str, Any, Any]]:
    """``(field path, recorded, replayed)`` for every leaf that differs; paths like ``a.b[2].c``."""
    if isinstance(recorded, dict) and isinstance(replayed, dict):
        for key in list(recorded) + [k for k in replayed if k not in recorded]:
            sub = f"{path}.{key}" if path else str(key)
            yield from diff_values(recorded.get(key, _ABSENT), replayed.get(key, _ABSENT), sub)
    elif isinstance(recorded, list) and isinstance(replayed, list) and len(recorded) == len(replayed):
        for i, (a, b) in enumerate(zip(recorded, replayed, strict=True)):
            yield from diff_values(a, b, f"{path}[{i}]")
    elif recorded != replayed or type(recorded) is not type(replayed):
        yield path, recorded, replayed


def compare_outputs(
    recorded: Mapping[str, Sequence[bytes]],
    replayed: Mapping[str, Sequence[bytes]],
    topics: Sequence[Topic],
    *,
    skip: Mapping[str, Sequence[str]] | None = None,
) -> list[Difference]:
    """Every difference, topic by topic and message by message (wall-clock fields excluded, and
    ``skip[key]``: fields newer than the recording, :func:`not_recorded_fields`).

    A message present on one side only is one difference with path ``""``.
    """
    out: list[Difference] = []
    for t in topics:
        a, b = list(recorded.get(t.key, ())), list(replayed.get(t.key, ()))
        fields = tuple((skip or {}).get(t.key, ()))
        for index in range(max(len(a), len(b))):
            if index >= len(a) or index >= len(b):
                rec = comparable(t, a[index], fields) if index < len(a) else _MISSING
                rep = comparable(t, b[index], fields) if index < len(b) else _MISSING
                out.append(Difference(t.key, index, "", rec, rep))
                continue
            for path, x, y in diff_values(comparable(t, a[index], fields), comparable(t, b[index], fields)):
                out.append(Difference(t.key, index, path, x, y))
    return out
