"""`lfd bench bus`: bus round trip, recorder throughput and loss, replay throughput and loss.

Starts its own router, recorder, echo and counter processes on a free loopback port, prints
one JSON document on stdout (progress on stderr) and cleans up. Messages are ``Clock``
messages (~115 bytes of JSON). Targets on a 2-core machine: round trip p50 <= 0.3 ms; the
recorder keeps 20,000 msgs/s with zero loss; replay at rate 0 delivers 20,000 msgs/s with
zero loss.

Phases:

1. round trip: client -> router -> echo client -> router -> client, one message at a time,
   through the typed bus and as raw Zenoh puts of the same payload, in alternating blocks;
   the ratio typed / raw at p50 and p99 is the typed layer's cost (target <= 1.2);
2. recorder at a paced rate (default 20,000 msgs/s): publish rate achieved, how long the
   recorder needs to have written everything, messages in the file (loss = sent - recorded);
3. sustained publish as fast as possible with the recorder running, and the recorder's rate;
4. replay of the phase-2 file at rate 0 into a counting subscriber in another process.

``python -m tools.bench_bus echo|count ENDPOINT`` are the helper processes.
"""

from __future__ import annotations

import argparse
import json
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from schemas import topics as T
from schemas.messages import Clock
from services.bus.config import BusConfig
from services.bus.node import ENCODING, Node, decode, encode, query_stats
from services.recording import read_recording
from tools.local_bus import REPO_ROOT, PrivateRouter
from tools.replay import Replayer, build_items, select_topics

RAW_PING_KEY = T.control_key("bench", "raw/ping")
RAW_PONG_KEY = T.control_key("bench", "raw/pong")
#: the typed bus's round trip runs on keys of its own, with the Clock model
TYPED_PING = T.Topic(T.control_key("bench", "typed/ping"), Clock, ("bench",), ("bench-echo",), "bench ping")
TYPED_PONG = T.Topic(T.control_key("bench", "typed/pong"), Clock, ("bench-echo",), ("bench",), "bench pong")
#: what TypedPublisher declares, so the raw path differs only by the typed layer
_RAW_QOS = {
    "encoding": ENCODING,
    "congestion_control": zenoh.CongestionControl.BLOCK,
    "reliability": zenoh.Reliability.RELIABLE,
}


def log(text: str) -> None:
    print(f"bench bus: {text}", file=sys.stderr, flush=True)


class BenchError(RuntimeError):
    """A benchmark phase could not run (a helper died or timed out)."""


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--messages", type=int, default=100_000, help="messages per throughput phase")
    parser.add_argument("--rate", type=float, default=20_000.0, help="paced publish rate of phase 2, msgs/s")
    parser.add_argument("--pings", type=int, default=2000, help="round trips to time")
    parser.add_argument("--timeout-s", type=float, default=120.0, help="upper bound for each wait")
    parser.add_argument("--round-trip-only", action="store_true", help="only phase 1 (typed bus against raw Zenoh)")


# --------------------------------------------------------------------------- helpers (subprocesses)


def _helper(role: str, endpoint: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tools.bench_bus", role, endpoint, *extra],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _echo_main(endpoint: str) -> None:
    """Send every ping straight back: raw pings as raw Zenoh puts, typed pings through the
    typed bus (decode, then publish: a new ``seq``, encoded again)."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Node("bench-echo", BusConfig(connect=[endpoint])) as node:
        raw_pong = node.session.declare_publisher(RAW_PONG_KEY, **_RAW_QOS)
        node.session.declare_subscriber(RAW_PING_KEY, lambda sample: raw_pong.put(sample.payload))
        typed_pong = node.publisher(TYPED_PONG)
        node.subscribe(TYPED_PING, lambda _topic, msg: typed_pong.publish(msg))
        stop.wait()


def _count_main(endpoint: str, expect: int, idle_s: float) -> None:
    """Count messages under lfd/** until ``expect`` arrived or none came for ``idle_s``; print JSON."""
    lock = threading.Lock()
    state = {"received": 0, "first": 0.0, "last": 0.0, "in_order": True, "prev": -1}
    done = threading.Event()

    def on_sample(_key: str, payload: bytes) -> None:
        now = time.perf_counter()
        seq = json.loads(payload)["seq"]
        with lock:
            if state["received"] == 0:
                state["first"] = now
            state["received"] += 1
            state["last"] = now
            if seq <= state["prev"]:
                state["in_order"] = False
            state["prev"] = seq
            if state["received"] >= expect:
                done.set()

    with Node("bench-count", BusConfig(connect=[endpoint])) as node:
        node.subscribe_raw(T.ALL_TOPICS, on_sample)
        print("ready", flush=True)
        last_seen = -1
        while not done.wait(idle_s):
            with lock:
                if state["received"] == last_seen:
                    break
                last_seen = state["received"]
    span = state["last"] - state["first"]
    print(json.dumps({"received": state["received"], "in_order": state["in_order"], "span_s": span}), flush=True)


# --------------------------------------------------------------------------- phases


def _percentile(sorted_values: list[float], q: float) -> float:
    index = min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))
    return sorted_values[index]


def _time_pings(send: Callable[[], None], got: threading.Event, n: int, out: list[float]) -> int:
    """``n`` round trips, one at a time; appends each in ms to ``out``; returns the lost ones."""
    lost = 0
    for _ in range(n):
        got.clear()
        t0 = time.perf_counter()
        send()
        if not got.wait(1.0):
            lost += 1
            continue
        out.append((time.perf_counter() - t0) * 1e3)
    return lost


def _summary(rtts: list[float], lost: int, payload_bytes: int) -> dict[str, Any]:
    rtts = sorted(rtts)
    return {
        "samples": len(rtts),
        "lost": lost,
        "p50_ms": round(_percentile(rtts, 0.50), 4),
        "p99_ms": round(_percentile(rtts, 0.99), 4),
        "mean_ms": round(statistics.fmean(rtts), 4),
        "payload_bytes": payload_bytes,
    }


def typed_layer_cost_us(repeat: int = 2000) -> dict[str, float]:
    """CPU time the typed layer adds to one round trip, measured in this process: a Clock
    encoded and validated at each end (two of each), in microseconds (best of 5 runs)."""
    msg = Clock(stamp_ns=0, control_period_ns=1)
    payload = encode(msg)

    def best(fn: Callable[[], object]) -> float:
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(repeat):
                fn()
            runs.append((time.perf_counter() - t0) / repeat * 1e6)
        return min(runs)

    enc = best(lambda: encode(msg))
    dec = best(lambda: decode(TYPED_PONG, payload))
    cold: list[float] = []
    for _ in range(repeat // 4):  # as in a round trip: after a wait, with the caches gone cold
        time.sleep(0.0003)
        t0 = time.perf_counter()
        decode(TYPED_PONG, encode(msg))
        cold.append((time.perf_counter() - t0) * 1e6)
    return {
        "encode_us": round(enc, 2),
        "decode_us": round(dec, 2),
        "per_round_trip_us": round(2 * (enc + dec), 2),
        "per_round_trip_after_a_wait_us": round(2 * statistics.median(cold), 2),
    }


def bench_round_trip(endpoint: str, pings: int, timeout_s: float, *, block: int = 10) -> dict[str, dict[str, Any]]:
    """Round trips client -> router -> echo client -> router -> client, the same Clock JSON
    both ways: through the typed bus (TypedPublisher, Node.subscribe: encode and validate at
    each end) and as raw Zenoh puts with the same QoS, alternating blocks of ``block`` pings
    so that both see the same machine load. Returns ``{"typed": ..., "raw": ..., "ratio": ...}``."""
    echo = _helper("echo", endpoint)
    try:
        with Node("bench", BusConfig(connect=[endpoint])) as node:
            raw_got, typed_got = threading.Event(), threading.Event()
            node.session.declare_subscriber(RAW_PONG_KEY, lambda _sample: raw_got.set())
            node.subscribe(TYPED_PONG, lambda _topic, _msg: typed_got.set())
            raw_ping = node.session.declare_publisher(RAW_PING_KEY, **_RAW_QOS)
            typed_ping = node.publisher(TYPED_PING)
            msg = Clock(stamp_ns=0, control_period_ns=1)
            payload = encode(msg)

            def send_raw() -> None:
                raw_ping.put(payload)

            def send_typed() -> None:
                typed_ping.publish(msg)

            deadline = time.monotonic() + timeout_s
            for send, got in ((send_raw, raw_got), (send_typed, typed_got)):
                while True:  # until the echo is wired both ways
                    got.clear()
                    send()
                    if got.wait(0.2):
                        break
                    if echo.poll() is not None or time.monotonic() > deadline:
                        raise BenchError(f"the echo helper never answered: {echo.stderr.read() if echo.stderr else ''}")
            warm: list[float] = []
            _time_pings(send_raw, raw_got, 200, warm)
            _time_pings(send_typed, typed_got, 200, warm)
            raw: list[float] = []
            typed: list[float] = []
            lost = {"raw": 0, "typed": 0}
            done = 0
            while done < pings:
                n = min(block, pings - done)
                lost["raw"] += _time_pings(send_raw, raw_got, n, raw)
                lost["typed"] += _time_pings(send_typed, typed_got, n, typed)
                done += n
    finally:
        echo.terminate()
        echo.wait(10)
    typed_doc, raw_doc = _summary(typed, lost["typed"], len(payload)), _summary(raw, lost["raw"], len(payload))
    ratio = {
        "p50": round(typed_doc["p50_ms"] / raw_doc["p50_ms"], 3),
        "p99": round(typed_doc["p99_ms"] / raw_doc["p99_ms"], 3),
    }
    return {"typed": typed_doc, "raw": raw_doc, "ratio": ratio, "typed_layer_cpu": typed_layer_cost_us()}


def _start_recorder(endpoint: str, out: Path, session: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "services.recorder", "--connect", endpoint, "--out", str(out), "--session", session,
         "--no-foxglove"],
        cwd=REPO_ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _publish(node: Node, n: int, rate: float | None, recorder: subprocess.Popen, timeout_s: float) -> tuple[float, float]:
    """Publish ``n`` clocks (paced at ``rate`` or flat out); returns (start, end) perf_counter times."""
    pub = node.publisher(T.CLOCK)
    if not pub.wait_for_subscribers(timeout_s):
        raise BenchError(f"the recorder never subscribed: {recorder.stderr.read() if recorder.stderr else ''}")
    t0 = time.perf_counter()
    for i in range(n):
        if rate and i % 100 == 0:
            ahead = t0 + i / rate - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)
        pub.publish(Clock(stamp_ns=i * 50_000, control_period_ns=50_000))
    return t0, time.perf_counter()


def _wait_recorded(node: Node, n: int, recorder: subprocess.Popen, timeout_s: float) -> float:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if recorder.poll() is not None:
            raise BenchError(f"the recorder exited: {recorder.stderr.read() if recorder.stderr else ''}")
        stats = query_stats(node.session, "recorder", timeout_s=1.0)
        if stats and stats[0]["processed"] >= n:
            return time.perf_counter()
        time.sleep(0.01)
    raise BenchError(f"the recorder did not process {n} messages within {timeout_s:g} s")


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def bench_recorder(endpoint: str, out: Path, session: str, n: int, rate: float | None, timeout_s: float) -> dict[str, Any]:
    recorder = _start_recorder(endpoint, out, session)
    try:
        with Node("bench", BusConfig(connect=[endpoint])) as node:
            t0, t_pub = _publish(node, n, rate, recorder, timeout_s)
            t_done = _wait_recorded(node, n, recorder, timeout_s)
    finally:
        _stop(recorder)
    path = out / f"{session}.mcap"
    rec = read_recording(path)
    recorded = sum(1 for m in rec.messages if m.topic == T.CLOCK.key)
    payload = sum(len(m.data) for m in rec.messages)
    return {
        "sent": n,
        "publish_msgs_per_s": round(n / (t_pub - t0)),
        "recorded": recorded,
        "loss": n - recorded,
        "recorder_msgs_per_s": round(n / (t_done - t0)),
        "recorder_payload_mb_per_s": round(payload / 1e6 / (t_done - t0), 2),
        "drain_after_last_publish_s": round(t_done - t_pub, 3),
        "file_mb": round(path.stat().st_size / 1e6, 2),
        "file_finished": rec.reports[0].finished,
        "_path": str(path),
    }


def bench_replay(endpoint: str, path: Path, timeout_s: float) -> dict[str, Any]:
    rec = read_recording(path)
    items = build_items(rec.messages, select_topics(rec.channels))
    counter = _helper("count", endpoint, str(len(items)))
    try:
        assert counter.stdout is not None
        if counter.stdout.readline().strip() != "ready":
            raise BenchError(f"the counter helper failed: {counter.stderr.read() if counter.stderr else ''}")
        with Node("replay", BusConfig(connect=[endpoint])) as node:
            publishers = {t.key: node.publisher(t) for t in {i.topic for i in items}}
            for key, pub in publishers.items():
                if not pub.wait_for_subscribers(timeout_s):
                    raise BenchError(f"no subscriber for {key}")
            t0 = time.perf_counter()
            sent = Replayer(lambda item: publishers[item.topic.key].put_raw(item.data)).run(items, rate=0)
            node.flush()  # the router has taken everything
            t_sent = time.perf_counter()
        out, err = counter.communicate(timeout=timeout_s)
    finally:
        if counter.poll() is None:
            counter.kill()
            counter.wait()
    result = json.loads(out.strip().splitlines()[-1])
    return {
        "sent": sent,
        "received": result["received"],
        "loss": sent - result["received"],
        "in_order": result["in_order"],
        "send_msgs_per_s": round(sent / (t_sent - t0)),
        "delivered_msgs_per_s": round(result["received"] / max(result["span_s"], 1e-9)),
    }


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    try:
        with PrivateRouter() as router, tempfile.TemporaryDirectory(prefix="lfd-bench-") as tmp:
            out = Path(tmp)
            log(f"router on {router.endpoint}; round trip, {args.pings} pings typed and {args.pings} raw")
            trips = bench_round_trip(router.endpoint, args.pings, args.timeout_s)
            rtt = trips["typed"]
            log(f"round trip p50 {rtt['p50_ms']} ms (raw Zenoh {trips['raw']['p50_ms']} ms, x{trips['ratio']['p50']})")
            if args.round_trip_only:
                doc = {
                    "benchmark": "bus",
                    "round_trip": rtt,
                    "round_trip_raw_zenoh": trips["raw"],
                    "round_trip_ratio_to_raw": trips["ratio"],
                    "typed_layer_cpu": trips["typed_layer_cpu"],
                }
                print(json.dumps(doc, indent=2))
                return 0
            log(f"recorder at {args.rate:.0f} msgs/s, {args.messages} messages")
            paced = bench_recorder(router.endpoint, out, "paced", args.messages, args.rate, args.timeout_s)
            log(f"paced: loss {paced['loss']}; sustained publish with the recorder running")
            burst = bench_recorder(router.endpoint, out, "burst", args.messages, None, args.timeout_s)
            log(f"sustained: {burst['publish_msgs_per_s']} msgs/s; replay at rate 0")
            replayed = bench_replay(router.endpoint, Path(paced.pop("_path")), args.timeout_s)
            burst.pop("_path")
    except BenchError as exc:
        print(f"lfd bench bus: {exc}", file=sys.stderr)
        return 1
    doc = {
        "benchmark": "bus",
        "message": "lfd.v1.Clock JSON",
        "round_trip": rtt,
        "round_trip_raw_zenoh": trips["raw"],
        "round_trip_ratio_to_raw": trips["ratio"],
        "typed_layer_cpu": trips["typed_layer_cpu"],
        "recorder_paced": {"target_msgs_per_s": args.rate, **paced},
        "publish_sustained_with_recorder": burst,
        "replay_rate_0": replayed,
        "targets": {
            "round_trip_p50_le_0.3_ms": rtt["p50_ms"] <= 0.3,
            "round_trip_within_1.2x_raw_zenoh_p50_p99": trips["ratio"]["p50"] <= 1.2 and trips["ratio"]["p99"] <= 1.2,
            # kept up: nothing lost, and at most about a flush period behind when publishing stopped
            "recorder_20k_zero_loss": paced["loss"] == 0
            and paced["publish_msgs_per_s"] >= 0.95 * 20_000
            and paced["drain_after_last_publish_s"] <= 1.0,
            "replay_20k_zero_loss": replayed["loss"] == 0 and replayed["delivered_msgs_per_s"] >= 20_000,
        },
        "wall_s": round(time.perf_counter() - t_start, 1),
    }
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    role, endpoint, *rest = sys.argv[1:]
    if role == "echo":
        _echo_main(endpoint)
    elif role == "count":
        _count_main(endpoint, int(rest[0]), idle_s=10.0)
    else:
        raise SystemExit(f"unknown helper role {role!r}; use echo or count")
