"""The recorder service: every topic of the bus into MCAP, ``<dir>/<session>.mcap``.

``python -m services.recorder [--out DIR] [--session ID] [--connect ENDPOINT]``

Parses the flags (shared with ``lfd record``) into a :class:`RecorderConfig` and runs
:func:`services.recorder.service.run` until SIGINT or SIGTERM; the threads and the teardown
order are described there.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pydantic import ValidationError

from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.signals import stop_on_signals
from services.recorder.config import FLUSH_PERIOD_MAX_S, RecorderConfig

#: docker-compose.yml's stop_grace_period for the recorder (draining, the MCAP summary), s
RECORDER_GRACE_S = 30.0
from services.recorder.errors import RecorderError
from services.recorder.service import run
from services.recording.errors import RecordingError


def main(cfg: RecorderConfig) -> None:
    """Record until SIGINT or SIGTERM."""
    run(cfg, stop_on_signals(default_grace_s=RECORDER_GRACE_S))


def add_recorder_args(parser: argparse.ArgumentParser) -> None:
    """The recorder's flags (shared with ``lfd record``)."""
    parser.add_argument("--out", type=Path, metavar="DIR", help="output folder (default $LFD_LOG_DIR or ./logs)")
    parser.add_argument("--rotate-mb", type=float, metavar="MB", help="rotate files above this size (default 512)")
    parser.add_argument("--flush-s", type=float, metavar="S", help=f"flush period, at most {FLUSH_PERIOD_MAX_S:g} s (default 0.5)")
    parser.add_argument("--no-foxglove", action="store_true", help="do not write the Foxglove channels")
    parser.add_argument("--object-shapes", type=Path, metavar="FILE", help="object boxes for the Foxglove scene (default deploy/object-shapes.json)")
    add_bus_args(parser)


def config_from_args(args: argparse.Namespace) -> RecorderConfig:
    values: dict[str, object] = {"bus": bus_config_from_args(args)}
    if args.out is not None:
        values["output_dir"] = args.out
    if args.rotate_mb is not None:
        values["rotate_size_mb"] = args.rotate_mb
    if args.flush_s is not None:
        values["flush_period_s"] = args.flush_s
    if args.no_foxglove:
        values["foxglove"] = False
    if args.object_shapes is not None:
        values["object_shapes"] = args.object_shapes
    return RecorderConfig(**values)


def cli(argv: list[str] | None = None, *, prog: str = "python -m services.recorder") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    add_recorder_args(parser)
    args = parser.parse_args(argv)
    setup_logging(args)
    return run_from_args(args, prog=prog)


def run_from_args(args: argparse.Namespace, *, prog: str) -> int:
    try:
        main(config_from_args(args))
    except ValidationError as exc:
        first = exc.errors()[0]
        print(f"{prog}: bad configuration: {'.'.join(str(p) for p in first['loc'])}: {first['msg']}", file=sys.stderr)
        return 2
    except (BusError, RecorderError, RecordingError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(cli())
