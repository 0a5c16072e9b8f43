"""The loop shared by services whose logic is a core ``handle(msg) -> [(topic, msg), ...]``."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable

from schemas.base import Message
from schemas.topics import Topic, consumed_by, produced_by
from services.bus.config import BusConfig
from services.bus.node import Node

log = logging.getLogger(__name__)

Handler = Callable[[Message], Iterable[tuple[Topic, Message]]]


def serve(
    service: str,
    bus: BusConfig,
    handle: Handler,
    *,
    stop: threading.Event,
    on_start: Callable[[], Iterable[tuple[Topic, Message]]] | None = None,
    after_each: Callable[[], None] | None = None,
    start_wait_s: float = 5.0,
) -> None:
    """Feed ``service``'s inputs (from the topic table), in bus order on this thread, to
    ``handle`` and publish what it returns, until ``stop`` is set.

    ``on_start`` returns messages to publish once, first (a restarted service's report of what
    it lost), each after waiting up to ``start_wait_s`` for a subscriber; ``after_each`` runs
    after every input is handled and before its outputs are published (a write-ahead journal:
    whoever sees an output may kill the service at once, and the journal already holds it)."""
    with Node(service, bus) as node:
        publishers = {t.key: node.publisher(t) for t in produced_by(service)}
        inbox = node.inbox(consumed_by(service))
        if on_start is not None:
            for topic, out in on_start():
                publishers[topic.key].wait_for_subscribers(start_wait_s)
                publishers[topic.key].publish(out)
        log.info("%s ready", service)
        for _topic, msg in inbox.messages(stop):
            outputs = list(handle(msg))
            if after_each is not None:
                after_each()
            for topic, out in outputs:
                publishers[topic.key].publish(out)
    log.info("%s stopped", service)
