"""`lfd up [SERVICE...]` and `lfd down`: the stack as local processes (see tools/launcher.py)."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from services.bus.config import DEFAULT_ROUTER_ENDPOINT, BusConfig
from services.bus.errors import BusError
from services.bus.node import Node, live_processes
from tools.launcher import REPO_ROOT, LauncherError, ServiceSpec, load_services, start_order, stop_order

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


# ----------------------------------------------------------------------------- state


def _manifest_path(logs: Path) -> Path:
    return logs / "run" / "stack.json"


def _load_manifest(logs: Path) -> dict[str, dict]:
    try:
        return json.loads(_manifest_path(logs).read_text())
    except (OSError, ValueError):
        return {}


def _save_manifest(logs: Path, entries: dict[str, dict]) -> None:
    path = _manifest_path(logs)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(entries, indent=2))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie child of ours counts as gone.
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)
        return done == 0
    except ChildProcessError:
        return True


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


# ----------------------------------------------------------------------------- up


def _wait_healthy(spec: ServiceSpec, proc: subprocess.Popen, env: dict[str, str], log_path: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise LauncherError(f"{spec.name} exited with code {proc.returncode}; last lines of {log_path}:\n{_tail(log_path)}")
        if spec.healthcheck:
            argv = list(spec.healthcheck)
            if argv[0] in ("python", "python3"):
                argv[0] = sys.executable
            if subprocess.run(argv, env=env, cwd=REPO_ROOT, capture_output=True).returncode == 0:
                return
        else:
            return
        time.sleep(0.5)
    raise LauncherError(f"{spec.name} not healthy after {timeout_s:.0f} s; last lines of {log_path}:\n{_tail(log_path)}")


def _wait_live(names: list[str], router: str, procs: dict[str, tuple[subprocess.Popen, Path]], timeout_s: float) -> None:
    if not names:
        return
    deadline = time.monotonic() + timeout_s
    with Node("launcher", BusConfig(connect=[router])) as node:
        while True:
            live = {service for service, _ in live_processes(node.session, timeout_s=1.0)}
            missing = [n for n in names if n not in live]
            if not missing:
                return
            for n in missing:
                proc, log_path = procs[n]
                if proc.poll() is not None:
                    raise LauncherError(f"{n} exited with code {proc.returncode}; last lines of {log_path}:\n{_tail(log_path)}")
            if time.monotonic() > deadline:
                raise LauncherError(f"not live after {timeout_s:.0f} s: {', '.join(missing)} (see logs/<service>.log)")
            time.sleep(0.3)


def up(args: argparse.Namespace) -> int:
    services = load_services()
    order = start_order(services, args.services)
    logs = args.logs.resolve()
    logs.mkdir(parents=True, exist_ok=True)
    manifest = {n: e for n, e in _load_manifest(logs).items() if _alive(e["pid"])}
    started: dict[str, tuple[subprocess.Popen, Path]] = {}
    try:
        for spec in order:
            if spec.name in manifest:
                print(f"{spec.name}: already running (pid {manifest[spec.name]['pid']})")
                continue
            env = spec.local_env(args.router)
            env["LFD_LOG_DIR"] = str(logs)
            if args.session:
                env["LFD_SESSION"] = args.session
            log_path = logs / f"{spec.name}.log"
            with open(log_path, "ab") as log_file:
                proc = subprocess.Popen(
                    spec.local_argv(), cwd=REPO_ROOT, env=env, stdout=log_file, stderr=subprocess.STDOUT, start_new_session=True
                )
            started[spec.name] = (proc, log_path)
            manifest[spec.name] = {"pid": proc.pid, "argv": spec.local_argv(), "grace_s": spec.stop_grace_s, "log": str(log_path)}
            _save_manifest(logs, manifest)
            if spec.healthcheck:
                _wait_healthy(spec, proc, env, log_path, args.timeout)
            print(f"{spec.name}: started (pid {proc.pid}, log {log_path})")
        _wait_live([n for n in started if n != "router"], args.router, started, args.timeout)
    except (LauncherError, BusError) as exc:
        print(f"lfd up: {exc}", file=sys.stderr)
        print("lfd up: stopping what was started", file=sys.stderr)
        _stop({n: manifest[n] for n in started}, list(started))
        _save_manifest(logs, {n: e for n, e in manifest.items() if n not in started})
        return 1
    print("stack up:", ", ".join(s.name for s in order))
    return 0


# ----------------------------------------------------------------------------- down


def _stop(entries: dict[str, dict], started: list[str]) -> None:
    """SIGTERM in stop order (see :func:`tools.launcher.stop_order`); SIGKILL after each
    service's grace period."""
    try:
        services = load_services()
    except LauncherError:
        services = {}
    for name in stop_order(started, services):
        entry = entries[name]
        pid = entry["pid"]
        if not _alive(pid):
            continue
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            continue
        deadline = time.monotonic() + float(entry.get("grace_s", 10.0))
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        if _alive(pid):
            print(f"{name}: did not stop within {entry.get('grace_s')} s, killing", file=sys.stderr)
            os.kill(pid, signal.SIGKILL)
        print(f"{name}: stopped")


def down(args: argparse.Namespace) -> int:
    logs = args.logs.resolve()
    manifest = _load_manifest(logs)
    names = [n for n in manifest if not args.services or n in args.services]
    unknown = [n for n in args.services if n not in manifest]
    if unknown:
        print(f"lfd down: not running: {', '.join(unknown)}", file=sys.stderr)
    _stop(manifest, names)
    _save_manifest(logs, {n: e for n, e in manifest.items() if n not in names})
    return 0
