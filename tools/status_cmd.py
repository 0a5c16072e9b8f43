"""`lfd status`: the processes that hold a liveliness token on the bus."""

from __future__ import annotations

import argparse
import json
import sys

from services.bus.cli import add_bus_args, bus_config_from_args
from services.bus.errors import BusError
from services.bus.node import Node, live_processes, query_stats


def register(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--stats", action="store_true", help="also ask each service for its message counts")


def run(args: argparse.Namespace) -> int:
    try:
        with Node("status", bus_config_from_args(args)) as node:
            procs = [(s, i) for s, i in live_processes(node.session) if s != "status"]
            stats = {}
            if args.stats:
                for service in sorted({s for s, _ in procs}):
                    for entry in query_stats(node.session, service):
                        stats[(service, entry["instance"])] = entry
    except BusError as exc:
        print(f"lfd status: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps([{"service": s, "instance": i, **({"stats": stats[(s, i)]} if (s, i) in stats else {})} for s, i in procs]))
        return 0
    if not procs:
        print("no live processes")
    for service, instance in procs:
        extra = ""
        if (service, instance) in stats:
            st = stats[(service, instance)]
            extra = f"  received {st['received']}  processed {st['processed']}  invalid {sum(st['invalid'].values())}"
        print(f"{service:<12} {instance}{extra}")
    return 0
