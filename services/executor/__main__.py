"""The executor: end-effector targets (teleop) and skill requests in, joint commands out.

One thread takes the inbox in bus order, so its outputs are a function of its ordered
inputs. Each robot state (one per control tick) yields at most one joint command, stamped
for the next tick.
"""

from __future__ import annotations

import argparse
import logging

from schemas import messages as m
from schemas import topics as T
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.node import Node
from services.bus.signals import stop_on_signals
from services.executor.config import ExecutorConfig
from services.executor.teleop import TeleopTracker
from sim.kinematics import Pr2Kinematics

log = logging.getLogger("executor")


def main(cfg: ExecutorConfig) -> None:
    stop = stop_on_signals()
    tracker = TeleopTracker(Pr2Kinematics(), cfg.teleop)
    control_period_ns: int | None = None
    with Node("executor", cfg.bus) as node:
        commands = node.publisher(T.JOINT_COMMAND)
        status = node.publisher(T.EXECUTOR_STATUS)
        inbox = node.inbox(T.consumed_by("executor"))
        log.info("executor ready (teleop mode)")
        for _topic, msg in inbox.messages(stop):
            out: m.ExecutorStatus | None = None
            if isinstance(msg, m.Clock):
                control_period_ns = msg.control_period_ns
            elif isinstance(msg, m.RobotState):
                command = tracker.on_state(msg, control_period_ns)
                if command is not None:
                    commands.publish(command)
            elif isinstance(msg, m.EndEffectorTarget):
                out = tracker.on_target(msg)
            elif isinstance(msg, m.TeleopEvent):
                out = tracker.on_event(msg)
            elif isinstance(msg, m.SkillRequest):
                out = m.ExecutorStatus(
                    stamp_ns=msg.stamp_ns,
                    state="refused",
                    request_id=msg.request_id,
                    arm=msg.arm,
                    detail="skill execution is not available in this build",
                )
            if out is not None:
                status.publish(out)
    log.info("executor stopped")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.executor", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    args = parser.parse_args()
    setup_logging(args)
    try:
        main(ExecutorConfig(bus=bus_config_from_args(args)))
    except BusError as exc:
        raise SystemExit(f"executor: {exc}") from None
