"""SIGINT and SIGTERM both mean "stop cleanly" (``docker compose stop`` sends SIGTERM).

CPython runs a Python-level signal handler only when the main thread next checks its eval
breaker. In a process whose other threads run Python code (Zenoh callbacks), 3.11 can clear
that flag from another thread: an idle main thread then never runs the handler, and a
service ignored SIGINT until it was killed (seen in about 1 of 10 shutdowns under load).
The C-level handler, however, always writes the signal number to the wakeup fd at once, so
a small daemon thread that reads it sets the stop event whatever the main thread does.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import threading

log = logging.getLogger(__name__)

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _exit_now(signum: int) -> None:
    log.warning("second %s: exiting at once", signal.Signals(signum).name)
    os._exit(128 + signum)


def stop_on_signals() -> threading.Event:
    """An event set by the first SIGINT or SIGTERM; a second one exits at once.

    Call from the main thread (Python only installs handlers there).
    """
    stop = threading.Event()
    received = [0]
    lock = threading.Lock()

    def on_signal(signum: int) -> None:
        with lock:
            received[0] += 1
            first = received[0] == 1
        if first:
            stop.set()
        else:
            _exit_now(signum)

    read_fd, write_fd = os.pipe()
    os.set_blocking(read_fd, False)
    os.set_blocking(write_fd, False)

    def python_handler(_signum: int, _frame: object) -> None:
        # the wakeup-fd reader counts signals; this only makes the common case immediate
        stop.set()

    for signum in _SIGNALS:
        signal.signal(signum, python_handler)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)

    def reader() -> None:
        while True:
            select.select([read_fd], [], [])
            try:
                data = os.read(read_fd, 64)
            except BlockingIOError:
                continue
            for signum in data:
                if signum in _SIGNALS:
                    on_signal(signum)

    threading.Thread(target=reader, name="stop-on-signals", daemon=True).start()
    return stop
