"""SIGINT and SIGTERM both mean "stop cleanly" (``docker compose stop`` sends SIGTERM), within
the service's grace period, whatever it is doing.

* The first signal sets the stop event, says so in the log, and arms a deadline half a
  second before the grace period ends (``$LFD_STOP_GRACE_S``, which `lfd up` sets from the compose
  file's ``stop_grace_period``; default 10 s): a service still running then prints the
  traceback of every thread (where it was stuck) and exits with code 1, before the launcher
  or docker has to kill it blind. The deadline is Python's faulthandler watchdog, a C thread
  that needs no GIL.
* A second signal exits at once.
* A Python signal handler only runs between bytecodes of the main thread, so a long C call
  that holds the GIL (the simulator's first render compiles shaders for 10-90 s) would keep
  the signal waiting. :func:`hard_stop_during` wraps such calls where nothing can be lost:
  inside it a signal ends the process at once (its default action), and the log says so
  beforehand.
"""

from __future__ import annotations

import contextlib
import faulthandler
import logging
import os
import signal
import sys
import threading
from collections.abc import Iterator

log = logging.getLogger(__name__)

#: grace period when neither the caller nor $LFD_STOP_GRACE_S gives one, s (compose's default)
DEFAULT_GRACE_S = 10.0
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def grace_period_s(default_s: float = DEFAULT_GRACE_S) -> float:
    """``$LFD_STOP_GRACE_S`` if set (and a positive number), else ``default_s``."""
    try:
        value = float(os.environ.get("LFD_STOP_GRACE_S", ""))
    except ValueError:
        return default_s
    return value if value > 0 else default_s


def deadline_s(grace_s: float) -> float:
    """When a stopping service gives up: half a second before its grace period ends (a tenth
    of it for periods under 5 s), time enough to print the tracebacks and exit before the
    launcher's or docker's SIGKILL."""
    return grace_s - min(0.5, grace_s * 0.1)


def stop_on_signals(grace_s: float | None = None, *, default_grace_s: float = DEFAULT_GRACE_S) -> threading.Event:
    """An event set by the first SIGINT or SIGTERM; a second one exits at once. After the
    first, the process exits by itself (tracebacks, code 1) if it is still running at
    :func:`deadline_s` of its grace period (``grace_s``, else ``$LFD_STOP_GRACE_S``, else
    ``default_grace_s``)."""
    stop = threading.Event()
    grace = grace_s if grace_s is not None else grace_period_s(default_grace_s)
    limit = deadline_s(grace)

    def handler(signum: int, _frame: object) -> None:
        if stop.is_set():
            raise SystemExit(128 + signum)
        stop.set()
        name = signal.Signals(signum).name
        log.info("%s: stopping (grace period %.0f s; still running after %.1f s, it exits with its threads' tracebacks)", name, grace, limit)
        with contextlib.suppress(Exception):  # no usable stderr: the launcher's kill remains
            faulthandler.dump_traceback_later(limit, repeat=False, file=sys.stderr, exit=True)

    for signum in _SIGNALS:
        signal.signal(signum, handler)
    return stop


@contextlib.contextmanager
def hard_stop_during(what: str) -> Iterator[None]:
    """While inside, SIGINT and SIGTERM end the process at once (their default actions).

    For long calls that hold the GIL, where the service has nothing to lose by dying (no
    file open for writing, nothing half-sent). Logs ``what`` first, so the log says where a
    stop found the service."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.getsignal(signum) for signum in _SIGNALS}
    log.info("%s (a stop now ends the process at once)", what)
    for signum in _SIGNALS:
        signal.signal(signum, signal.SIG_DFL)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
