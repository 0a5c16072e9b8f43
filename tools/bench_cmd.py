"""`lfd bench NAME`: benchmarks that print one JSON document on stdout.

Each benchmark is a module ``tools/bench_<name>.py`` with ``register(parser)`` and
``run(args) -> int``, the same contract as a top-level command.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: benchmark name -> module
BENCHMARKS: dict[str, str] = {
    "bus": "tools.bench_bus",
    "load": "tools.bench_load",
    "sim": "tools.bench_sim",
    "perception": "tools.bench_perception",
    "segment": "tools.bench_segment",
    "dmp": "tools.bench_dmp",
    "fsa": "tools.bench_fsa",
    "skills": "tools.bench_skills",
    "integration": "tools.bench_integration",
}


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(BENCHMARKS), help="which benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own arguments")


def run(args: argparse.Namespace) -> int:
    try:
        module = importlib.import_module(BENCHMARKS[args.name])
    except ModuleNotFoundError as exc:
        if exc.name == BENCHMARKS[args.name]:
            print(f"lfd bench {args.name}: not available in this build", file=sys.stderr)
            return 2
        raise
    parser = argparse.ArgumentParser(prog=f"lfd bench {args.name}")
    module.register(parser)
    return int(module.run(parser.parse_args(args.rest)) or 0)
