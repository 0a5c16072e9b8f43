"""Run the stack as local processes from docker-compose.yml (the one source of truth).

From each compose service we take its ``command``, ``environment``, ``depends_on``,
``healthcheck``, ``stop_grace_period`` and ``restart`` policy. Locally every process binds to loopback: the
network variables ``LFD_ROUTER`` and ``LFD_ROUTER_LISTEN`` are set to the local router
endpoint instead of the container network's, and ``python`` means this interpreter.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from services.bus.config import DEFAULT_ROUTER_ENDPOINT

REPO_ROOT = Path(__file__).resolve().parent.parent
COMPOSE_FILE = REPO_ROOT / "docker-compose.yml"
#: Variables that describe the container network; the launcher sets them itself.
NETWORK_VARIABLES = ("LFD_ROUTER", "LFD_ROUTER_LISTEN")


class LauncherError(RuntimeError):
    """A problem with the service definitions or with starting/stopping them."""


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    command: tuple[str, ...]
    environment: dict[str, str] = field(default_factory=dict)
    depends_on: tuple[str, ...] = ()
    healthcheck: tuple[str, ...] | None = None
    stop_grace_s: float = 10.0
    #: label ``lfd.stop-first``: a data source that `lfd down` stops before everything else
    stop_first: bool = False
    #: compose's ``restart`` policy: ``no``, ``on-failure[:N]``, ``always``, ``unless-stopped``
    #: (`lfd up`'s supervisor follows it, see tools/supervisor.py)
    restart: str = "no"

    def local_argv(self) -> list[str]:
        """The command with ``python`` replaced by this interpreter."""
        argv = list(self.command)
        if argv and argv[0] in ("python", "python3"):
            argv[0] = sys.executable
        return argv

    def local_env(self, router_endpoint: str = DEFAULT_ROUTER_ENDPOINT) -> dict[str, str]:
        env = dict(os.environ)
        env.update({k: v for k, v in self.environment.items() if k not in NETWORK_VARIABLES})
        env["LFD_ROUTER"] = router_endpoint
        env["LFD_ROUTER_LISTEN"] = router_endpoint
        env["PYTHONUNBUFFERED"] = "1"
        return env


_VAR = re.compile(r"\$\{(\w+)(?::-([^}]*))?\}")


def _interpolate(value: str) -> str:
    """Compose's ``${VAR}`` and ``${VAR:-default}`` substitution."""
    return _VAR.sub(lambda m: os.environ.get(m.group(1)) or (m.group(2) or ""), value)


def _duration_s(text: str | int | float | None, default: float) -> float:
    if text is None:
        return default
    if isinstance(text, (int, float)):
        return float(text)
    total, matched = 0.0, False
    for number, unit in re.findall(r"(\d+(?:\.\d+)?)(ms|s|m|h)", text):
        matched = True
        total += float(number) * {"ms": 0.001, "s": 1.0, "m": 60.0, "h": 3600.0}[unit]
    if not matched:
        raise LauncherError(f"cannot read duration {text!r} in {COMPOSE_FILE.name}")
    return total


def load_services(path: Path = COMPOSE_FILE) -> dict[str, ServiceSpec]:
    """The services of the compose file, in file order."""
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise LauncherError(f"cannot read {path}: {exc}") from None
    services: dict[str, ServiceSpec] = {}
    for name, body in (doc.get("services") or {}).items():
        command = body.get("command")
        if not isinstance(command, list) or not command:
            raise LauncherError(f"service {name!r} in {path.name} needs a command list")
        env = body.get("environment") or {}
        if isinstance(env, list):
            env = dict(item.split("=", 1) for item in env)
        depends = body.get("depends_on") or {}
        labels = body.get("labels") or {}
        if isinstance(labels, list):
            labels = dict(item.split("=", 1) for item in labels)
        health = (body.get("healthcheck") or {}).get("test")
        if health and health[0] in ("CMD", "CMD-SHELL"):
            health = health[1:]
        services[name] = ServiceSpec(
            name=name,
            command=tuple(_interpolate(str(c)) for c in command),
            environment={k: _interpolate(str(v)) for k, v in env.items()},
            depends_on=tuple(depends),
            healthcheck=tuple(health) if health else None,
            stop_grace_s=_duration_s(body.get("stop_grace_period"), 10.0),
            stop_first=str(labels.get("lfd.stop-first", "false")).lower() == "true",
            restart=str(body.get("restart", "no")),
        )
    return services


def stop_order(started: list[str], services: dict[str, ServiceSpec]) -> list[str]:
    """Data sources (``lfd.stop-first``) first, then the rest in reverse start order."""
    first = [n for n in reversed(started) if n in services and services[n].stop_first]
    return first + [n for n in reversed(started) if n not in first]


def start_order(services: dict[str, ServiceSpec], wanted: list[str] | None = None) -> list[ServiceSpec]:
    """``wanted`` (default: all) plus their dependencies, dependencies first."""
    names = list(wanted) if wanted else list(services)
    unknown = [n for n in names if n not in services]
    if unknown:
        raise LauncherError(f"unknown service(s) {', '.join(unknown)}; known: {', '.join(services)}")
    order: list[str] = []
    visiting: set[str] = set()

    def visit(name: str) -> None:
        if name in order:
            return
        if name in visiting:
            raise LauncherError(f"dependency cycle through {name!r}")
        visiting.add(name)
        for dep in services[name].depends_on:
            if dep not in services:
                raise LauncherError(f"{name!r} depends on unknown service {dep!r}")
            visit(dep)
        visiting.discard(name)
        order.append(name)

    for n in names:
        visit(n)
    return [services[n] for n in order]
