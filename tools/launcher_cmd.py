"""`lfd up [SERVICE...]` and `lfd down`: the stack as local processes (see tools/launcher.py),
supervised: `lfd up` leaves a supervisor behind that restarts crashed services
(tools/supervisor.py); `lfd down` stops them in order."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from services.bus.config import DEFAULT_ROUTER_ENDPOINT
from tools.launcher import REPO_ROOT, LauncherError, load_services, start_order, stop_order
from tools.supervisor import alive, kill_group, locked_manifest, read_manifest

DEFAULT_LOG_DIR = Path(os.environ.get("LFD_LOG_DIR", REPO_ROOT / "logs"))


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--logs", type=Path, default=DEFAULT_LOG_DIR, help="folder for service logs, recordings and the run state (default ./logs)"
    )
    if parser.prog.endswith("up"):
        parser.add_argument("services", nargs="*", help="services to start (default: all), with their dependencies")
        parser.add_argument("--router", default=os.environ.get("LFD_ROUTER", DEFAULT_ROUTER_ENDPOINT), help="router endpoint")
        parser.add_argument("--session", default=os.environ.get("LFD_SESSION"), help="session id for the recording")
        parser.add_argument("--timeout", type=float, default=90.0, help="seconds to wait for each service to come up")
    else:
        parser.add_argument("services", nargs="*", help="services to stop (default: all that `lfd up` started)")


def run(args: argparse.Namespace) -> int:
    try:
        return up(args) if args.command == "up" else down(args)
    except LauncherError as exc:
        print(f"lfd {args.command}: {exc}", file=sys.stderr)
        return 1


# ----------------------------------------------------------------------------- up


def up(args: argparse.Namespace) -> int:
    """Start a supervisor (tools/supervisor.py) for the services and relay its progress until
    the stack is up (0) or could not be (1, with everything it started stopped again)."""
    services = load_services()
    start_order(services, args.services)  # unknown services and cycles: a clear error before anything starts
    logs = args.logs.resolve()
    logs.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "tools.supervisor", "--logs", str(logs), "--router", args.router, "--timeout", f"{args.timeout:g}"]
    if args.session:
        argv += ["--session", args.session]
    argv += list(args.services)
    with open(logs / "supervisor.log", "ab") as err:
        proc = subprocess.Popen(argv, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=err, text=True, start_new_session=True)
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            line = line.rstrip("\n")
            if line.startswith("READY"):
                print("stack up:", line.removeprefix("READY").strip())
                proc.stdout.close()
                return 0
            if line.startswith("FAILED"):
                rest = proc.stdout.read()
                print(f"lfd up: {line.removeprefix('FAILED').strip()}{chr(10) + rest.rstrip() if rest.strip() else ''}", file=sys.stderr)
                print("lfd up: stopped what was started", file=sys.stderr)
                proc.wait(60)
                return 1
            print(line)
    except KeyboardInterrupt:
        proc.terminate()  # the supervisor stops what it started
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(120)
        raise
    code = proc.wait(30)
    print(f"lfd up: the supervisor exited ({code}) before the stack was up; see {logs / 'supervisor.log'}", file=sys.stderr)
    return 1


# ----------------------------------------------------------------------------- down


def _stop(logs: Path, names: list[str]) -> None:
    """SIGTERM in stop order (see :func:`tools.launcher.stop_order`), SIGKILL after each
    service's grace period; each is marked ``stopping`` first, so its supervisor lets it go."""
    try:
        services = load_services()
    except LauncherError:
        services = {}
    manifest = read_manifest(logs)
    supervisors = {int(e["supervisor"]) for n, e in manifest.items() if n in names and e.get("supervisor")}
    for name in stop_order([n for n in manifest if n in names], services):
        with locked_manifest(logs) as entries:
            entry = entries.get(name)
            if entry is None:
                continue
            entry["stopping"] = True
            pid, grace_s = int(entry["pid"]), float(entry.get("grace_s", 10.0))
        if alive(pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            deadline = time.monotonic() + grace_s
            while alive(pid) and time.monotonic() < deadline:
                time.sleep(0.1)
            if alive(pid):
                print(f"{name}: did not stop within {grace_s:g} s, killing", file=sys.stderr)
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            kill_group(pid)  # what it left behind (each service is a process group of its own)
        with locked_manifest(logs) as entries:
            if entries.get(name, {}).get("pid") == pid:
                entries.pop(name, None)
        print(f"{name}: stopped")
    # a supervisor left with nothing to supervise exits by itself; one that does not (still
    # starting a service, or its manifest gone) is stopped, so `lfd down` leaves nothing behind
    deadline = time.monotonic() + 5.0
    while any(alive(pid) and pid != os.getpid() for pid in supervisors) and time.monotonic() < deadline:
        time.sleep(0.1)
    for pid in supervisors:
        if pid != os.getpid() and alive(pid):
            print(f"supervisor (pid {pid}): still running with nothing to supervise, stopping it", file=sys.stderr)
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            deadline = time.monotonic() + 5.0
            while alive(pid) and time.monotonic() < deadline:
                time.sleep(0.1)
            kill_group(pid)


def down(args: argparse.Namespace) -> int:
    logs = args.logs.resolve()
    manifest = read_manifest(logs)
    names = [n for n in manifest if not args.services or n in args.services]
    unknown = [n for n in args.services if n not in manifest]
    if unknown:
        print(f"lfd down: not running: {', '.join(unknown)}", file=sys.stderr)
    _stop(logs, names)
    return 0
