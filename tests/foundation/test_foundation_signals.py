"""stop_on_signals: SIGINT / SIGTERM set the stop event even when other threads run Python
code and the main thread idles in a timed wait (a service's inbox loop); a second signal
exits at once with 128 + signum."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from tools.launcher import REPO_ROOT

# A service-like process: a busy Python thread (as Zenoh callbacks are) and a main thread
# polling a queue with a timeout until the stop event is set.
SERVICE = """
import queue, sys, threading, time
from services.bus.signals import stop_on_signals
stop = stop_on_signals()
ignore = len(sys.argv) > 1
def busy():
    n = 0
    while True:
        n += 1
        if n % 1000 == 0:
            time.sleep(0)
threading.Thread(target=busy, daemon=True).start()
q = queue.SimpleQueue()
print("ready", flush=True)
while ignore or not stop.is_set():
    try:
        q.get(timeout=0.1)
    except queue.Empty:
        pass
print("stopped", flush=True)
"""


def _start(*args: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", SERVICE, *args], cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_loop_cleanly(signum):
    for _ in range(5):
        proc = _start()
        time.sleep(0.2)
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == 0
        assert out.strip() == "stopped"


def test_a_second_signal_exits_at_once():
    proc = _start("ignore-stop")
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert proc.poll() is None, "the first signal only asks the loop to stop"
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=10)
    assert proc.returncode == 128 + signal.SIGINT
