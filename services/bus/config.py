"""How a process joins the bus."""

from __future__ import annotations

import os
from typing import Literal

from pydantic import BaseModel, Field

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


class BusConfig(BaseModel):
    """Zenoh session settings. Defaults: a client of the router on loopback, no multicast."""

    mode: Literal["client", "peer", "router"] = Field(
        default="client", description="client of a router (default), peer, or router itself"
    )
    connect: list[str] = Field(
        default_factory=lambda: [os.environ.get("LFD_ROUTER", DEFAULT_ROUTER_ENDPOINT)],
        description="endpoints to connect to; LFD_ROUTER overrides the default",
    )
    listen: list[str] = Field(default_factory=list, description="endpoints to listen on (the router's port)")
    multicast_scouting: bool = Field(default=False, description="off: explicit endpoints only")
    connect_timeout_ms: int = Field(default=3000, gt=0, description="give up connecting after this long")
    session_id: str = Field(
        default_factory=lambda: os.environ.get("LFD_SESSION", "default"),
        description="recording session id (names the MCAP file); LFD_SESSION overrides",
    )
