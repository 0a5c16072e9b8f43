"""What the fault tests share: a router that can be killed and started again on its port, a
publisher that streams at a steady rate and remembers, for every message, when it was put
and whether a subscriber matched then, and waiting on conditions with a bound."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from schemas import topics as T
from schemas.messages import TeleopEvent
from services.bus import BusConfig, Node
from services.bus.node import TypedPublisher
from tools.local_bus import REPO_ROOT, free_loopback_port, router_reachable


def wait_for(condition: Callable[[], object], timeout_s: float, what: str, poll_s: float = 0.05) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s:g} s")
        time.sleep(poll_s)


class Router:
    """``python -m services.router`` on a fixed loopback port: kill it, start it again."""

    def __init__(self, *extra: str, endpoint: str | None = None, env: dict[str, str] | None = None) -> None:
        self.endpoint = endpoint or f"tcp/127.0.0.1:{free_loopback_port()}"
        self.extra = extra
        self.env = env
        self.proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 60.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services.router", "--listen", self.endpoint, *self.extra],
            cwd=REPO_ROOT,
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wait_for(lambda: router_reachable(self.endpoint), timeout_s, f"the router on {self.endpoint}", poll_s=0.1)

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(30)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@dataclass
class Put:
    index: int
    at_ns: int  # time.monotonic_ns() just before the put
    matched: bool  # a subscriber matched when it was put


class Streamer(threading.Thread):
    """Publishes TeleopEvents (``stamp_ns`` = the index) at ``rate_hz`` until stopped."""

    def __init__(self, pub: TypedPublisher, rate_hz: float = 200.0) -> None:
        super().__init__(name="streamer", daemon=True)
        self.pub = pub
        self.rate_hz = rate_hz
        self.puts: list[Put] = []
        self.stop = threading.Event()

    def run(self) -> None:
        t0 = time.monotonic()
        i = 0
        while not self.stop.is_set():
            due = t0 + i / self.rate_hz
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            put = Put(i, time.monotonic_ns(), self.pub.matching)
            self.pub.publish(TeleopEvent(stamp_ns=i, kind="stop", note=str(i)))
            self.puts.append(put)
            i += 1


def streaming_node(endpoint: str, service: str = "teleop") -> tuple[Node, TypedPublisher]:
    node = Node(service, BusConfig(connect=[endpoint]))
    return node, node.publisher(T.TELEOP_EVENT)


def start_recorder(endpoint: str, out: Path, session: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "services.recorder", "--connect", endpoint, "--out", str(out), "--session", session],
        cwd=REPO_ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=dict(os.environ),
    )
