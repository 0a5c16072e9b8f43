"""A topic with ``hold_unmatched_s`` (the teleop acknowledgements): a put made before any
subscriber matches is held and delivered once one does, within that time, and dropped (and
counted) after it. Two sessions through the private router."""

from __future__ import annotations

import dataclasses
import queue
import time

from schemas import messages as m
from schemas import topics as T
from services.bus import BusConfig, Node


def _ack(n: int) -> m.TeleopAck:
    return m.TeleopAck(stamp_ns=n, event_id=f"e{n}", kind="stop", service="executor", accepted=True, detail=str(n))


def _wait_unmatched(pub, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while pub.matching and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not pub.matching, "a subscriber still matches"


def test_an_answer_put_before_its_asker_subscribed_arrives_once_it_has(router_endpoint):
    cfg = BusConfig(connect=[router_endpoint])
    topic = dataclasses.replace(T.TELEOP_ACK, hold_unmatched_s=5.0)
    with Node("executor", cfg) as service, Node("teleop", cfg) as asker:
        pub = service.publisher(topic)
        _wait_unmatched(pub)
        pub.publish(_ack(1))  # nobody listens yet: held
        got: queue.Queue = queue.Queue()
        asker.subscribe(topic, lambda _t, msg: got.put(msg))
        assert pub.wait_for_subscribers(10.0)
        assert got.get(timeout=10.0).event_id == "e1"
        assert pub.unmatched_puts == 0


def test_a_held_answer_is_dropped_and_counted_after_its_time(router_endpoint):
    cfg = BusConfig(connect=[router_endpoint])
    topic = dataclasses.replace(T.TELEOP_ACK, hold_unmatched_s=0.2)
    with Node("executor", cfg) as service, Node("teleop", cfg) as asker:
        pub = service.publisher(topic)
        _wait_unmatched(pub)
        pub.publish(_ack(1))
        time.sleep(0.5)
        got: queue.Queue = queue.Queue()
        asker.subscribe(topic, lambda _t, msg: got.put(msg))
        assert pub.wait_for_subscribers(10.0)
        pub.publish(_ack(2))  # matched: sent at once
        assert got.get(timeout=10.0).event_id == "e2", "the expired answer is not delivered"
        deadline = time.monotonic() + 5.0
        while pub.unmatched_puts < 1 and time.monotonic() < deadline:  # counted by the release on the match
            time.sleep(0.05)
        assert got.empty() and pub.unmatched_puts == 1
