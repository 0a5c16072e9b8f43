"""`lfd` treats SIGTERM like Ctrl-C: the command cleans up on its way out and exits with 143.

Without it, SIGTERM (``kill``, a CI timeout, a supervisor) ended an ``lfd`` process at once:
``lfd experiment`` left the whole stack it had started running, and ``lfd segment`` left its
chain workers computing.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np

from tests.process_tree import all_gone, kill_alive, wait_for_chain_workers
from tools.launcher import REPO_ROOT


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
        workers = wait_for_chain_workers(proc.pid, 2, timeout_s=120.0)
        assert len(workers) == 2, "the chain workers never started"
        time.sleep(2.0)  # the chains are sampling now
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 143  # without the fix: 24 s, the pool waits for its chains
        assert all_gone(workers, timeout_s=10.0), "chain workers outlived the command"
        assert not (tmp_path / "r.json").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        kill_alive(workers)  # never leave sampling workers behind, even on failure
