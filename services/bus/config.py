"""How a process joins the bus."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


def _env_path(name: str) -> Path | None:
    value = os.environ.get(name)
    return Path(value) if value else None


class BusConfig(BaseModel):
    """Zenoh session settings. Defaults: a client of the router on loopback, no multicast,
    no certificates (``tcp`` on 127.0.0.1). Multi-host deployments set ``tls_dir`` (mutual TLS:
    every process presents its own certificate) and, on routers, ``acl`` (see
    :mod:`services.bus.security` and deploy/README.md)."""

    mode: Literal["client", "peer", "router"] = Field(
        default="client", description="client of a router (default), peer, or router itself"
    )
    connect: list[str] = Field(
        default_factory=lambda: [os.environ.get("LFD_ROUTER", DEFAULT_ROUTER_ENDPOINT)],
        description="endpoints to connect to; LFD_ROUTER overrides the default (a router: the other hosts' routers)",
    )
    listen: list[str] = Field(default_factory=list, description="endpoints to listen on (the router's port)")
    multicast_scouting: bool = Field(default=False, description="off: explicit endpoints only")
    connect_timeout_ms: int = Field(default=3000, gt=0, description="give up connecting after this long")
    reconnect_period_ms: int = Field(
        default=100,
        gt=0,
        description="after losing its router, a client tries again after this long, doubling up to reconnect_period_max_ms",
    )
    reconnect_period_max_ms: int = Field(default=400, gt=0, description="the longest wait between two reconnection attempts")
    session_id: str = Field(
        default_factory=lambda: os.environ.get("LFD_SESSION", "default"),
        description="recording session id (names the MCAP file); LFD_SESSION overrides",
    )
    tls_dir: Path | None = Field(
        default_factory=lambda: _env_path("LFD_TLS_DIR"),
        description=(
            "folder of ca.crt and <identity>.crt/.key (deploy/make-certs.sh); set: mutual TLS on every tls/ endpoint. "
            "$LFD_TLS_DIR overrides"
        ),
    )
    identity: str | None = Field(
        default_factory=lambda: os.environ.get("LFD_IDENTITY") or None,
        description="certificate name to present (default: the service's name); $LFD_IDENTITY overrides",
    )
    acl: str | None = Field(
        default_factory=lambda: os.environ.get("LFD_ACL") or None,
        description=(
            "routers only: 'topics' enforces the topic table's producers on the protected topics "
            "(services.bus.security.PROTECTED_TOPICS), or the path of a JSON5 file holding Zenoh's access_control block; "
            "$LFD_ACL overrides"
        ),
    )
