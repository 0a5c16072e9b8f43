"""Run a teacher against a :class:`sim.world.World` in-process (tests and benchmarks).

:class:`TargetTracker` is a minimal stand-in for the executor's teleop mode: each
end-effector target becomes joint targets through damped-least-squares IK, seeded by the
previous solution of that arm (the first from the measured joints). On the real stack the
same teacher messages travel over the bus to the executor instead.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from robot.kinematics import IkOptions, Pr2Kinematics
from robot.model import Arm
from robot.transforms import xyz_quat_to_matrix
from schemas.messages import EndEffectorTarget, TeleopEvent
from sim.teachers.base import Teacher, TeacherMessage
from sim.world import JointTargets, RobotStateSnapshot, World

logger = logging.getLogger(__name__)


class TargetTracker:
    """End-effector targets -> joint targets, per arm, by IK seeded with the last solution."""

    def __init__(self, kinematics: Pr2Kinematics, *, options: IkOptions = IkOptions(max_iterations=60)) -> None:
        self._kin = kinematics
        self._options = options
        self._seed: dict[Arm, np.ndarray] = {}
        self.ik_failures = 0
        self.ik_calls = 0
        self.worst_position_error_m = 0.0

    def reset(self) -> None:
        self._seed.clear()

    def command(self, target: EndEffectorTarget, state: RobotStateSnapshot) -> JointTargets:
        arm: Arm = target.arm
        seed = self._seed.get(arm)
        if seed is None:
            seed = state.arm_joint_positions(arm)
        goal = xyz_quat_to_matrix(np.asarray(target.torso_from_tool.as_list()))
        result = self._kin.solve_ik(arm, goal, seed_rad=seed, options=self._options)
        self.ik_calls += 1
        if not result.success:
            self.ik_failures += 1
            logger.debug("IK %s: %s", arm, result.message)
        self.worst_position_error_m = max(self.worst_position_error_m, result.position_error_m)
        self._seed[arm] = result.joint_positions_rad
        return JointTargets.for_arm(arm, result.joint_positions_rad, gripper_opening_m=target.gripper_opening_m)


@dataclass
class TeachingRun:
    """Outcome of :func:`run_teacher`. messages: everything the teacher published, in order."""

    success: bool
    demo_duration_s: float
    messages: list[TeacherMessage] = field(default_factory=list)
    ik_calls: int = 0
    ik_failures: int = 0
    worst_ik_position_error_m: float = 0.0
    timed_out: bool = False

    @property
    def events(self) -> list[TeleopEvent]:
        return [m for m in self.messages if isinstance(m, TeleopEvent)]


def run_teacher(
    world: World,
    teacher: Teacher,
    kinematics: Pr2Kinematics,
    *,
    settle_s: float = 1.0,
    max_duration_s: float = 120.0,
    on_tick: Callable[[World], None] | None = None,
) -> TeachingRun:
    """Step ``world`` under ``teacher`` (one teacher step per control tick) until the teacher is
    done, let it settle for ``settle_s``, and evaluate the task predicate.

    ``on_tick(world)`` (optional) is called after every tick (benchmarks render from it)."""
    tracker = TargetTracker(kinematics)
    messages: list[TeacherMessage] = []
    start_ns = world.time_ns
    max_ticks = int(max_duration_s / world.config.control_period_s)
    timed_out = True
    for _ in range(max_ticks):
        state = world.robot_state()
        out = teacher.step(state.stamp_ns, state)
        messages.extend(out)
        for message in out:
            if isinstance(message, EndEffectorTarget):
                world.apply(tracker.command(message, state))
        world.step()
        if on_tick is not None:
            on_tick(world)
        if teacher.done:
            timed_out = False
            break
    demo_duration_s = (world.time_ns - start_ns) * 1e-9
    settle_ticks = int(round(settle_s / world.config.control_period_s))
    for _ in range(settle_ticks):
        world.step()
        if on_tick is not None:
            on_tick(world)
    return TeachingRun(
        success=world.success() and not timed_out,
        demo_duration_s=demo_duration_s,
        messages=messages,
        ik_calls=tracker.ik_calls,
        ik_failures=tracker.ik_failures,
        worst_ik_position_error_m=tracker.worst_position_error_m,
        timed_out=timed_out,
    )
