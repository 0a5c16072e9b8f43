"""Every service stops within its grace period in every phase: SIGTERM during its start-up
(imports, joining the bus), once it is live, and the simulator in the middle of its first
render (shader compilation holding the GIL: a stop there ends it at once). A service whose
stop hangs exits by itself before the grace period ends, with its threads' tracebacks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from services.bus import BusConfig, Node, live_processes
from services.bus.signals import deadline_s
from tests.faults.helpers import wait_for
from tools.launcher import REPO_ROOT, load_services

SERVICES = [name for name in load_services() if name != "router"]


def _spawn(name: str, endpoint: str, log_path: Path, tmp_path: Path) -> tuple[subprocess.Popen, float]:
    spec = load_services()[name]
    env = spec.local_env(endpoint)
    env.update(LFD_LOG_DIR=str(tmp_path), LFD_STOP_GRACE_S=f"{spec.stop_grace_s:g}", LFD_SESSION=f"stop-{name}")
    with open(log_path, "wb") as log_file:
        proc = subprocess.Popen(spec.local_argv(), cwd=REPO_ROOT, env=env, stdout=log_file, stderr=subprocess.STDOUT)
    return proc, spec.stop_grace_s


def _stop_within_grace(proc: subprocess.Popen, grace_s: float, log_path: Path) -> float:
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"still running {grace_s:g} s after SIGTERM; log:\n{log_path.read_text(errors='replace')[-3000:]}")
    return time.monotonic() - t0


def _is_live(endpoint: str, service: str) -> bool:
    with Node("status", BusConfig(connect=[endpoint])) as probe:
        return service in {s for s, _ in live_processes(probe.session, timeout_s=0.5)}


@pytest.mark.parametrize("service", SERVICES)
def test_sigterm_while_starting_and_once_live(service, router_endpoint, tmp_path):
    # 1. during start-up: imports, building the world or the pipeline, joining the bus
    log1 = tmp_path / f"{service}-starting.log"
    proc, grace = _spawn(service, router_endpoint, log1, tmp_path)
    time.sleep(1.0)
    took = _stop_within_grace(proc, grace, log1)
    assert proc.returncode != -signal.SIGKILL
    # 2. once live (its liveliness token is on the bus)
    log2 = tmp_path / f"{service}-live.log"
    proc, grace = _spawn(service, router_endpoint, log2, tmp_path)
    try:
        wait_for(lambda: proc.poll() is not None or _is_live(router_endpoint, service), 240, f"{service} joining the bus", poll_s=0.3)
        assert proc.poll() is None, log2.read_text(errors="replace")[-3000:]
        took_live = _stop_within_grace(proc, grace, log2)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode in (0, 1, -signal.SIGTERM), log2.read_text(errors="replace")[-3000:]
    print(f"{service}: stopped {took:.2f} s after SIGTERM while starting, {took_live:.2f} s once live (grace {grace:g} s)")


def test_sigterm_in_the_simulators_first_render(router_endpoint, tmp_path):
    log_path = tmp_path / "simulator-render.log"
    proc, grace = _spawn("simulator", router_endpoint, log_path, tmp_path)
    try:
        wait_for(
            lambda: proc.poll() is not None or "first render: compiling shaders (a stop now ends the process at once)" in log_path.read_text(errors="replace"),
            240,
            "the simulator's first render",
            poll_s=0.1,
        )
        assert proc.poll() is None, log_path.read_text(errors="replace")[-3000:]
        time.sleep(0.3)
        took = _stop_within_grace(proc, grace, log_path)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # mid-render the signal's default action ends it at once (-SIGTERM); a render that had just
    # finished leaves a clean stop (0): either way within a moment, not after the render
    assert proc.returncode in (0, -signal.SIGTERM)
    assert took < 2.0, f"{took:.2f} s to stop in the first render"
    print(f"simulator: stopped {took:.2f} s after SIGTERM in its first render (exit {proc.returncode})")


def test_a_hung_stop_exits_by_itself_before_the_grace_period_ends_with_tracebacks(tmp_path):
    script = textwrap.dedent(
        """
        import time
        from services.bus.cli import setup_logging
        from services.bus.signals import stop_on_signals
        setup_logging()
        stop = stop_on_signals()
        print("ready", flush=True)
        stop.wait()
        while True:  # a stop that never finishes (a join that never returns, ...)
            time.sleep(0.1)
        """
    )
    grace_s = 3.0
    env = dict(os.environ, LFD_STOP_GRACE_S=f"{grace_s:g}")
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("the hung stop outlived its grace period")
    took = time.monotonic() - t0
    assert proc.returncode == 1
    assert deadline_s(grace_s) - 0.2 <= took < grace_s
    assert "SIGTERM: stopping" in err and "Timeout (" in err and 'File "<string>"' in err, err
