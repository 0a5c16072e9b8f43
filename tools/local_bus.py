"""A private Zenoh router on a free loopback port, for tools and benchmarks that need an
isolated bus (``lfd replay --compare``, ``lfd bench bus``) and for tests."""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import time
from pathlib import Path

from services.bus.config import BusConfig
from services.bus.errors import BusError
from services.bus.session import open_session

log = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parent.parent


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def router_reachable(endpoint: str, timeout_ms: int = 500) -> bool:
    """Whether a client session can connect to ``endpoint``."""
    try:
        session = open_session(BusConfig(connect=[endpoint], connect_timeout_ms=timeout_ms))
    except BusError:
        return False
    session.close()
    return True


class PrivateRouter:
    """``python -m services.router`` on a free loopback port, for the duration of a ``with`` block."""

    def __init__(self, *, start_timeout_s: float = 20.0) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        self._start_timeout_s = start_timeout_s
        self._proc: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> "PrivateRouter":
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "services.router", "--listen", self.endpoint],
            cwd=REPO_ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + self._start_timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                err = self._proc.stderr.read().decode(errors="replace").strip() if self._proc.stderr else ""
                raise BusError(f"the private router exited: {err.splitlines()[-1] if err else self._proc.returncode}")
            if router_reachable(self.endpoint):
                log.debug("private router on %s", self.endpoint)
                return self
        self.__exit__()
        raise BusError(f"the private router on {self.endpoint} did not come up within {self._start_timeout_s:.0f} s")

    def __exit__(self, *exc: object) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stderr:
            proc.stderr.close()
