"""`lfd` treats SIGTERM like Ctrl-C: the command cleans up on its way out and exits with 143.

Without it, SIGTERM (``kill``, a CI timeout, a supervisor) ended an ``lfd`` process at once:
``lfd experiment`` left the whole stack it had started running, and ``lfd segment`` left its
chain workers computing.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tools.launcher import REPO_ROOT


def _children(pid: int) -> list[int]:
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


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigterm_stops_lfd_segment_and_its_chain_workers(tmp_path):
    rng = np.random.default_rng(0)
    files = []
    for i in range(2):
        path = tmp_path / f"s{i}.txt"
        np.savetxt(path, np.cumsum(rng.normal(size=(300, 3)), axis=0))
        files.append(str(path))
    cmd = [sys.executable, "-m", "tools.cli", "segment", *files, "--chains", "2", "--iters", "1000000",
           "--workers", "2", "--out", str(tmp_path / "r.json")]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and len(workers) < 2:
            time.sleep(0.5)
            workers = [c for c in _children(proc.pid) if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
        assert len(workers) == 2, "the chain workers never started"
        time.sleep(2.0)  # the chains are sampling now
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 143  # without the fix: 24 s, the pool waits for its chains
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers), "chain workers outlived the command"
        assert not (tmp_path / "r.json").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:  # never leave sampling workers behind, even on failure
            if _alive(w):
                os.kill(w, signal.SIGKILL)
