"""`serve`'s journal is write-ahead: ``after_each`` runs after an input is handled and before
any of its outputs is published. Whoever sees an output may kill the service at once (the
planner restart test does), and a restarted service must find the state that output implies."""

from __future__ import annotations

import queue
import threading

from schemas import messages as m
from schemas import topics as T
from services.bus import BusConfig, Node
from services.bus.node import TypedPublisher
from services.bus.serve import serve


def test_the_journal_is_written_before_the_outputs_are_published(router_endpoint, monkeypatch):
    events: list[str] = []
    real_publish = TypedPublisher.publish

    def publish(self, msg):
        if isinstance(msg, m.PlannerStatus):
            events.append(f"publish {msg.detail}")
        return real_publish(self, msg)

    monkeypatch.setattr(TypedPublisher, "publish", publish)

    def handle(msg):
        if isinstance(msg, m.TeleopEvent):
            yield T.PLANNER_STATUS, m.PlannerStatus(stamp_ns=msg.stamp_ns, state="running", detail=f"e{msg.stamp_ns}")

    stop = threading.Event()
    cfg = BusConfig(connect=[router_endpoint])
    service = threading.Thread(
        target=serve, args=("planner", cfg, handle), kwargs={"stop": stop, "after_each": lambda: events.append("journal")}, daemon=True
    )
    got: queue.Queue = queue.Queue()
    with Node("teleop", cfg) as node:
        node.subscribe(T.PLANNER_STATUS, lambda _t, msg: got.put(msg))
        pub = node.publisher(T.TELEOP_EVENT)
        service.start()
        try:
            assert pub.wait_for_subscribers(30.0), "the served planner never subscribed"
            for n in (1, 2):
                pub.publish(m.TeleopEvent(stamp_ns=n, kind="replay_task"))
                assert got.get(timeout=30.0).detail == f"e{n}"
        finally:
            stop.set()
            service.join(30.0)
    assert events[:4] == ["journal", "publish e1", "journal", "publish e2"], events
