"""The recorder as a subprocess on a private router: SIGINT, SIGKILL, malformed payloads."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import topics as T
from schemas.messages import Clock, TeleopEvent
from services.bus import BusConfig, Node, query_stats
from services.recording import read_file, read_recording
from tools.local_bus import REPO_ROOT, PrivateRouter


@pytest.fixture(scope="module")
def endpoint() -> Iterator[str]:
    with PrivateRouter() as router:
        yield router.endpoint


@pytest.fixture()
def node(endpoint: str) -> Iterator[Node]:
    with Node("test", BusConfig(connect=[endpoint])) as n:
        yield n


def start_recorder(endpoint: str, out: Path, session: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "services.recorder", "--connect", endpoint, "--out", str(out), "--session", session, *extra],
        cwd=REPO_ROOT,
        stderr=subprocess.PIPE,
    )


def wait_recorder_stats(node: Node, proc: subprocess.Popen, *, processed: int, timeout_s: float = 60) -> dict:
    """Poll the recorder's stats queryable until it has processed ``processed`` samples."""
    deadline = time.monotonic() + timeout_s
    stats: list[dict] = []
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else "recorder exited"
        stats = query_stats(node.session, "recorder", timeout_s=1.0)
        if stats and stats[0]["processed"] >= processed:
            return stats[0]
        time.sleep(0.05)
    raise AssertionError(f"recorder stats never reached {processed}: {stats}")


def matched_publisher(node: Node, topic: T.Topic):
    pub = node.publisher(topic)
    assert pub.wait_for_subscribers(30.0), "the recorder never subscribed"
    return pub


def test_sigint_finishes_the_file_and_malformed_payloads_are_dropped(endpoint, node, tmp_path):
    proc = start_recorder(endpoint, tmp_path, "clean")
    try:
        clock = matched_publisher(node, T.CLOCK)
        events = matched_publisher(node, T.TELEOP_EVENT)
        for i in range(300):
            clock.publish(Clock(stamp_ns=i * 1000, control_period_ns=1000))
            if i % 100 == 0:
                events.publish(TeleopEvent(stamp_ns=i * 1000, kind="stop"))
                node.session.put(T.TELEOP_EVENT.key, b'{"stamp_ns": 1, "kind": "explode"}')  # invalid
                node.session.put(T.CLOCK.key, b"\x00\x01 not json")  # invalid
        node.session.put(T.control_key("test", "not-a-topic"), b"ignored")  # under lfd/**, not a topic
        stats = wait_recorder_stats(node, proc, processed=309)
        assert stats["invalid"] == {T.TELEOP_EVENT.key: 3, T.CLOCK.key: 3}
        assert proc.poll() is None  # still alive
    finally:
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(30)
    assert rc == 0, proc.stderr.read().decode()
    path = tmp_path / "clean.mcap"
    msgs, _, report = read_file(path)
    assert report.finished and report.intact
    assert [m.topic for m in msgs].count(T.CLOCK.key) == 300
    assert [m.topic for m in msgs].count(T.TELEOP_EVENT.key) == 3
    assert [Clock.model_validate_json(m.data).stamp_ns for m in msgs if m.topic == T.CLOCK.key] == [
        i * 1000 for i in range(300)
    ]
    with open(path, "rb") as fh:  # the official reader finds a complete summary
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics.message_count == 303


def test_sigkill_loses_at_most_the_last_second(endpoint, node, tmp_path):
    proc = start_recorder(endpoint, tmp_path, "killed", "--flush-s", "0.5")
    clock = matched_publisher(node, T.CLOCK)
    sent = 0
    for _ in range(2000):
        clock.publish(Clock(stamp_ns=sent, control_period_ns=1))
        sent += 1
    settled = wait_recorder_stats(node, proc, processed=sent)["processed"]
    # keep publishing while more than a flush period passes, then kill mid-stream
    stop = threading.Event()

    def keep_publishing() -> None:
        nonlocal sent
        while not stop.is_set():
            clock.publish(Clock(stamp_ns=sent, control_period_ns=1))
            sent += 1
            time.sleep(0.0005)

    feeder = threading.Thread(target=keep_publishing)
    feeder.start()
    try:
        time.sleep(1.5)  # the subject under test is time: everything older than 1 s must be on disk
        proc.kill()
        proc.wait(10)
    finally:
        stop.set()
        feeder.join()
    rec = read_recording(tmp_path / "killed.mcap")
    report = rec.reports[0]
    assert not report.finished
    stamps = [Clock.model_validate_json(m.data).stamp_ns for m in rec.messages]
    assert stamps == list(range(len(stamps)))  # a prefix of what was sent, no holes
    assert len(stamps) >= settled  # everything received more than a second before the kill


def test_bad_session_id_is_a_one_line_error(endpoint, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "services.recorder", "--connect", endpoint, "--out", str(tmp_path), "--session", "../x"],
        cwd=REPO_ROOT,
        capture_output=True,
        timeout=60,
    )
    assert proc.returncode == 2
    err = proc.stderr.decode().strip()
    assert "cannot name a file" in err and "Traceback" not in err


def test_unreachable_router_is_a_one_line_error(tmp_path):
    from tools.local_bus import free_loopback_port

    proc = subprocess.run(
        [sys.executable, "-m", "services.recorder", "--connect", f"tcp/127.0.0.1:{free_loopback_port()}", "--out", str(tmp_path)],
        cwd=REPO_ROOT,
        capture_output=True,
        timeout=60,
    )
    assert proc.returncode == 1
    assert "cannot reach the Zenoh router" in proc.stderr.decode() and "Traceback" not in proc.stderr.decode()


def test_lfd_record_runs_the_recorder_alone(endpoint, node, tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "record", "--connect", endpoint, "--out", str(tmp_path), "--session", "cli"],
        cwd=REPO_ROOT,
        stderr=subprocess.PIPE,
    )
    try:
        events = matched_publisher(node, T.TELEOP_EVENT)
        for i in range(10):
            events.publish(TeleopEvent(stamp_ns=i, kind="demo_start" if i == 0 else "stop"))
        wait_recorder_stats(node, proc, processed=10)
    finally:
        proc.send_signal(signal.SIGTERM)  # what `docker compose stop` sends
        rc = proc.wait(30)
    assert rc == 0
    msgs, _, report = read_file(tmp_path / "cli.mcap")
    assert report.finished and len(msgs) == 10
