"""Running ``lfd experiment`` from a test, as a user does: a subprocess on the real stack."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

from tools.launcher import REPO_ROOT


def run_experiment(name: str, args: list[str], out_dir: Path, timeout_s: float) -> subprocess.CompletedProcess:
    """Run ``lfd experiment NAME ARGS --out OUT_DIR``; past ``timeout_s`` it gets SIGTERM, which it
    handles by taking its stack down and writing what it did (subprocess.run's timeout would
    SIGKILL it and leave the seven services it started running)."""
    cmd = [sys.executable, "-m", "tools.cli", "experiment", name, *args, "--out", str(out_dir)]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)
        try:
            stdout, stderr = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
        raise AssertionError(f"lfd experiment took over {timeout_s:.0f} s; stderr: {stderr[-3000:]}") from None
    return subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)


def experiment_result(out: subprocess.CompletedProcess, out_dir: Path) -> dict:
    """The run's ``result.json``, which must exist and hold no ``error`` (else the run's stderr tail)."""
    path = out_dir / "result.json"
    assert path.exists(), out.stderr[-3000:]
    result = json.loads(path.read_text())
    assert "error" not in result, out.stderr[-3000:]
    return result
