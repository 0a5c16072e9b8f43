"""`lfd status`: the processes that hold a liveliness token on the bus, and what `lfd up`'s
supervisor knows of the services it runs (restarts, last exit)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from services.bus.cli import add_bus_args, bus_config_from_args
from services.bus.errors import BusError
from services.bus.node import Node, live_processes, query_stats
from tools.launcher import REPO_ROOT
from tools.supervisor import alive, read_manifest


def register(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--stats", action="store_true", help="also ask each service for its message counts")
    parser.add_argument(
        "--logs", type=Path, default=Path(os.environ.get("LFD_LOG_DIR", REPO_ROOT / "logs")), help="where `lfd up` keeps its run state (default ./logs)"
    )


def supervised(logs: Path) -> dict[str, dict]:
    """Per service `lfd up` started: pid, whether it runs, restarts, last exit."""
    out = {}
    for name, entry in read_manifest(logs.resolve()).items():
        out[name] = {
            "pid": entry.get("pid"),
            "running": alive(int(entry.get("pid", -1))),
            "restarts": int(entry.get("restarts", 0)),
            "last_exit": entry.get("last_exit"),
        }
    return out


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
    sup = supervised(args.logs)
    if args.json:
        live = [{"service": s, "instance": i, **({"stats": stats[(s, i)]} if (s, i) in stats else {})} for s, i in procs]
        if sup:
            for entry in live:
                if entry["service"] in sup:
                    entry["supervised"] = sup[entry["service"]]
        print(json.dumps(live))
        return 0
    if not procs:
        print("no live processes")
    for service, instance in procs:
        extra = ""
        if (service, instance) in stats:
            st = stats[(service, instance)]
            extra = f"  received {st['received']}  processed {st['processed']}  invalid {sum(st['invalid'].values())}"
        print(f"{service:<12} {instance}{extra}")
    if sup:
        print("supervised by lfd up:")
        for name, entry in sup.items():
            last = entry["last_exit"]
            why = f", last exit: {last['reason']} at {last['at']}" if last else ""
            state = "running" if entry["running"] else "not running"
            print(f"  {name:<12} pid {entry['pid']} {state}, {entry['restarts']} restarts{why}")
    return 0
