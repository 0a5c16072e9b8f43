"""A service idling in its inbox loop stops on SIGINT / SIGTERM, however the signal falls
against the inbox's timed wait (on CPython 3.11 a signal during ``SimpleQueue.get(timeout)``
could block that call for good, and the service ignored the stop); a second signal exits at
once with 128 + signum."""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
import threading
import time

import pytest

from tools.launcher import REPO_ROOT

# A service's main loop over a real Inbox (nothing arrives), with a busy Python thread as
# Zenoh callbacks are; SIGUSR1 has a no-op handler, so a burst of them interrupts the
# inbox's wait many times before the stop signal comes (it reports how many it handled).
# With "ignore-stop" the loop goes on after the stop, saying once that it saw it.
SERVICE = """
import signal, sys, threading, time
from services.bus.node import Inbox
from services.bus.signals import stop_on_signals
stop = stop_on_signals()
interruptions = 0
def count(*_):
    global interruptions
    interruptions += 1
signal.signal(signal.SIGUSR1, count)
ignore = len(sys.argv) > 1
def busy():
    n = 0
    while True:
        n += 1
        if n % 1000 == 0:
            time.sleep(0)
threading.Thread(target=busy, daemon=True).start()
inbox = Inbox()
print("ready", flush=True)
seen = False
while True:
    for _ in inbox.messages(stop, poll_s=0.05):
        pass
    if not ignore:
        break
    if not seen:
        seen = True
        print("stop seen", flush=True)
print("stopped", interruptions, flush=True)
"""


def _line(proc: subprocess.Popen, timeout_s: float = 30.0) -> str:
    """The next line the process prints ('' at its end); fails after ``timeout_s``."""
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: lines.put(proc.stdout.readline()), daemon=True).start()
    try:
        return lines.get(timeout=timeout_s).strip()
    except queue.Empty:
        raise AssertionError(f"the process printed nothing for {timeout_s:.0f} s") from None


@pytest.fixture
def start():
    """Start the service-like process; every one started is killed at teardown (a hung one
    must not keep its busy thread spinning after the test)."""
    procs: list[subprocess.Popen] = []

    def _start(*args: str) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, "-c", SERVICE, *args], cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
        procs.append(proc)
        assert _line(proc) == "ready"
        return proc

    yield _start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_inbox_loop_cleanly(start, signum):
    proc = start()
    for _ in range(1500):  # interruptions of the inbox's timed wait
        proc.send_signal(signal.SIGUSR1)
        time.sleep(0.002)
    proc.send_signal(signum)
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0
    word, interruptions = out.split()
    assert word == "stopped" and int(interruptions) > 0, out


def test_a_second_signal_exits_at_once(start):
    proc = start("ignore-stop")
    proc.send_signal(signal.SIGINT)
    assert _line(proc) == "stop seen"  # the first signal was handled: the loop saw the stop
    assert proc.poll() is None, "the first signal only asks the loop to stop"
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=10)
    assert proc.returncode == 128 + signal.SIGINT
