"""The executor service: wires :class:`services.executor.core.ExecutorCore` to the bus.

One thread takes the inbox in bus order and publishes what the core returns, so the outputs
are a function of the ordered inputs (see :mod:`services.executor.core` for the modes and
the lockstep protocol).
"""

from __future__ import annotations

import argparse
import logging

from robot.kinematics import Pr2Kinematics
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.serve import serve
from services.bus.signals import stop_on_signals
from services.executor.acks import with_acks
from services.executor.config import ExecutorConfig
from services.executor.core import ExecutorCore

log = logging.getLogger("executor")


def main(cfg: ExecutorConfig) -> None:
    stop = stop_on_signals()
    core = ExecutorCore(Pr2Kinematics(), cfg, cfg.skill)
    serve("executor", cfg.bus, with_acks(core), stop=stop)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.executor", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    args = parser.parse_args()
    setup_logging(args)
    try:
        main(ExecutorConfig(bus=bus_config_from_args(args)))
    except BusError as exc:
        raise SystemExit(f"executor: {exc}") from None
