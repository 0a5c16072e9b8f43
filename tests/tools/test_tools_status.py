"""`lfd status` on a real router: it lists the processes holding a liveliness token (not
itself), with --stats their message counts, and forgets a process once its token is gone."""

from __future__ import annotations

import json
import time

from schemas import messages as m
from schemas import topics as T
from services.bus.config import BusConfig
from services.bus.node import Node, live_processes
from tools.cli import main


def _status(endpoint: str, capsys, *flags: str) -> str:
    assert main(["status", "--connect", endpoint, *flags]) == 0
    return capsys.readouterr().out


def _wait(condition, what: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"{what} within {timeout_s:.0f} s")


def test_status_lists_live_services_with_their_counts(router_endpoint, capsys):
    cfg = BusConfig(connect=[router_endpoint])
    with Node("segmenter", cfg, instance="seg-a") as segmenter, Node("perception", cfg, instance="per-b"), \
            Node("test-status-feeder", cfg) as feeder:
        inbox = segmenter.inbox([T.TELEOP_EVENT])
        pub = feeder.publisher(T.TELEOP_EVENT)
        assert pub.wait_for_subscribers(20.0)
        for i in range(3):
            pub.publish(m.TeleopEvent(stamp_ns=i, kind="stop"))
        _wait(lambda: inbox.received == 3, "the segmenter node did not receive the 3 events")
        assert inbox.get(1.0) is not None
        inbox.done()  # one of them handled

        doc = json.loads(_status(router_endpoint, capsys, "--json", "--stats"))
        rows = {(r["service"], r["instance"]): r for r in doc}
        assert ("segmenter", "seg-a") in rows and ("perception", "per-b") in rows
        assert not any(service == "status" for service, _ in rows), "status does not list itself"
        seg = rows[("segmenter", "seg-a")]["stats"]
        assert (seg["service"], seg["instance"], seg["received"], seg["processed"], seg["invalid"]) == ("segmenter", "seg-a", 3, 1, {})
        assert rows[("perception", "per-b")]["stats"]["received"] == 0

        text = _status(router_endpoint, capsys, "--stats")
        line = next(line for line in text.splitlines() if line.startswith("segmenter"))
        assert line.split() == ["segmenter", "seg-a", "received", "3", "processed", "1", "invalid", "0"]
        plain = _status(router_endpoint, capsys)
        assert any(line.split() == ["perception", "per-b"] for line in plain.splitlines())
        # without --json --stats no stats are asked for
        assert all("stats" not in r for r in json.loads(_status(router_endpoint, capsys, "--json")))

    with Node("test-status-probe", cfg) as probe:
        _wait(lambda: not {("segmenter", "seg-a"), ("perception", "per-b")} & set(live_processes(probe.session)),
              "the closed nodes' tokens did not disappear")
    doc = json.loads(_status(router_endpoint, capsys, "--json"))
    assert not {("segmenter", "seg-a"), ("perception", "per-b")} & {(r["service"], r["instance"]) for r in doc}


def test_status_without_a_router_is_a_clear_error(capsys):
    from tools.local_bus import free_loopback_port

    assert main(["status", "--connect", f"tcp/127.0.0.1:{free_loopback_port()}"]) == 1
    assert "lfd status:" in capsys.readouterr().err
