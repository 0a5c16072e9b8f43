"""Fixtures shared by every test folder: a private Zenoh router on a free loopback port."""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterable, Iterator

import pytest

from tools.local_bus import PrivateRouter


@pytest.fixture(scope="session")
def router_endpoint() -> Iterator[str]:
    """Endpoint of a router private to this test session (also exported as LFD_ROUTER)."""
    with PrivateRouter() as router:
        previous = os.environ.get("LFD_ROUTER")
        os.environ["LFD_ROUTER"] = router.endpoint
        try:
            yield router.endpoint
        finally:
            if previous is None:
                os.environ.pop("LFD_ROUTER", None)
            else:
                os.environ["LFD_ROUTER"] = previous


def interrupt(proc: subprocess.Popen, timeout_s: float = 30.0) -> int:
    """SIGINT a service subprocess and return its exit code (kill it, and raise, if it hangs)."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise


def wait_until_taking_everything(node, services: Iterable[str], timeout_s: float = 60.0) -> int:
    """Block until every one of ``services`` (the recorder, the viewer: processes that
    subscribe to every topic with one wildcard subscription) has received a probe LogLine
    published by ``node``, so later messages on any topic reach them. A liveliness token or
    one matching subscriber says nothing about the others; this waits on the receipt itself.
    Returns how many probes were published (each is recorded like any message)."""
    import time

    from schemas import topics
    from schemas.messages import LogLine
    from services.bus.node import query_stats

    wanted = set(services)
    pub = node.publisher(topics.LOG)
    deadline = time.monotonic() + timeout_s
    sent = 0
    waiting = wanted
    while time.monotonic() < deadline:
        pub.publish(LogLine(stamp_ns=0, service="test", level="INFO", logger="probe", message="probe"))
        sent += 1
        received = {s: sum(e["received"] for e in query_stats(node.session, s, timeout_s=1.0)) for s in wanted}
        waiting = {s for s, n in received.items() if n == 0}
        if not waiting:
            return sent
    raise AssertionError(f"{sorted(waiting)} received none of {sent} probes in {timeout_s} s")


def wait_processed(node, service: str, count: int, timeout_s: float = 60.0) -> None:
    """Block until ``service`` reports (its stats queryable) at least ``count`` messages
    handled: what it was sent has arrived and been dealt with, whatever the machine's load."""
    import time

    from services.bus.node import query_stats

    deadline = time.monotonic() + timeout_s
    processed = None
    while time.monotonic() < deadline:
        stats = query_stats(node.session, service, timeout_s=1.0)
        processed = sum(e["processed"] for e in stats) if stats else None
        if processed is not None and processed >= count:
            return
    raise AssertionError(f"{service} processed {processed} of {count} messages in {timeout_s} s")
