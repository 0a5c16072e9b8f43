"""`lfd schemas dump DIR`: write the JSON Schema of every topic's model, plus the topic table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from schemas.base import SCHEMA_VERSION
from schemas.topics import TOPICS


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    dump = sub.add_parser("dump", help="write <DIR>/<Model>.schema.json and <DIR>/topics.json")
    dump.add_argument("dir", type=Path)
    sub.add_parser("list", help="print the topic table")


def run(args: argparse.Namespace) -> int:
    if args.action == "list":
        for t in TOPICS:
            print(f"{t.key:<34} {t.model.__name__:<18} {','.join(t.producers):<24} -> {','.join(t.consumers) or '-'}")
        return 0
    args.dir.mkdir(parents=True, exist_ok=True)
    table = []
    for t in TOPICS:
        path = args.dir / f"{t.model.__name__}.schema.json"
        path.write_text(json.dumps(t.model.model_json_schema(), indent=2) + "\n")
        table.append(
            {
                "key": t.key,
                "model": t.model.__name__,
                "schema": path.name,
                "schema_name": t.schema_name,
                "producers": list(t.producers),
                "consumers": list(t.consumers),
                "description": t.description,
            }
        )
    (args.dir / "topics.json").write_text(json.dumps({"version": SCHEMA_VERSION, "topics": table}, indent=2) + "\n")
    print(f"wrote {len(table)} schemas and topics.json to {args.dir}")
    return 0
