"""`lfd` treats SIGTERM like Ctrl-C: the command cleans up on its way out and exits with 143.

Without it, SIGTERM (``kill``, a CI timeout, a supervisor) ended an ``lfd`` process at once:
``lfd experiment`` left the whole stack it had started running, and ``lfd segment`` left its
chain workers computing.
"""

from __future__ import annotations

import fcntl
import os
import pty
import re
import signal
import struct
import subprocess
import sys
import termios
import threading
import time

import numpy as np

from tests.process_tree import all_gone, kill_alive, wait_for_chain_workers
from tools.launcher import REPO_ROOT


class _Terminal:
    """A pseudo-terminal for a child's stderr (``lfd segment`` draws its sweep counter only
    on a terminal); a thread keeps what it prints."""

    def __init__(self) -> None:
        self.master, self.slave = pty.openpty()
        # a size, or tqdm draws a zero-width bar without its counter
        fcntl.ioctl(self.slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 160, 0, 0))
        self.text = ""
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                chunk = os.read(self.master, 4096)
            except OSError:  # the child closed its end
                return
            if not chunk:
                return
            with self._lock:
                self.text += chunk.decode(errors="replace")

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                found = [m for m in re.finditer(pattern, self.text)]
            if found:
                return found[-1]
            time.sleep(0.1)
        raise AssertionError(f"no {pattern!r} in {timeout_s:.0f} s; the terminal shows {self.text[-300:]!r}")

    def close(self) -> None:
        for fd in (self.slave, self.master):
            try:
                os.close(fd)
            except OSError:
                pass


def test_sigterm_stops_lfd_segment_and_its_chain_workers(tmp_path):
    rng = np.random.default_rng(0)
    files = []
    for i in range(2):
        path = tmp_path / f"s{i}.txt"
        np.savetxt(path, np.cumsum(rng.normal(size=(300, 3)), axis=0))
        files.append(str(path))
    iterations = 1_000_000
    cmd = [sys.executable, "-m", "tools.cli", "segment", *files, "--chains", "2", "--iters", str(iterations),
           "--workers", "2", "--out", str(tmp_path / "r.json")]
    terminal = _Terminal()
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=terminal.slave)
    workers: list[int] = []
    try:
        workers = wait_for_chain_workers(proc.pid, 2, timeout_s=120.0)
        assert len(workers) == 2, "the chain workers never started"
        # the chains are sampling: the sweep counter (both chains' sweeps) has moved
        terminal.wait_for(rf"\b[1-9][0-9]*/{2 * iterations}\b", timeout_s=120.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 143  # without the fix: 24 s, the pool waits for its chains
        assert all_gone(workers, timeout_s=10.0), "chain workers outlived the command"
        assert not (tmp_path / "r.json").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        kill_alive(workers)  # never leave sampling workers behind, even on failure
        terminal.close()
