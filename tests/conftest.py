"""Fixtures shared by every test folder: a private Zenoh router on a free loopback port."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_router(endpoint: str) -> subprocess.Popen:
    """A router subprocess, returned once it answers the health check."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.router", "--listen", endpoint],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"router exited: {proc.stdout.read().decode() if proc.stdout else ''}")
        probe = subprocess.run(
            [sys.executable, "-m", "services.router", "--check", endpoint], cwd=REPO_ROOT, capture_output=True
        )
        if probe.returncode == 0:
            return proc
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError("router did not come up")


@pytest.fixture(scope="session")
def router_endpoint() -> Iterator[str]:
    """Endpoint of a router private to this test session."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_router(endpoint)
    os.environ["LFD_ROUTER"] = endpoint
    try:
        yield endpoint
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
