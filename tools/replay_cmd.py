"""`lfd replay FILE... [--topics KEY...] [--into SERVICE] [--rate R] [--start S] [--loop] [--compare]`

Publishes a recorded session back onto the bus, in log order, without dropping anything.
Before the first message it waits until every replayed topic has a subscriber (Zenoh drops
puts nobody listens to). ``--into SERVICE`` replays exactly the topics that service consumes.

``--into SERVICE --compare`` checks the determinism contract: it starts a fresh instance of the
service (on a private router, unless ``--connect`` names one), feeds it the recorded inputs,
waits until the service has processed all of them, and compares what it published with the
outputs recorded in the file, field for field (wall-clock fields excluded). Exit 0 when they
are identical, 1 with a readable diff, 2 when the replay itself fails (bad file, unknown topic
or service, the service did not start or process its inputs). Only topics the service is the sole producer of are
compared (the recording cannot tell several producers of one topic apart).
"""

from __future__ import annotations

import argparse
import logging
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

import zenoh

from schemas.topics import ALIVE_PREFIX, SERVICES, Topic, UnknownTopicError, consumed_by, produced_by
from services.bus.cli import add_bus_args, bus_config_from_args
from services.bus.config import BusConfig
from services.bus.errors import BusError
from services.bus.node import Node, TypedPublisher, live_processes, query_stats
from services.bus.signals import stop_on_signals
from services.recording import McapReadError, Recording, read_recording
from services.recording.layout import SESSION_METADATA
from tools.local_bus import REPO_ROOT, PrivateRouter
from tools.replay import Replayer, ReplayError, ReplayItem, build_items, compare_outputs, not_recorded_fields, select_topics, topics_after

log = logging.getLogger("replay")

#: differences printed before "... and N more"
MAX_DIFF_LINES = 40


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE", help="MCAP file(s) of one session, in order")
    parser.add_argument("--topics", nargs="+", metavar="KEY", help="replay only these topic keys")
    parser.add_argument("--into", metavar="SERVICE", help=f"replay what SERVICE consumes ({', '.join(SERVICES)})")
    parser.add_argument(
        "--rate", type=float, metavar="R", help="R x recorded sim-time speed; 0 = as fast as consumers take them "
        "(default 1, or 0 with --compare)"
    )
    parser.add_argument("--start", type=float, default=0.0, metavar="S", help="skip the first S seconds of sim time")
    parser.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    parser.add_argument("--wait-s", type=float, default=10.0, metavar="S", help="how long to wait for subscribers")
    cmp = parser.add_argument_group("compare (with --into)")
    cmp.add_argument("--compare", action="store_true", help="run a fresh SERVICE and compare its outputs")
    cmp.add_argument(
        "--service-cmd", metavar="CMD", help="command line of the service instead of `python -m services.SERVICE` "
        "(`--connect ENDPOINT` is appended)"
    )
    cmp.add_argument("--timeout-s", type=float, default=120.0, metavar="S", help="give up waiting for the service")
    cmp.add_argument("--quiet-s", type=float, default=0.5, metavar="S", help="no new output for this long = done")
    add_bus_args(parser)


def run(args: argparse.Namespace) -> int:
    try:
        if args.compare and not args.into:
            raise ReplayError("--compare needs --into SERVICE")
        if args.compare and args.loop:
            raise ReplayError("--compare replays once; drop --loop")
        recording = read_recording(args.files)
        for report in recording.reports:
            if not report.intact:
                for line in report.lines():
                    print(f"lfd replay: warning: {line}", file=sys.stderr)
            elif not report.finished:
                print(f"lfd replay: note: {report.path} is unfinished (recorder killed?); replaying all of it", file=sys.stderr)
        selected = select_topics(recording.channels, topics=args.topics, into=args.into)
        rate = args.rate if args.rate is not None else (0.0 if args.compare else 1.0)
        if args.compare:
            return compare(recording, args.into, args, rate=rate)
        items = build_items(recording.messages, selected, start_s=args.start)
        return replay(items, bus_config_from_args(args), rate=rate, loop=args.loop, wait_s=args.wait_s)
    except (McapReadError, ReplayError, UnknownTopicError, BusError) as exc:
        print(f"lfd replay: error: {exc}", file=sys.stderr)
        return 2


# --------------------------------------------------------------------------- plain replay


def open_publishers(node: Node, items: Sequence[ReplayItem], *, wait_s: float) -> dict[str, TypedPublisher]:
    """One publisher per topic that has items, each matched by a subscriber (or a ReplayError)."""
    publishers: dict[str, TypedPublisher] = {}
    for item in items:
        if item.topic.key not in publishers:
            publishers[item.topic.key] = node.publisher(item.topic)
    deadline = time.monotonic() + wait_s
    unmatched = [k for k, p in publishers.items() if not p.wait_for_subscribers(max(0.0, deadline - time.monotonic()))]
    if unmatched:
        raise ReplayError(
            f"no subscriber for {', '.join(unmatched)} after {wait_s:g} s; nothing was sent "
            "(start the consumers, or choose topics with --topics/--into)"
        )
    return publishers


def replay(items: Sequence[ReplayItem], bus: BusConfig, *, rate: float, loop: bool, wait_s: float) -> int:
    if not items:
        raise ReplayError("nothing to replay: no recorded message on the selected topics")
    stop = stop_on_signals()
    with Node("replay", bus) as node:
        publishers = open_publishers(node, items, wait_s=wait_s)
        replayer = Replayer(lambda item: publishers[item.topic.key].put_raw(item.data))
        t0 = time.monotonic()
        sent = replayer.run(items, rate=rate, loop=loop, stop=stop)
        if not node.flush():  # Zenoh drops what is still queued when the session closes
            print("lfd replay: warning: the router did not confirm the last messages", file=sys.stderr)
        elapsed = time.monotonic() - t0
    print(
        f"replayed {sent} messages on {len(publishers)} topics in {elapsed:.2f} s ({sent / max(elapsed, 1e-9):.0f} msgs/s)",
        file=sys.stderr,
    )
    return 130 if stop.is_set() and sent < len(items) else 0


# --------------------------------------------------------------------------- compare


def service_command(service: str, endpoint: str, override: str | None) -> list[str]:
    base = shlex.split(override) if override else [sys.executable, "-m", f"services.{service}"]
    return [*base, "--connect", endpoint]


class _Outputs:
    """Collects what the service publishes on the compared topics, in arrival order."""

    def __init__(self, topics: Sequence[Topic]) -> None:
        self.by_key: dict[str, list[bytes]] = {t.key: [] for t in topics}
        self.last_arrival_s = time.monotonic()
        self._lock = threading.Lock()

    def on_sample(self, key: str, payload: bytes) -> None:
        with self._lock:
            self.by_key[key].append(payload)
            self.last_arrival_s = time.monotonic()


class _Instances:
    """Liveliness of one service: instance ids as they appear."""

    def __init__(self) -> None:
        self.seen: list[str] = []
        self.changed = threading.Event()

    def on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            instance = str(sample.key_expr).rsplit("/", 1)[-1]
            if instance not in self.seen:
                self.seen.append(instance)
                self.changed.set()


def _tail(stream: IO[bytes], lines: int = 8) -> str:
    stream.seek(0)
    text = stream.read().decode(errors="replace").strip().splitlines()
    return "\n    ".join(text[-lines:]) if text else "(no output)"


def compare(recording: Recording, service: str, args: argparse.Namespace, *, rate: float) -> int:
    inputs = build_items(recording.messages, consumed_by(service), start_s=args.start)
    if not inputs:
        raise ReplayError(f"the recording holds none of the topics {service} consumes")
    compared = [t for t in produced_by(service) if t.producers == (service,)]
    shared = [t.key for t in produced_by(service) if t.producers != (service,)]
    if not compared:
        raise ReplayError(f"nothing to compare: {service} is not the only producer of any topic")
    if shared:
        print(f"lfd replay: not compared (several producers): {', '.join(shared)}", file=sys.stderr)
    version = next((v for r in recording.reports if (v := r.metadata.get(SESSION_METADATA, {}).get("schema_version"))), None)
    newer_topics = topics_after(compared, version)
    if newer_topics:
        print(f"lfd replay: not compared (topics added after the recording's wire contract v{version}): "
              f"{', '.join(t.key for t in newer_topics)}", file=sys.stderr)
        compared = [t for t in compared if t not in newer_topics]
    recorded = {t.key: [m.data for m in recording.messages if m.topic == t.key] for t in compared}
    if args.connect:
        replayed = _run_fresh_instance(service, args.connect[0], inputs, compared, args, rate=rate)
    else:
        with PrivateRouter() as router:
            replayed = _run_fresh_instance(service, router.endpoint, inputs, compared, args, rate=rate)
    newer = not_recorded_fields(compared, version)
    for key, fields in newer.items():
        print(f"lfd replay: not compared (added after the recording's wire contract v{version}): {key} {', '.join(fields)}", file=sys.stderr)
    diffs = compare_outputs(recorded, replayed, compared, skip=newer)
    counts = ", ".join(f"{t.key} {len(recorded[t.key])}/{len(replayed[t.key])}" for t in compared)
    if not diffs:
        print(f"identical: {len(inputs)} inputs replayed into {service}; outputs recorded/replayed: {counts}")
        return 0
    print(f"DIFFERENT: {len(diffs)} differences ({len(inputs)} inputs replayed into {service}; "
          f"outputs recorded/replayed: {counts})")
    for diff in diffs[:MAX_DIFF_LINES]:
        print(f"  {diff.line()}")
    if len(diffs) > MAX_DIFF_LINES:
        print(f"  ... and {len(diffs) - MAX_DIFF_LINES} more")
    return 1


def _run_fresh_instance(
    service: str,
    endpoint: str,
    inputs: Sequence[ReplayItem],
    compared: Sequence[Topic],
    args: argparse.Namespace,
    *,
    rate: float,
) -> dict[str, list[bytes]]:
    """Start the service, feed it ``inputs``, wait until it processed them; its outputs by key."""
    bus = BusConfig(connect=[endpoint], session_id=args.session or BusConfig().session_id)
    outputs = _Outputs(compared)
    instances = _Instances()
    with Node("replay", bus) as node:
        for t in compared:
            node.subscribe_raw(t.key, outputs.on_sample)
        token_sub = node.session.liveliness().declare_subscriber(f"{ALIVE_PREFIX}/{service}/**", instances.on_token, history=True)
        # instances already on this bus are not ours; give the history a round trip to arrive
        before = {inst for (svc, inst) in _live(node, service)}
        cmd = service_command(service, endpoint, args.service_cmd)
        log.info("starting %s", " ".join(cmd))
        with tempfile.TemporaryFile() as stderr:
            proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=stderr, env={**os.environ})
            try:
                instance = _wait_new_instance(instances, before, proc, stderr, args.timeout_s, service)
                publishers = open_publishers(node, inputs, wait_s=args.wait_s)
                sent = Replayer(lambda item: publishers[item.topic.key].put_raw(item.data)).run(inputs, rate=rate)
                _wait_processed(node, service, instance, sent, proc, stderr, args.timeout_s)
                _wait_quiet(outputs, args.quiet_s, args.timeout_s)
            finally:
                _stop(proc)
            token_sub.undeclare()
    return outputs.by_key


def _live(node: Node, service: str) -> list[tuple[str, str]]:
    return [(s, i) for s, i in live_processes(node.session, timeout_s=0.5) if s == service]


def _wait_new_instance(
    instances: _Instances, before: set[str], proc: subprocess.Popen, stderr: IO[bytes], timeout_s: float, service: str
) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        fresh = [i for i in instances.seen if i not in before]
        if fresh:
            return fresh[0]
        if proc.poll() is not None:
            raise ReplayError(f"{service} exited with code {proc.returncode} before joining the bus:\n    {_tail(stderr)}")
        instances.changed.wait(0.1)
        instances.changed.clear()
    raise ReplayError(f"{service} did not join the bus within {timeout_s:g} s")


def _wait_processed(
    node: Node, service: str, instance: str, sent: int, proc: subprocess.Popen, stderr: IO[bytes], timeout_s: float
) -> None:
    deadline = time.monotonic() + timeout_s
    processed = -1
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ReplayError(f"{service} exited with code {proc.returncode} while processing:\n    {_tail(stderr)}")
        stats = [s for s in query_stats(node.session, service, timeout_s=1.0) if s.get("instance") == instance]
        if stats:
            processed = int(stats[0]["processed"])
            if processed >= sent:
                return
        time.sleep(0.05)  # polling a counter, not synchronising on time
    raise ReplayError(f"{service} processed {max(processed, 0)} of {sent} inputs within {timeout_s:g} s")


def _wait_quiet(outputs: _Outputs, quiet_s: float, timeout_s: float) -> None:
    start = time.monotonic()
    deadline = start + timeout_s
    while time.monotonic() < deadline:
        idle = time.monotonic() - max(outputs.last_arrival_s, start)
        if idle >= quiet_s:
            return
        time.sleep(min(quiet_s - idle, 0.05) + 0.001)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()

