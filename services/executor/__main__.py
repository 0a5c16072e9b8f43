"""The executor service: wires :class:`services.executor.core.ExecutorCore` to the bus.

One thread takes the inbox in bus order and publishes what the core returns, so the outputs
are a function of the ordered inputs (see :mod:`services.executor.core` for the modes and
the lockstep protocol).
"""

from __future__ import annotations

import argparse
import logging
import os

from pydantic import ValidationError

from robot.kinematics import Pr2Kinematics
from services.bus.cli import add_bus_args, bus_config_from_args, env_float, setup_logging
from services.bus.errors import BusError
from services.bus.serve import serve
from services.bus.signals import stop_on_signals
from services.executor.acks import with_acks
from services.executor.config import ExecutorConfig
from services.executor.core import ExecutorCore
from services.executor.skill_config import ContactStopConfig, SkillConfig, SkillSafetyConfig, skill_dmp

log = logging.getLogger("executor")


def main(cfg: ExecutorConfig) -> None:
    stop = stop_on_signals()
    core = ExecutorCore(Pr2Kinematics(), cfg, cfg.skill)
    serve("executor", cfg.bus, with_acks(core), stop=stop)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.executor", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--contact-stop", action=argparse.BooleanOptionalAction, default=os.environ.get("LFD_EXECUTOR_CONTACT_STOP") == "1",
        help="guarded moves: a skill whose arm is blocked holds where it stopped and ends (default off; env LFD_EXECUTOR_CONTACT_STOP=1)",
    )  # fmt: skip
    parser.add_argument(
        "--contact-force", type=float, default=env_float("LFD_EXECUTOR_CONTACT_FORCE_N"), metavar="N",
        help="guarded moves also stop when the drives push the tool this hard (N) and it does not give (needs joint efforts "
             "in the robot state; default off; env LFD_EXECUTOR_CONTACT_FORCE_N)",
    )  # fmt: skip
    parser.add_argument(
        "--wrist-roll-speed", type=float, default=env_float("LFD_EXECUTOR_WRIST_ROLL_SPEED_RAD_S"), metavar="RAD_S",
        help="the skills' speed limit of the wrist roll (default: every joint's 1 rad/s; at most the URDF's 3.6; "
             "env LFD_EXECUTOR_WRIST_ROLL_SPEED_RAD_S)",
    )  # fmt: skip
    parser.add_argument(
        "--phase-convergence", type=float, default=env_float("LFD_EXECUTOR_PHASE_CONVERGENCE"), metavar="FRACTION",
        help="how far the skills' DMP phase has decayed at the demonstration's end (default the paper's 0.95; the assembly "
             "experiment uses 0.999, docs/algorithms.md 8.10; env LFD_EXECUTOR_PHASE_CONVERGENCE)",
    )  # fmt: skip
    add_bus_args(parser)
    args = parser.parse_args()
    setup_logging(args)
    try:
        skill = SkillConfig(
            contact_stop=ContactStopConfig(enabled=args.contact_stop, force_n=args.contact_force),
            safety=SkillSafetyConfig(max_wrist_roll_speed_rad_s=args.wrist_roll_speed),
            dmp=skill_dmp(args.phase_convergence),
        )
    except ValidationError as exc:
        raise SystemExit(f"executor: bad settings: {exc.errors()[0]['loc'][0]}: {exc.errors()[0]['msg']}") from None
    try:
        main(ExecutorConfig(bus=bus_config_from_args(args), skill=skill))
    except BusError as exc:
        raise SystemExit(f"executor: {exc}") from None
