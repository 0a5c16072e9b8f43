"""A process on the bus: one Zenoh session, typed publishers and subscribers, liveliness.

Typical use, in a service's ``__main__``::

    with Node("perception", cfg.bus) as node:
        out = node.publisher(topics.OBJECT_POSES)
        inbox = node.inbox(consumed_by("perception"))
        for topic, msg in inbox.messages(stop):
            ...

Subscriptions that feed one :class:`Inbox` keep the order in which samples arrived, so a
service that processes its inbox on one thread sees one ordered input stream: the basis of
the determinism contract (outputs are a function of the ordered inputs).
"""

from __future__ import annotations

import collections
import json
import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import zenoh
from pydantic import ValidationError

from schemas.base import Message
from schemas.topics import ALIVE_PREFIX, ALL_TOPICS, BY_KEY, Topic, alive_key, control_key
from services.bus.config import BusConfig
from services.bus.session import open_session

log = logging.getLogger(__name__)

ENCODING = zenoh.Encoding.APPLICATION_JSON


def encode(msg: Message) -> bytes:
    """The wire form of a message: its JSON (``model_dump_json``'s bytes, straight from the
    serializer: no str round trip, about a third cheaper for small messages)."""
    return type(msg).__pydantic_serializer__.to_json(msg)


class ValidationCounter:
    """Counts payloads that were refused, per key: invalid ones (failed validation) and
    oversized ones (above the topic's ``max_payload_bytes``, refused unread). The first of
    each key and kind is logged once."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.counts: collections.Counter[str] = collections.Counter()
        self.oversized: collections.Counter[str] = collections.Counter()

    def record(self, key: str, error: Exception) -> None:
        with self._lock:
            self.counts[key] += 1
            first = self.counts[key] == 1
        if first:
            detail = str(error).splitlines()
            log.warning("dropping invalid payload on %s (further ones counted silently): %s", key, " | ".join(detail[:3]))

    def record_oversized(self, key: str, size_bytes: int, limit_bytes: int) -> None:
        with self._lock:
            self.oversized[key] += 1
            first = self.oversized[key] == 1
        if first:
            log.warning(
                "refusing a %d-byte payload on %s: above its limit of %d bytes (further ones counted silently)",
                size_bytes,
                key,
                limit_bytes,
            )

    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values()) + sum(self.oversized.values())


def decode(topic: Topic, payload: bytes, counter: ValidationCounter | None = None) -> Message | None:
    """Validate ``payload`` against the topic's model; ``None`` (counted, logged once) when it
    is larger than the topic allows (refused unread) or invalid."""
    if len(payload) > topic.max_payload_bytes:
        if counter is not None:
            counter.record_oversized(topic.key, len(payload), topic.max_payload_bytes)
        return None
    try:
        return topic.model.__pydantic_validator__.validate_json(payload)  # model_validate_json without its wrapper
    except (ValidationError, ValueError, UnicodeDecodeError, RecursionError) as exc:
        if counter is not None:
            counter.record(topic.key, exc)
        return None


class TypedPublisher:
    """Publishes one topic's model, numbering messages with its own ``seq``."""

    def __init__(self, session: zenoh.Session, topic: Topic) -> None:
        self.topic = topic
        self._pub = session.declare_publisher(
            topic.key,
            encoding=ENCODING,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._seq = 0
        self._lock = threading.Lock()
        #: puts made while no subscriber matched (Zenoh drops them: no route, e.g. the router is down)
        self.unmatched_puts = 0
        #: topics with ``hold_unmatched_s``: (deadline, payload) of puts waiting for a subscriber
        self._held: collections.deque[tuple[float, bytes]] = collections.deque()
        self._matched = threading.Event()
        self._listener = self._pub.declare_matching_listener(self._on_matching)
        if self._pub.matching_status.matching:
            self._matched.set()

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        if status.matching:
            self._matched.set()
            if self._held:  # not on Zenoh's callback thread
                threading.Thread(target=self._release_held, name=f"held {self.topic.key}", daemon=True).start()
        else:
            self._matched.clear()

    def _release_held(self) -> None:
        """Send the held puts still within their time (a subscriber matches now); drop the others."""
        with self._lock:
            now = time.monotonic()
            while self._held:
                deadline, payload = self._held.popleft()
                if deadline >= now and self._matched.is_set():
                    self._pub.put(payload)
                else:
                    self.unmatched_puts += 1

    def publish(self, msg: Message) -> Message:
        """Stamp ``seq`` and send. Returns the message as sent."""
        if not isinstance(msg, self.topic.model):
            raise TypeError(f"{self.topic.key} carries {self.topic.model.__name__}, not {type(msg).__name__}")
        with self._lock:
            msg.seq = self._seq
            self._seq += 1
            if not self._matched.is_set() and self.topic.hold_unmatched_s > 0:
                # an answer whose asker's subscription may still be on its way: held until it matches
                now = time.monotonic()
                while self._held and self._held[0][0] < now:
                    self._held.popleft()
                    self.unmatched_puts += 1
                self._held.append((now + self.topic.hold_unmatched_s, encode(msg)))
                if self._matched.is_set():  # matched meanwhile, and its callback saw nothing held
                    while self._held:
                        self._pub.put(self._held.popleft()[1])
                return msg
            if not self._matched.is_set():
                self.unmatched_puts += 1
            self._pub.put(encode(msg))
        return msg

    def put_raw(self, payload: bytes) -> None:
        """Send a payload as recorded (replay): no validation, ``seq`` untouched."""
        if not self._matched.is_set():
            self.unmatched_puts += 1
        self._pub.put(payload)

    @property
    def matching(self) -> bool:
        return self._matched.is_set()

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Block until at least one subscriber matches (Zenoh drops puts sent before that)."""
        return self._matched.wait(timeout_s)

    def close(self) -> None:
        try:
            self._listener.undeclare()
            self._pub.undeclare()
        except zenoh.ZError:
            pass


_STOP = object()


class Inbox:
    """An unbounded FIFO of ``(topic, message)`` fed by several subscriptions in arrival order.

    Never drops: a slow consumer only makes the queue longer. ``processed`` counts messages
    whose handling finished (the replay comparison waits on it).
    """

    def __init__(self) -> None:
        # queue.Queue, not SimpleQueue: on CPython 3.11 a signal arriving during
        # SimpleQueue.get(timeout=...) can leave that call blocked for good, so a service
        # idling in its inbox loop never saw SIGINT's stop (tests/foundation/test_foundation_signals.py)
        self._queue: queue.Queue[Any] = queue.Queue()
        self.received = 0
        self.processed = 0
        self._closed = False
        self._lock = threading.Lock()

    def put(self, topic: Topic, msg: Message) -> None:
        with self._lock:
            self.received += 1
        self._queue.put((topic, msg))

    def close(self) -> None:
        self._closed = True
        self._queue.put(_STOP)

    def get(self, timeout_s: float | None = None) -> tuple[Topic, Message] | None:
        """The next message, or ``None`` on timeout or after :meth:`close`."""
        try:
            item = self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None
        if item is _STOP:
            self._queue.put(_STOP)  # stay closed for other readers
            return None
        return item

    def done(self) -> None:
        """Mark the last message returned by :meth:`get` as handled."""
        with self._lock:
            self.processed += 1

    def backlog(self) -> int:
        """Messages received and not yet handled."""
        with self._lock:
            return self.received - self.processed

    def messages(self, stop: threading.Event, poll_s: float = 0.1, *, drain_on_stop: bool = True) -> Iterator[tuple[Topic, Message]]:
        """Yield messages in arrival order until ``stop`` is set or the inbox is closed; each
        counts as processed when the consumer asks for the next one.

        With ``drain_on_stop`` the messages already queued when ``stop`` is seen are still
        handed out (a service stopped after its producers handles everything it was sent,
        so a recording holds the outputs of every recorded input); later arrivals are not.
        """
        while not stop.is_set():
            item = self.get(poll_s)
            if item is None:
                if self._closed:
                    return
                continue
            yield item
            self.done()
        if not drain_on_stop:
            return
        for _ in range(self.backlog()):
            item = self.get(0)
            if item is None:
                return
            yield item
            self.done()


class Node:
    """A service's presence on the bus. Use as a context manager; :meth:`close` tears down
    subscribers, then publishers, then the liveliness token, then the session."""

    def __init__(self, service: str, cfg: BusConfig | None = None, *, instance: str | None = None) -> None:
        self.service = service
        self.cfg = cfg or BusConfig()
        self.instance = instance or uuid.uuid4().hex[:8]
        self.session = open_session(self.cfg, service=service)
        self.invalid = ValidationCounter()
        self._subscribers: list[Any] = []
        self._publishers: list[TypedPublisher] = []
        self._queryables: list[Any] = []
        self._inboxes: list[Inbox] = []
        self._closed = False
        self._token = self.session.liveliness().declare_token(alive_key(service, self.instance))
        self._stats_key = control_key(service, f"{self.instance}/stats")
        self._queryables.append(self.session.declare_queryable(self._stats_key, self._answer_stats))
        log.debug("%s/%s joined the bus (zid %s)", service, self.instance, self.session.zid())

    # ------------------------------------------------------------------ publishing
    def publisher(self, topic: Topic) -> TypedPublisher:
        pub = TypedPublisher(self.session, topic)
        self._publishers.append(pub)
        return pub

    # ------------------------------------------------------------------ subscribing
    def subscribe(self, topic: Topic, callback: Callable[[Topic, Message], None]) -> None:
        """Call ``callback(topic, msg)`` for every valid message on ``topic`` (on a Zenoh thread)."""

        def on_sample(sample: zenoh.Sample) -> None:
            msg = decode(topic, sample.payload.to_bytes(), self.invalid)
            if msg is not None:
                callback(topic, msg)

        self._subscribers.append(self.session.declare_subscriber(topic.key, on_sample))

    def subscribe_raw(self, key_expr: str, callback: Callable[[str, bytes], None]) -> None:
        """Call ``callback(key, payload)`` for every sample under ``key_expr``, unvalidated."""

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        self._subscribers.append(self.session.declare_subscriber(key_expr, on_sample))

    def watch_liveliness(self, key_expr: str, callback: Callable[[zenoh.Sample], None], *, history: bool = True) -> None:
        """Call ``callback(sample)`` (kind PUT or DELETE) as liveliness tokens under ``key_expr``
        appear and disappear; with ``history`` the tokens alive now come first, as PUTs."""
        self._subscribers.append(self.session.liveliness().declare_subscriber(key_expr, callback, history=history))

    def inbox(self, topics: Iterable[Topic]) -> Inbox:
        """One ordered queue fed by subscriptions to every topic in ``topics``.

        A single wildcard subscription feeds it, so samples keep the order in which the
        session received them even across keys.
        """
        inbox = Inbox()
        wanted = {t.key: t for t in topics}

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            topic = wanted.get(key)
            if topic is None:
                return
            msg = decode(topic, sample.payload.to_bytes(), self.invalid)
            if msg is not None:
                inbox.put(topic, msg)

        self._subscribers.append(self.session.declare_subscriber(ALL_TOPICS, on_sample))
        self._inboxes.append(inbox)
        return inbox

    def track_inbox(self, inbox: Any) -> None:
        """Count ``inbox`` (anything with ``received``, ``processed`` and ``close()``) in this
        node's stats, for a service that queues raw samples itself (the recorder)."""
        self._inboxes.append(inbox)

    # ------------------------------------------------------------------ control
    def stats(self) -> dict[str, Any]:
        """What ``lfd status --stats`` shows for this process."""
        return {
            "service": self.service,
            "instance": self.instance,
            "received": sum(i.received for i in self._inboxes),
            "processed": sum(i.processed for i in self._inboxes),
            "invalid": dict(self.invalid.counts),
            "oversized": dict(self.invalid.oversized),
            "unmatched_puts": {p.topic.key: p.unmatched_puts for p in self._publishers if p.unmatched_puts},
        }

    def _answer_stats(self, query: zenoh.Query) -> None:
        # On this instance's own key, not the query's (a wildcard): replies on one key are
        # consolidated into one, so several instances of a service would look like one.
        query.reply(self._stats_key, json.dumps(self.stats()).encode())

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Block until the router has taken every message this session has put so far.

        Zenoh drops what is still queued in a session when it closes, so a process that
        publishes and exits (replay) would lose its last messages. A query travels behind the
        puts on the same link at the same priority, and the router answers it only after it
        has dispatched them. Asks the router's stats queryable (``services.router`` is a
        :class:`Node`), falling back to a liveliness query for another router. ``False`` on
        timeout.
        """
        if self.cfg.mode != "client":
            return True
        replies = list(self.session.get(control_key("router", "*/stats"), timeout=timeout_s))
        if any(r.ok is not None for r in replies):
            return True
        replies = list(self.session.liveliness().get(alive_key(self.service, self.instance), timeout=timeout_s))
        return any(r.ok is not None for r in replies)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._publishers:
            try:
                self.flush()
            except zenoh.ZError:
                pass
        for inbox in self._inboxes:
            inbox.close()
        for entity in self._subscribers + self._queryables:
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass
        for pub in self._publishers:
            pub.close()
        try:
            self._token.undeclare()
        except zenoh.ZError:
            pass
        self.session.close()
        if self.invalid.total():
            log.info("%s: %d invalid payloads dropped: %s", self.service, self.invalid.total(), dict(self.invalid.counts))

    def __enter__(self) -> "Node":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def live_processes(session: zenoh.Session, timeout_s: float = 1.0) -> list[tuple[str, str]]:
    """``(service, instance)`` of every process that holds a liveliness token."""
    found: set[tuple[str, str]] = set()
    prefix = ALIVE_PREFIX
    for reply in session.liveliness().get(f"{prefix}/**", timeout=timeout_s):
        if reply.ok is None:
            continue
        parts = str(reply.ok.key_expr)[len(prefix) + 1 :].split("/")
        if len(parts) >= 2:
            found.add((parts[0], parts[1]))
    return sorted(found)


def query_stats(session: zenoh.Session, service: str, timeout_s: float = 1.0) -> list[dict[str, Any]]:
    """Stats (received/processed/invalid) of every live instance of ``service``."""
    out = []
    replies = session.get(control_key(service, "*/stats"), timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is not None:
            out.append(json.loads(reply.ok.payload.to_bytes()))
    return out


def known_topic(key: str) -> Topic | None:
    return BY_KEY.get(key)
