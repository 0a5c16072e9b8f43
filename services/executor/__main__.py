"""The executor: end-effector targets (teleop) and skill requests in, joint commands out.

One thread takes the inbox in bus order, so its outputs are a function of its ordered
inputs. Each robot state (one per control tick) yields at most one joint command, stamped
for the next tick.

Modes: teleop (the default: :class:`TeleopTracker`) and skill (a :class:`SkillRunner` started by
a skill request). While a skill runs, teleop targets are refused; when it ends, teleop starts
afresh from the measured arm (no ramp back to an old target). A stop event halts both: the
running skill holds its arm at the measured position on the next tick and ends, the teleop
tracker freezes and refuses targets and skill requests until ``resume``.
"""

from __future__ import annotations

import argparse
import logging

from schemas import messages as m
from schemas import topics as T
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.serve import serve
from services.bus.signals import stop_on_signals
from services.executor.config import ExecutorConfig
from services.executor.skill import SkillAlreadyDone, SkillRefused, SkillRunner, plan_skill
from services.executor.skill_config import SkillConfig
from services.executor.teleop import TeleopTracker
from sim.kinematics import Pr2Kinematics

log = logging.getLogger("executor")

Output = tuple[T.Topic, m.Message]


class ExecutorCore:
    """The executor's logic on its ordered input stream: ``handle(msg)`` returns what to publish."""

    def __init__(self, kinematics: Pr2Kinematics, config: ExecutorConfig, skill_config: SkillConfig) -> None:
        self.kinematics = kinematics
        self.config = config
        self.skill_config = skill_config
        self.tracker = TeleopTracker(kinematics, config.teleop)
        self.runner: SkillRunner | None = None
        self.control_period_ns: int | None = None
        self.lockstep = False
        self.last_state: m.RobotState | None = None

    def handle(self, msg: m.Message) -> list[Output]:
        if isinstance(msg, m.Clock):
            self.control_period_ns = msg.control_period_ns
            self.lockstep = msg.mode == "lockstep"
            return []
        if isinstance(msg, m.RobotState):
            out = self._on_state(msg)
            if self.lockstep and not any(topic is T.JOINT_COMMAND for topic, _ in out):
                # In lockstep the simulator waits for a command stamped for every tick.
                period = self.control_period_ns or self.config.teleop.control_period_ns
                out.append((T.JOINT_COMMAND, m.JointCommand(stamp_ns=msg.stamp_ns + period, joint_names=[], joint_positions_rad=[], source="hold")))
            return out
        if isinstance(msg, m.EndEffectorTarget):
            if self.runner is not None:
                return [self._refusal(msg.stamp_ns, f"skill {self.runner.request_id} is running: target ignored", arm=msg.arm)]
            return self._status(self.tracker.on_target(msg))
        if isinstance(msg, m.TeleopEvent):
            return self._on_event(msg)
        if isinstance(msg, m.SkillRequest):
            return self._on_request(msg)
        return []

    # ------------------------------------------------------------------ handlers

    def _on_state(self, state: m.RobotState) -> list[Output]:
        self.last_state = state
        if self.runner is None:
            command = self.tracker.on_state(state, self.control_period_ns)
            return [] if command is None else [(T.JOINT_COMMAND, command)]
        tick = self.runner.on_state(state)
        out: list[Output] = []
        if tick.command is not None:
            out.append((T.JOINT_COMMAND, tick.command))
        if tick.status is not None:
            out.append((T.EXECUTOR_STATUS, tick.status))
        if self.runner.finished:
            log.info("skill %s %s (max tracking error %.4f rad)", self.runner.request_id, self.runner.phase, self.runner.max_tracking_error_rad)
            self.runner = None
            # Teleop resumes from the measured arm, not from its targets before the skill.
            self.tracker = TeleopTracker(self.kinematics, self.config.teleop, stopped=self.tracker.stopped)
        return out

    def _on_event(self, event: m.TeleopEvent) -> list[Output]:
        teleop_status = self.tracker.on_event(event)
        if self.runner is not None:
            skill_status = self.runner.on_event(event)
            if skill_status is not None:
                return [(T.EXECUTOR_STATUS, skill_status)]
        return self._status(teleop_status)

    def _on_request(self, req: m.SkillRequest) -> list[Output]:
        if self.tracker.stopped:
            return [self._refusal(req.stamp_ns, "stopped: send resume first", req=req)]
        if self.runner is not None:
            return [self._refusal(req.stamp_ns, f"busy with skill {self.runner.request_id}", req=req)]
        if self.last_state is None:
            return [self._refusal(req.stamp_ns, "no robot state yet", req=req)]
        try:
            plan = plan_skill(
                req, self.last_state, kinematics=self.kinematics, config=self.skill_config, control_period_ns=self.control_period_ns
            )
        except SkillAlreadyDone as exc:
            # An idle segment (or a goal the arm is already at): nothing to move, and nothing failed.
            done = m.ExecutorStatus(stamp_ns=req.stamp_ns, state="done", request_id=req.request_id, arm=req.arm, progress=1.0, detail=str(exc))
            return [(T.EXECUTOR_STATUS, done)]
        except SkillRefused as exc:
            log.warning("skill %s refused: %s", req.request_id, exc)
            return [self._refusal(req.stamp_ns, str(exc), req=req)]
        self.runner = SkillRunner(plan, self.skill_config)
        return [(T.DMP_PLAN, plan.dmp_plan_message(req.stamp_ns)), (T.EXECUTOR_STATUS, self.runner.start_status(req.stamp_ns))]

    # ------------------------------------------------------------------ helpers

    @staticmethod
    def _status(status: m.ExecutorStatus | None) -> list[Output]:
        return [] if status is None else [(T.EXECUTOR_STATUS, status)]

    @staticmethod
    def _refusal(stamp_ns: int, detail: str, *, req: m.SkillRequest | None = None, arm: m.Arm | None = None) -> Output:
        return (
            T.EXECUTOR_STATUS,
            m.ExecutorStatus(
                stamp_ns=stamp_ns,
                state="refused",
                request_id=None if req is None else req.request_id,
                arm=req.arm if req is not None else arm,
                detail=detail,
            ),
        )


def main(cfg: ExecutorConfig) -> None:
    stop = stop_on_signals()
    core = ExecutorCore(Pr2Kinematics(), cfg, cfg.skill)
    serve("executor", cfg.bus, core.handle, stop=stop)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.executor", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    args = parser.parse_args()
    setup_logging(args)
    try:
        main(ExecutorConfig(bus=bus_config_from_args(args)))
    except BusError as exc:
        raise SystemExit(f"executor: {exc}") from None
