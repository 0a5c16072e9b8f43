"""The planner: performs the learned task, sequenced by Algorithm 1 (paper 3.2.4) or the learned FSA (paper 4.2).

One thread takes the inbox in bus order (demonstrations, segmentations, object poses, robot
state, teleop events, executor status); :class:`services.planner.replay.PlannerCore` decides,
so the outputs (task FSA, decisions, skill requests, planner status) are a function of the
ordered inputs. ``--default-method`` sets how a replay_task without a method is sequenced.
"""

from __future__ import annotations

import argparse
import logging
import typing

from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.serve import serve
from services.bus.signals import stop_on_signals
from schemas.messages import SequencingMethod
from services.planner.config import PlannerConfig, ReplayConfig
from services.planner.replay import PlannerCore

log = logging.getLogger("planner")


def main(cfg: PlannerConfig) -> None:
    stop = stop_on_signals()
    core = PlannerCore(cfg.replay)
    serve("planner", cfg.bus, core.handle, stop=stop)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.planner", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--default-method", choices=typing.get_args(SequencingMethod), default=ReplayConfig().default_method,
        help="sequencing of a replay_task event that names no method (default %(default)s)",
    )
    add_bus_args(parser)
    args = parser.parse_args()
    setup_logging(args)
    try:
        main(PlannerConfig(bus=bus_config_from_args(args), replay=ReplayConfig(default_method=args.default_method)))
    except BusError as exc:
        raise SystemExit(f"planner: {exc}") from None
