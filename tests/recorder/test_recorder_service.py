"""The recorder as a subprocess on a private router: SIGINT, SIGKILL, malformed payloads."""

from __future__ import annotations

import bisect
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from schemas import topics as T
from schemas.messages import Clock, TeleopEvent
from services.bus import BusConfig, Node, query_stats
from services.recorder.config import FLUSH_PERIOD_MAX_S
from services.recording import McapReadError, read_file, read_recording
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


class SteadyPublisher(threading.Thread):
    """Publishes clocks at ``rate_hz`` (stamp = index) until ``stop``, logging when each was published.

    ``published_ns[i]`` is the monotonic time (ns) at which ``publish`` of message ``i`` returned;
    ``spanned`` is set once the log covers ``span_ns``.
    """

    def __init__(self, publisher, *, rate_hz: float, span_ns: int, stop: threading.Event) -> None:
        super().__init__(name="steady-publisher", daemon=True)
        self._publisher = publisher
        self._period_ns = int(1e9 / rate_hz)
        self._span_ns = span_ns
        self._stop_publishing = stop
        self.published_ns: list[int] = []
        self._changed = threading.Condition()
        self.spanned = threading.Event()

    def run(self) -> None:
        next_ns = time.monotonic_ns()
        while not self._stop_publishing.is_set():
            self._publisher.publish(Clock(stamp_ns=len(self.published_ns), control_period_ns=self._period_ns))
            now_ns = time.monotonic_ns()
            with self._changed:
                self.published_ns.append(now_ns)
                self._changed.notify_all()
            if now_ns - self.published_ns[0] >= self._span_ns:
                self.spanned.set()
            next_ns += self._period_ns
            self._stop_publishing.wait(max(0, next_ns - time.monotonic_ns()) / 1e9)  # the pace of the stream, not a sync

    def count_published_before(self, t_ns: int) -> int:
        with self._changed:
            return bisect.bisect_left(self.published_ns, t_ns)

    def wait_published(self, count: int, timeout_s: float) -> bool:
        """Block until ``count`` messages were published."""
        with self._changed:
            return self._changed.wait_for(lambda: len(self.published_ns) >= count, timeout_s)


class RecorderTokens:
    """The first recorder instance whose liveliness token appears, and when that token disappears."""

    def __init__(self) -> None:
        self.instance: str | None = None
        self.joined = threading.Event()
        self.gone = threading.Event()

    def on_token(self, sample: zenoh.Sample) -> None:
        instance = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT and self.instance is None:
            self.instance = instance
            self.joined.set()
        elif sample.kind == zenoh.SampleKind.DELETE and instance == self.instance:
            self.gone.set()


def wait_recorder_took_what_is_due(node, proc, tokens: RecorderTokens, feeder: SteadyPublisher, bound_ns: int) -> None:
    """Until the recorder's stats say it took every message published more than ``bound_ns`` ago
    (asking again each time the stream moves on)."""
    deadline_s = time.monotonic() + 60
    while True:
        assert proc.poll() is None and time.monotonic() < deadline_s, "the recorder exited or never caught up"
        seen = len(feeder.published_ns)
        due = feeder.count_published_before(time.monotonic_ns() - bound_ns)
        stats = [s for s in query_stats(node.session, "recorder", timeout_s=1.0) if s["instance"] == tokens.instance]
        if stats and stats[0]["processed"] >= due:
            return
        feeder.wait_published(seen + 1, 1.0)


def wait_until_just_before_the_next_flush(path: Path, feeder: SteadyPublisher, bound_ns: int) -> None:
    """Return when the file on disk is at its stalest: 90 % of the flush period after its last
    growth, or once it has not grown for 1.25 bounds (the recorder broke its promise, and the
    messages of that quarter of a bound are due but not on disk).

    The file grows when the recorder flushes (one flush may show as several growths close
    together, so the period is the longest gap seen between two growths); its size is looked at
    each time the stream moves on. A kill at a fixed delay after the stream started lands at a
    fixed phase of the recorder's flush schedule (just after a flush, it turned out), where even
    a recorder that flushes far too rarely loses nothing that is due.
    """
    growths_ns: list[int] = []
    size = path.stat().st_size
    watch_start_ns = time.monotonic_ns()
    while True:
        assert feeder.wait_published(len(feeder.published_ns) + 1, 30), "the publisher stalled"
        now_ns = time.monotonic_ns()
        if path.stat().st_size != size:
            size = path.stat().st_size
            growths_ns.append(now_ns)
        since_growth_ns = now_ns - (growths_ns[-1] if growths_ns else watch_start_ns)
        if since_growth_ns >= 1.25 * bound_ns:
            return
        gaps_ns = [later - earlier for earlier, later in zip(growths_ns, growths_ns[1:])]
        if len(gaps_ns) >= 2 and since_growth_ns >= 0.9 * max(gaps_ns):
            return


def test_sigkill_mid_stream_keeps_everything_published_more_than_the_flush_bound_before(endpoint, node, tmp_path):
    """The recorder's promise (``FLUSH_PERIOD_MAX_S``): a SIGKILL loses at most about the last second.

    A publisher streams clocks at a steady rate; the recorder, at its default flush period, is
    killed mid-stream, just before it would flush again. Every message published more than the
    bound before the kill must be in the file on disk, read back with the salvaging reader.
    Each step waits for an event, never for a fixed time: the recorder's liveliness token, the
    publisher matching its subscription, the stream covering three bounds, the recorder's stats
    saying it took every message already older than a bound (a loaded machine makes the test
    wait longer, it cannot reorder it), the file growing (flushes), the process' exit, its
    token's disappearance and a message published after the kill.
    """
    bound_ns = int(FLUSH_PERIOD_MAX_S * 1e9)
    path = tmp_path / "killed.mcap"
    tokens = RecorderTokens()
    token_sub = node.session.liveliness().declare_subscriber(f"{T.ALIVE_PREFIX}/recorder/**", tokens.on_token)
    proc = start_recorder(endpoint, tmp_path, "killed")
    stop_publishing = threading.Event()
    try:
        assert tokens.joined.wait(60), "the recorder never joined the bus"
        feeder = SteadyPublisher(matched_publisher(node, T.CLOCK), rate_hz=500.0, span_ns=3 * bound_ns, stop=stop_publishing)
        feeder.start()
        assert feeder.spanned.wait(60), "the publisher never streamed for three flush bounds"
        wait_recorder_took_what_is_due(node, proc, tokens, feeder, bound_ns)
        wait_until_just_before_the_next_flush(path, feeder, bound_ns)
        kill_ns = time.monotonic_ns()
        proc.kill()
        proc.wait(30)
        assert tokens.gone.wait(30), "the router never saw the killed recorder leave"
        published_at_kill = feeder.count_published_before(kill_ns)
        assert feeder.wait_published(published_at_kill + 1, 30), "the publisher stopped before the kill"
    finally:
        stop_publishing.set()
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
        token_sub.undeclare()
    feeder.join(30)

    due = feeder.count_published_before(kill_ns - bound_ns)
    assert due > 0
    try:
        rec = read_recording(path)
    except McapReadError as exc:
        pytest.fail(f"none of the {due} messages published more than {FLUSH_PERIOD_MAX_S:g} s before the kill is on disk: {exc}")
    assert not rec.reports[0].finished  # no summary, no footer: the recorder was killed
    stamps = [Clock.model_validate_json(m.data).stamp_ns for m in rec.messages if m.topic == T.CLOCK.key]
    assert stamps == list(range(len(stamps)))  # a prefix of what was published: in order, no holes
    assert len(stamps) >= due, (
        f"{due - len(stamps)} of the {due} messages published more than {FLUSH_PERIOD_MAX_S:g} s before the kill "
        f"are not in the file; the oldest of them was published "
        f"{(kill_ns - feeder.published_ns[len(stamps)]) * 1e-9:.3f} s before it"
    )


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
