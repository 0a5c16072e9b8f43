"""The Zenoh router every other process connects to: a Python session in router mode.

``python -m services.router --check`` exits 0 when a router answers (the compose health check).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from services.bus.cli import setup_logging
from services.bus.config import DEFAULT_ROUTER_ENDPOINT, BusConfig
from services.bus.errors import BusError
from services.bus.node import Node
from services.bus.signals import stop_on_signals

log = logging.getLogger("router")


def main(listen: list[str]) -> None:
    stop = stop_on_signals()
    cfg = BusConfig(mode="router", listen=listen, connect=[])
    with Node("router", cfg):
        log.info("router listening on %s", ", ".join(listen))
        stop.wait()
    log.info("router stopped")


def check(endpoint: str) -> int:
    try:
        with Node("router-check", BusConfig(connect=[endpoint], connect_timeout_ms=1000)):
            return 0
    except BusError as exc:
        print(exc, file=sys.stderr)
        return 1


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.router", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help=f"default $LFD_ROUTER_LISTEN or {DEFAULT_ROUTER_ENDPOINT}"
    )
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
        main(args.listen or [os.environ.get("LFD_ROUTER_LISTEN", DEFAULT_ROUTER_ENDPOINT)])
    except BusError as exc:
        print(f"router: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
