"""Teleop mode: end-effector targets in, joint commands out (pure logic, no I/O).

Per arm, a new target is solved once with damped-least-squares IK seeded by the previous
solution (continuous joints unwrapped near it); every control tick the commanded joints ramp
toward the latest solution at a bounded joint speed. An unreachable target is refused (the
arm keeps its last good goal) and reported. A stop event freezes both arms at their measured
positions on the next tick and ignores targets until ``resume`` or the start of a
demonstration (a correction is a ``stop`` then a ``demo_start``: the person takes over). The end
of a demonstration forgets its targets: the arm stays where the last command put it (the robot
holds it), and nothing drives it back there later. A simulator reset puts the robot at home, and
the whiteboard's overhead demonstration, which ends with the pen above the head, had the first
trial's arm driven back up there and the reach from it refused.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from robot.kinematics import IkOptions, Pr2Kinematics
from robot.model import ARM_JOINTS
from schemas.conversions import matrix_from_pose
from schemas.messages import ARMS, Arm, EndEffectorTarget, ExecutorStatus, JointCommand, RobotState, TeleopEvent
from services.executor.config import TeleopTrackingConfig

log = logging.getLogger(__name__)


@dataclass
class _ArmTrack:
    goal_rad: np.ndarray | None = None  # latest IK solution (7,)
    command_rad: np.ndarray | None = None  # last commanded joints (7,)
    gripper_m: float | None = None


@dataclass
class TeleopTracker:
    """Turns targets and robot states into joint commands. Feed it in bus order."""

    kinematics: Pr2Kinematics
    config: TeleopTrackingConfig = field(default_factory=TeleopTrackingConfig)
    stopped: bool = False
    _freeze_pending: bool = False
    _arms: dict[Arm, _ArmTrack] = field(default_factory=lambda: {a: _ArmTrack() for a in ARMS})
    _last_state: RobotState | None = None
    _index: dict[str, int] | None = None

    def _measured(self, state: RobotState, arm: Arm) -> np.ndarray:
        if self._index is None or len(self._index) != len(state.joint_names):
            self._index = {n: i for i, n in enumerate(state.joint_names)}
        q = np.asarray(state.joint_positions_rad)
        return np.array([q[self._index[n]] for n in ARM_JOINTS[arm]])

    def on_event(self, event: TeleopEvent) -> ExecutorStatus | None:
        if event.kind == "stop":
            self.stopped = True
            self._freeze_pending = True
            for track in self._arms.values():
                track.goal_rad = None
            return ExecutorStatus(stamp_ns=event.stamp_ns, state="stopped", detail="stop event")
        if event.kind == "demo_end":
            for track in self._arms.values():
                track.goal_rad = track.command_rad = track.gripper_m = None
            return None
        if event.kind == "resume" or (event.kind == "demo_start" and self.stopped):
            self._freeze_now()
            self.stopped = False
            detail = "resumed" if event.kind == "resume" else "a demonstration started: following its targets"
            return ExecutorStatus(stamp_ns=event.stamp_ns, state="teleop", detail=detail)
        return None

    def _freeze_now(self) -> None:
        """A stop's freeze that no tick applied yet (a correction's ``stop`` and ``demo_start``
        arrive together, and a lockstep demonstration holds the tick back for its first target):
        the commands restart from the last measured arms, not from whatever they were before."""
        if not self._freeze_pending or self._last_state is None:
            return
        for arm, track in self._arms.items():
            if track.command_rad is not None:
                track.command_rad = self._measured(self._last_state, arm)
        self._freeze_pending = False

    def on_target(self, target: EndEffectorTarget) -> ExecutorStatus | None:
        """Solve IK for a new target; a refusal (unreachable, stopped) comes back as a status."""
        if self.stopped:
            return ExecutorStatus(stamp_ns=target.stamp_ns, state="refused", arm=target.arm, detail="stopped: send resume first")
        if self._last_state is None:
            return ExecutorStatus(stamp_ns=target.stamp_ns, state="refused", arm=target.arm, detail="no robot state yet")
        track = self._arms[target.arm]
        seed = track.goal_rad if track.goal_rad is not None else self._measured(self._last_state, target.arm)
        cfg = self.config
        result = self.kinematics.solve_ik(
            target.arm,
            matrix_from_pose(target.torso_from_tool),
            seed_rad=seed,
            options=IkOptions(
                position_tolerance_m=cfg.ik_position_tolerance_m,
                orientation_tolerance_rad=cfg.ik_orientation_tolerance_rad,
                max_iterations=cfg.ik_max_iterations,
            ),
        )
        track.gripper_m = target.gripper_opening_m
        if not result.success and result.position_error_m > cfg.accept_position_error_m:
            return ExecutorStatus(
                stamp_ns=target.stamp_ns,
                state="refused",
                arm=target.arm,
                detail=f"IK: target unreachable ({result.position_error_m * 1000:.1f} mm off); holding",
            )
        track.goal_rad = result.joint_positions_rad
        return None

    def on_state(self, state: RobotState, control_period_ns: int | None = None) -> JointCommand | None:
        """The command for the next tick, or None when no arm has anything to do."""
        self._last_state = state
        period = control_period_ns or self.config.control_period_ns
        max_step = self.config.max_joint_speed_rad_s * period * 1e-9
        names: list[str] = []
        values: list[float] = []
        grippers: dict[Arm, float | None] = {a: None for a in ARMS}
        for arm in ARMS:
            track = self._arms[arm]
            measured = self._measured(state, arm)
            if self.stopped:
                if track.command_rad is not None:
                    if self._freeze_pending:
                        track.command_rad = measured
                    names += ARM_JOINTS[arm]
                    values += track.command_rad.tolist()
                continue
            if track.goal_rad is None:
                grippers[arm] = track.gripper_m
                continue
            current = track.command_rad if track.command_rad is not None else measured
            step = np.clip(track.goal_rad - current, -max_step, max_step)
            track.command_rad = current + step
            names += ARM_JOINTS[arm]
            values += track.command_rad.tolist()
            grippers[arm] = track.gripper_m
        self._freeze_pending = False
        if not names and all(g is None for g in grippers.values()):
            return None
        return JointCommand(
            stamp_ns=state.stamp_ns + period,
            joint_names=names,
            joint_positions_rad=values,
            left_gripper_opening_m=grippers["left"],
            right_gripper_opening_m=grippers["right"],
            source="hold" if self.stopped else "teleop",
        )
