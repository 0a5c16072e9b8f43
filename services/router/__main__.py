"""The Zenoh router every other process connects to: a Python session in router mode.

``python -m services.router [--listen ENDPOINT]... [--connect ROUTER]... [--acl topics|FILE]``

One router per host: the host's services connect to it, and it connects to the other hosts'
routers (``--connect``, retried for ever). With ``$LFD_TLS_DIR`` every ``tls/`` link is mutual
TLS; ``--acl topics`` (or ``$LFD_ACL``) enforces who may publish the protected topics
(:mod:`services.bus.security`). deploy/README.md describes a multi-host deployment.

``python -m services.router --check`` exits 0 when a router answers (the compose health check).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

import zenoh

from schemas import messages as m
from schemas import topics as T
from services.bus.cli import setup_logging
from services.bus.config import DEFAULT_ROUTER_ENDPOINT, BusConfig
from services.bus.errors import BusError
from services.bus.node import Node
from services.bus.signals import stop_on_signals

log = logging.getLogger("router")


def main(listen: list[str], peers: list[str], acl: str | None) -> None:
    stop = stop_on_signals()
    values: dict[str, object] = {"mode": "router", "listen": listen, "connect": peers}
    if acl is not None:
        values["acl"] = acl
    cfg = BusConfig(**values)  # type: ignore[arg-type]
    with Node("router", cfg) as node:
        report_presence(node)
        log.info(
            "router listening on %s%s%s%s",
            ", ".join(listen),
            f"; peers {', '.join(peers)}" if peers else "",
            "; mutual TLS" if cfg.tls_dir else "",
            f"; access control {cfg.acl}" if cfg.acl else "",
        )
        stop.wait()
    log.info("router stopped")


def report_presence(node: Node) -> None:
    """Publish a :class:`~schemas.messages.Presence` each time a service of the stack joins or
    leaves the bus (its liveliness token), so that the rest of the stack hears of a crash as
    an ordered, recorded input. Stamped 0: a router has no sim time (subscribing to the clock
    for one would make every clock publisher match the router before its real consumers,
    and Zenoh drops what is published before a match)."""
    pub = node.publisher(T.PRESENCE)

    def on_token(sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr)[len(T.ALIVE_PREFIX) + 1 :].split("/")
        if len(parts) < 2 or parts[0] not in T.SERVICES or (parts[0] == "router" and parts[1] == node.instance):
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        (log.info if alive else log.warning)("%s/%s %s the bus", parts[0], parts[1], "joined" if alive else "left")
        pub.publish(m.Presence(stamp_ns=0, service=parts[0], instance=parts[1], alive=alive, router=node.instance))

    node.watch_liveliness(f"{T.ALIVE_PREFIX}/**", on_token, history=False)


def check(endpoint: str) -> int:
    try:
        with Node("router-check", BusConfig(connect=[endpoint], connect_timeout_ms=1000)):
            return 0
    except BusError as exc:
        print(exc, file=sys.stderr)
        return 1


def _split(values: list[str] | None, env: str) -> list[str]:
    if values:
        return list(values)
    return [v for v in os.environ.get(env, "").split(",") if v]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.router", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help=f"default $LFD_ROUTER_LISTEN (comma-separated) or {DEFAULT_ROUTER_ENDPOINT}"
    )
    parser.add_argument(
        "--connect", action="append", metavar="ROUTER", help="another host's router, e.g. tls/host-b:7447 (default $LFD_ROUTER_PEERS, comma-separated)"
    )
    parser.add_argument("--acl", metavar="topics|FILE", help="access control: 'topics' (the topic table's producers) or a JSON5 file")
    parser.add_argument(
        "--check",
        metavar="ENDPOINT",
        nargs="?",
        const=os.environ.get("LFD_ROUTER", DEFAULT_ROUTER_ENDPOINT),
        help="probe a router (default $LFD_ROUTER) and exit 0 if it answers",
    )
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args()
    setup_logging(args)
    if args.check:
        raise SystemExit(check(args.check))
    try:
        main(_split(args.listen, "LFD_ROUTER_LISTEN") or [DEFAULT_ROUTER_ENDPOINT], _split(args.connect, "LFD_ROUTER_PEERS"), args.acl)
    except BusError as exc:
        print(f"router: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
