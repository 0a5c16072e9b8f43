"""Open a Zenoh session from a :class:`BusConfig`, with one-line errors."""

from __future__ import annotations

import json
import logging

import zenoh

from services.bus.config import BusConfig
from services.bus.errors import BusError, EndpointInUseError, RouterUnreachableError
from services.bus.security import acl_json5, resolve_identity, tls_settings

log = logging.getLogger(__name__)


def zenoh_config(cfg: BusConfig, *, service: str | None = None) -> zenoh.Config:
    """The Zenoh configuration of ``cfg``; ``service`` names the certificate to present when
    ``cfg.tls_dir`` is set (see :mod:`services.bus.security`)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("connect/endpoints", json.dumps(cfg.connect))
    conf.insert_json5("listen/endpoints", json.dumps(cfg.listen))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(cfg.mode != "client"))
    if cfg.mode == "client":
        conf.insert_json5("connect/timeout_ms", json.dumps(cfg.connect_timeout_ms))
        conf.insert_json5("connect/exit_on_failure", "true")
    else:
        # a router keeps trying the other hosts' routers for ever, and never exits for them
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
    # Losing the router (it crashed, a cable): try again soon, so little is lost once it is back.
    retry = {"period_init_ms": cfg.reconnect_period_ms, "period_max_ms": cfg.reconnect_period_max_ms, "period_increase_factor": 2}
    conf.insert_json5("connect/retry", json.dumps(retry))
    # Replay and recording must never drop a message: keep the reliable channel's queues blocking.
    conf.insert_json5("transport/unicast/lowlatency", "false")
    if cfg.tls_dir is not None:
        identity = resolve_identity(cfg.tls_dir, cfg.identity, service)
        tls = tls_settings(cfg.tls_dir, identity, listening=bool(cfg.listen))
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    if cfg.acl:
        if cfg.mode != "router":
            raise BusError("access control (LFD_ACL / --acl) is enforced by routers; a client or peer cannot take it")
        try:
            conf.insert_json5("access_control", acl_json5(cfg.acl))
        except zenoh.ZError as exc:
            raise BusError(f"the access-control rules do not parse: {str(exc).splitlines()[0]}") from None
    return conf


def open_session(cfg: BusConfig, *, service: str | None = None) -> zenoh.Session:
    """Open the session or raise a :class:`BusError` whose message is one readable line."""
    conf = zenoh_config(cfg, service=service)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        text = str(exc)
        lowered = text.lower()
        if "address already in use" in lowered or "addrinuse" in lowered or "os error 98" in lowered:
            raise EndpointInUseError(f"cannot listen on {', '.join(cfg.listen)}: address already in use") from None
        if cfg.mode == "client":
            hint = " (is `lfd up router` running?)" if cfg.tls_dir is None else " (TLS: is the router's certificate signed by the same CA, naming this host?)"
            raise RouterUnreachableError(f"cannot reach the Zenoh router at {', '.join(cfg.connect)}{hint}") from None
        raise BusError(f"cannot open a Zenoh session: {text.splitlines()[0] if text else exc!r}") from None
