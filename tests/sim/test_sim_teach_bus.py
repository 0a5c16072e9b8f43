"""`lfd teach` through the real stack (router, lockstep simulator, executor): the assembly
teacher's correction (a stop, then a correction demonstration) hands the arm back to the
person, the arm switch reaches the executor, and the leg ends up screwed in."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tools.launcher import REPO_ROOT


def _lfd(*args: str, env: dict[str, str], timeout_s: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT, capture_output=True, text=True,
                          timeout=timeout_s, env=env)


@pytest.mark.slow
def test_assembly_correction_is_demonstrated_through_the_bus(router_endpoint: str, tmp_path) -> None:
    env = {**os.environ, "LFD_SIM_MODE": "lockstep"}
    up = _lfd("up", "simulator", "executor", "--router", router_endpoint, "--logs", str(tmp_path), env=env, timeout_s=240)
    assert up.returncode == 0, up.stderr
    try:
        teach = _lfd("teach", "assembly", "--config", "difficult-angle-1", "--connect", router_endpoint, env=env, timeout_s=600)
    finally:
        down = _lfd("down", "--logs", str(tmp_path), env=env, timeout_s=120)
    assert teach.returncode == 0, teach.stdout + teach.stderr[-2000:]
    assert "success True" in teach.stdout
    assert down.returncode == 0, down.stderr
