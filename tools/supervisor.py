"""The process `lfd up` leaves behind: it starts the services as its children, restarts a
crashed one with backoff, and stops them in order on SIGTERM (`lfd down`).

``python -m tools.supervisor --logs DIR --router EP [--session ID] [--timeout S] SERVICE...``
(started by :func:`tools.launcher_cmd.up`, never by hand).

Start-up is `lfd up`'s: services in dependency order, each awaited (health check, then its
liveliness token); a failure then stops what was started and the supervisor exits 1. Progress
lines go to stdout, which `lfd up` relays, ending with ``READY`` or ``FAILED <reason>``; after
that the supervisor writes only to ``DIR/supervisor.log``.

Supervision: a service that exits without being asked to (``lfd down`` marks it ``stopping``
first) is restarted when its compose ``restart`` policy says so (``on-failure``: a non-zero
exit or a signal; ``always`` / ``unless-stopped``: any exit), after 1 s, doubling for each
crash in a row up to 30 s; a run of at least 30 s resets the backoff. Every crash and restart
is logged with its reason (exit code or signal, and the last lines of the service's log) in
the supervisor's log and the service's own log; the run state ``DIR/run/stack.json`` counts
restarts and keeps the last exit (``lfd status`` shows them).

Services restarted mid-session are told so: ``LFD_RESTARTS`` is their restart count and
``LFD_STATE_DIR`` (one folder per `lfd up`) is where they keep what they need to pick up
(the segmenter's request in flight, the planner's replay).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from services.bus.config import BusConfig
from services.bus.errors import BusError
from services.bus.node import Node, live_processes
from tools.launcher import REPO_ROOT, LauncherError, ServiceSpec, load_services, start_order, stop_order

BACKOFF_FIRST_S = 1.0
BACKOFF_MAX_S = 30.0
#: a run at least this long resets the backoff
STABLE_RUN_S = 30.0


# ----------------------------------------------------------------------------- the run state


def manifest_path(logs: Path) -> Path:
    return logs / "run" / "stack.json"


@contextlib.contextmanager
def locked_manifest(logs: Path) -> Iterator[dict[str, dict]]:
    """The run state, read and written back under an exclusive lock (`lfd down` and the
    supervisors change it concurrently)."""
    path = manifest_path(logs)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            entries = json.loads(path.read_text())
        except (OSError, ValueError):
            entries = {}
        yield entries
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(entries, indent=2))
        tmp.replace(path)


def read_manifest(logs: Path) -> dict[str, dict]:
    try:
        return json.loads(manifest_path(logs).read_text())
    except (OSError, ValueError):
        return {}


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie child of ours counts as gone
        done, _ = os.waitpid(pid, os.WNOHANG)
        return done == 0
    except ChildProcessError:
        return True


def tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def exit_reason(returncode: int) -> str:
    """``exit code 3`` or ``killed by SIGKILL``."""
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit code {returncode}"


def should_restart(policy: str, returncode: int) -> bool:
    """Compose's restart policies: ``no``, ``on-failure[:N]``, ``always``, ``unless-stopped``."""
    if policy.startswith("on-failure"):
        return returncode != 0
    return policy in ("always", "unless-stopped")


def kill_group(pgid: int) -> int:
    """SIGKILL what is left of the process group of a service that exited (each service is
    started in a session of its own, so its children, e.g. the segmenter's chain workers,
    are in it; a SIGKILLed service leaves them running). Returns how many were left."""
    left = 0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            left += 1
    if left:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pgid, signal.SIGKILL)
    return left


def backoff_s(crashes_in_a_row: int) -> float:
    return min(BACKOFF_MAX_S, BACKOFF_FIRST_S * 2 ** max(0, crashes_in_a_row - 1))


# ----------------------------------------------------------------------------- the supervisor


class Supervisor:
    def __init__(self, args: argparse.Namespace) -> None:
        self.logs: Path = args.logs
        self.router: str = args.router
        self.session: str | None = args.session
        self.timeout_s: float = args.timeout
        self.services = load_services()
        self.order = [s for s in start_order(self.services, args.services)]
        self.procs: dict[str, subprocess.Popen] = {}
        self.started_at: dict[str, float] = {}
        self.crashes: dict[str, int] = {}
        self.restart_at: dict[str, float] = {}
        self.stopping = threading.Event()
        self.ready = False
        self.state_dir = self.logs / "run" / "state" / f"{os.getpid()}-{int(time.time())}"
        self._log_file = open(self.logs / "supervisor.log", "a", buffering=1)  # noqa: SIM115 - process lifetime

    # -------------------------------------------------------------- output
    def say(self, text: str) -> None:
        line = f"{time.strftime('%Y-%m-%d %H:%M:%S')} supervisor[{os.getpid()}]: {text}"
        self._log_file.write(line + "\n")
        if not self.ready:
            with contextlib.suppress(OSError, ValueError):
                print(text, flush=True)

    def note_in_service_log(self, spec: ServiceSpec, text: str) -> None:
        with contextlib.suppress(OSError), open(self._log_path(spec), "a") as f:
            f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} lfd supervisor: {text}\n")

    def _log_path(self, spec: ServiceSpec) -> Path:
        return self.logs / f"{spec.name}.log"

    # -------------------------------------------------------------- processes
    def env_for(self, spec: ServiceSpec, restarts: int) -> dict[str, str]:
        env = spec.local_env(self.router)
        env["LFD_LOG_DIR"] = str(self.logs)
        env["LFD_STOP_GRACE_S"] = f"{spec.stop_grace_s:g}"
        env["LFD_STATE_DIR"] = str(self.state_dir)
        env["LFD_RESTARTS"] = str(restarts)
        if self.session:
            env["LFD_SESSION"] = self.session
        return env

    def spawn(self, spec: ServiceSpec, restarts: int) -> subprocess.Popen:
        with open(self._log_path(spec), "ab") as log_file:
            proc = subprocess.Popen(
                spec.local_argv(),
                cwd=REPO_ROOT,
                env=self.env_for(spec, restarts),
                stdout=log_file,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self.procs[spec.name] = proc
        self.started_at[spec.name] = time.monotonic()
        with locked_manifest(self.logs) as entries:
            entry = entries.setdefault(spec.name, {})
            entry.update(
                pid=proc.pid,
                argv=spec.local_argv(),
                grace_s=spec.stop_grace_s,
                log=str(self._log_path(spec)),
                supervisor=os.getpid(),
                restart_policy=spec.restart,
                restarts=restarts,
                started=time.strftime("%Y-%m-%dT%H:%M:%S"),
            )
            entry.pop("stopping", None)
        return proc

    def wait_healthy(self, spec: ServiceSpec, proc: subprocess.Popen) -> None:
        deadline = time.monotonic() + self.timeout_s
        env = self.env_for(spec, 0)
        while time.monotonic() < deadline and not self.stopping.is_set():
            if proc.poll() is not None:
                raise LauncherError(f"{spec.name} exited with {exit_reason(proc.returncode)}; last lines of {self._log_path(spec)}:\n{tail(self._log_path(spec))}")
            if not spec.healthcheck:
                return
            argv = list(spec.healthcheck)
            if argv[0] in ("python", "python3"):
                argv[0] = sys.executable
            if subprocess.run(argv, env=env, cwd=REPO_ROOT, capture_output=True).returncode == 0:
                return
            time.sleep(0.5)
        if not self.stopping.is_set():
            raise LauncherError(f"{spec.name} not healthy after {self.timeout_s:.0f} s; last lines of {self._log_path(spec)}:\n{tail(self._log_path(spec))}")

    def wait_live(self, names: list[str]) -> None:
        if not names:
            return
        deadline = time.monotonic() + self.timeout_s
        with Node("launcher", BusConfig(connect=[self.router])) as node:
            while not self.stopping.is_set():
                live = {service for service, _ in live_processes(node.session, timeout_s=1.0)}
                missing = [n for n in names if n not in live]
                if not missing:
                    return
                for n in missing:
                    proc = self.procs[n]
                    if proc.poll() is not None:
                        log_path = self._log_path(self.services[n])
                        raise LauncherError(f"{n} exited with {exit_reason(proc.returncode)}; last lines of {log_path}:\n{tail(log_path)}")
                if time.monotonic() > deadline:
                    raise LauncherError(f"not live after {self.timeout_s:.0f} s: {', '.join(missing)} (see logs/<service>.log)")
                time.sleep(0.3)

    # -------------------------------------------------------------- phases
    def start_all(self) -> bool:
        manifest = {n: e for n, e in read_manifest(self.logs).items() if alive(e.get("pid", -1))}
        try:
            for spec in self.order:
                if self.stopping.is_set():
                    raise LauncherError("stopped while starting")
                if spec.name in manifest:
                    self.say(f"{spec.name}: already running (pid {manifest[spec.name]['pid']})")
                    continue
                proc = self.spawn(spec, 0)
                self.wait_healthy(spec, proc)
                self.say(f"{spec.name}: started (pid {proc.pid}, log {self._log_path(spec)})")
            self.wait_live([n for n in self.procs if n != "router"])
            if self.stopping.is_set():
                raise LauncherError("stopped while starting")
        except (LauncherError, BusError) as exc:
            self.say(f"FAILED {exc}")
            self.stop_all()
            return False
        self.say("READY " + ", ".join(s.name for s in self.order))
        self.ready = True
        return True

    def supervise(self) -> None:
        """Until SIGTERM, or until every service was stopped by `lfd down`."""
        while not self.stopping.is_set() and (self.procs or self.restart_at):
            now = time.monotonic()
            for name, proc in list(self.procs.items()):
                if proc.poll() is None:
                    continue
                del self.procs[name]
                self.on_exit(self.services[name], proc.returncode, now, proc.pid)
            for name, at in list(self.restart_at.items()):
                if now >= at and not self.stopping.is_set():
                    del self.restart_at[name]
                    self.restart(self.services[name])
            self.stopping.wait(0.2)

    def on_exit(self, spec: ServiceSpec, returncode: int, now: float, pid: int) -> None:
        reason = exit_reason(returncode)
        left = kill_group(pid)
        if left:
            self.say(f"{spec.name}: killed {left} process(es) it left behind (its chain workers, ...)")
        with locked_manifest(self.logs) as entries:
            entry = entries.get(spec.name, {})
            requested = bool(entry.get("stopping"))
            entry["last_exit"] = {"reason": reason, "at": time.strftime("%Y-%m-%dT%H:%M:%S"), "requested": requested}
            if requested or not should_restart(spec.restart, returncode):
                entries.pop(spec.name, None)
        if requested:
            self.say(f"{spec.name} stopped ({reason})")
            return
        ran_s = now - self.started_at.get(spec.name, now)
        if not should_restart(spec.restart, returncode):
            self.say(f"{spec.name} exited ({reason}) after {ran_s:.1f} s; restart policy {spec.restart!r}: not restarted")
            return
        self.crashes[spec.name] = 1 if ran_s >= STABLE_RUN_S else self.crashes.get(spec.name, 0) + 1
        delay = backoff_s(self.crashes[spec.name])
        last = tail(self._log_path(spec), 5).replace("\n", "\n    ")
        self.say(
            f"{spec.name} crashed ({reason}) after {ran_s:.1f} s; restarting in {delay:g} s "
            f"(crash {self.crashes[spec.name]} in a row). Last lines of its log:\n    {last}"
        )
        self.note_in_service_log(spec, f"{spec.name} crashed ({reason}); restarting in {delay:g} s")
        self.restart_at[spec.name] = now + delay

    def restart(self, spec: ServiceSpec) -> None:
        with locked_manifest(self.logs) as entries:
            entry = entries.get(spec.name)
            restarts = int(entry.get("restarts", 0)) + 1 if entry else 1
            if entry is not None and entry.get("stopping"):
                entries.pop(spec.name, None)
                return
        proc = self.spawn(spec, restarts)
        self.say(f"{spec.name}: restarted (pid {proc.pid}, restart {restarts})")

    def stop_all(self) -> None:
        """SIGTERM in stop order, SIGKILL after each service's grace period."""
        self.restart_at.clear()
        for name in stop_order(list(self.procs), self.services):
            proc = self.procs.get(name)
            if proc is None or proc.poll() is not None:
                continue
            with locked_manifest(self.logs) as entries:
                if name in entries:
                    entries[name]["stopping"] = True
            spec = self.services[name]
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(spec.stop_grace_s)
                self.say(f"{name}: stopped")
            except subprocess.TimeoutExpired:
                self.say(f"{name}: did not stop within {spec.stop_grace_s:g} s, killing")
                proc.kill()
                proc.wait()
            kill_group(proc.pid)
        with locked_manifest(self.logs) as entries:
            for name in list(self.procs):
                if entries.get(name, {}).get("supervisor") == os.getpid():
                    entries.pop(name, None)
        self.procs.clear()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.supervisor")
    parser.add_argument("--logs", type=Path, required=True)
    parser.add_argument("--router", required=True)
    parser.add_argument("--session")
    parser.add_argument("--timeout", type=float, default=90.0)
    parser.add_argument("services", nargs="*")
    args = parser.parse_args(argv)
    try:
        sup = Supervisor(args)
    except LauncherError as exc:
        print(f"FAILED {exc}", flush=True)
        return 1

    def on_signal(_signum: int, _frame: object) -> None:
        sup.stopping.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # `lfd up` may be gone when we print
    if not sup.start_all():
        return 1
    with contextlib.suppress(OSError):  # `lfd up` has what it needs: no more output there
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
    sup.supervise()
    if sup.stopping.is_set():
        sup.say("SIGTERM: stopping the services")
        sup.stop_all()
    sup.say("exiting")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
