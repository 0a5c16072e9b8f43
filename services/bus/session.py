"""Open a Zenoh session from a :class:`BusConfig`, with one-line errors."""

from __future__ import annotations

import json
import logging

import zenoh

from services.bus.config import BusConfig
from services.bus.errors import BusError, EndpointInUseError, RouterUnreachableError

log = logging.getLogger(__name__)


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("connect/endpoints", json.dumps(cfg.connect if cfg.mode != "router" else []))
    conf.insert_json5("listen/endpoints", json.dumps(cfg.listen))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(cfg.mode != "client"))
    if cfg.mode == "client":
        conf.insert_json5("connect/timeout_ms", json.dumps(cfg.connect_timeout_ms))
        conf.insert_json5("connect/exit_on_failure", "true")
    # Replay and recording must never drop a message: keep the reliable channel's queues blocking.
    conf.insert_json5("transport/unicast/lowlatency", "false")
    return conf


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Open the session or raise a :class:`BusError` whose message is one readable line."""
    try:
        return zenoh.open(zenoh_config(cfg))
    except zenoh.ZError as exc:
        text = str(exc)
        lowered = text.lower()
        if "address already in use" in lowered or "addrinuse" in lowered or "os error 98" in lowered:
            raise EndpointInUseError(f"cannot listen on {', '.join(cfg.listen)}: address already in use") from None
        if cfg.mode == "client":
            raise RouterUnreachableError(
                f"cannot reach the Zenoh router at {', '.join(cfg.connect)} (is `lfd up router` running?)"
            ) from None
        raise BusError(f"cannot open a Zenoh session: {text.splitlines()[0] if text else exc!r}") from None
