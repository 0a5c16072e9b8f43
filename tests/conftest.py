"""Fixtures shared by every test folder: a private Zenoh router on a free loopback port."""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterator

import pytest

from tools.local_bus import PrivateRouter


@pytest.fixture(scope="session")
def router_endpoint() -> Iterator[str]:
    """Endpoint of a router private to this test session (also exported as LFD_ROUTER)."""
    with PrivateRouter() as router:
        previous = os.environ.get("LFD_ROUTER")
        os.environ["LFD_ROUTER"] = router.endpoint
        try:
            yield router.endpoint
        finally:
            if previous is None:
                os.environ.pop("LFD_ROUTER", None)
            else:
                os.environ["LFD_ROUTER"] = previous


def interrupt(proc: subprocess.Popen, timeout_s: float = 30.0) -> int:
    """SIGINT a service subprocess and return its exit code (kill it, and raise, if it hangs)."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
