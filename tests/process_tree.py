"""Child processes of a subprocess under test, from /proc (Linux): the BP-AR-HMM's chain
workers, whether they are still alive, and making sure none outlives a test."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path


def children(pid: int) -> list[int]:
    """PIDs whose parent is ``pid``."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for_chain_workers(pid: int, count: int, timeout_s: float) -> list[int]:
    """The multiprocessing (spawn) children of ``pid``, once there are ``count`` of them."""
    deadline = time.monotonic() + timeout_s
    workers: list[int] = []
    while time.monotonic() < deadline and len(workers) < count:
        time.sleep(0.5)
        workers = []
        for c in children(pid):
            try:
                if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes():
                    workers.append(c)
            except OSError:
                continue
    return workers


def all_gone(pids: list[int], timeout_s: float) -> bool:
    """Wait up to ``timeout_s`` for every process in ``pids`` to end."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.2)
    return not any(alive(p) for p in pids)


def kill_alive(pids: list[int]) -> None:
    """SIGKILL whatever of ``pids`` is still running (test cleanup, also on failure)."""
    for p in pids:
        if alive(p):
            os.kill(p, signal.SIGKILL)
