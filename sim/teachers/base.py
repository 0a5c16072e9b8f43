"""Scripted teachers: the paper's hand-coded demonstrators, as a person at the teleop console.

A teacher knows the configuration it was set up with (as a person sees the table) and the
robot state it observes; it acts only through what a person would publish:
:class:`schemas.messages.EndEffectorTarget` (tool pose in the torso frame plus gripper
opening, for one arm) and :class:`schemas.messages.TeleopEvent` (demonstration start/end,
arm switches, corrections). It never touches the simulator.

Usage, at any rate the caller likes (the control rate in-process, the teleop rate on the bus)::

    teacher = make_teacher("pick-place", config, seed=3, speed=1.0)
    while not teacher.done:
        for message in teacher.step(stamp_ns, observed_robot):
            publish(message)

A teacher is a script of :class:`Segment` s built when it first observes the robot. Each
segment moves one arm from where the previous one left it to a target pose with
minimum-jerk timing (no idle pauses: every segment moves the tool or the gripper).
Durations vary between runs (seeded) and scale with ``speed``.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Callable, ClassVar, Mapping, Protocol, TypeVar

import numpy as np

from robot.model import ARMS, GRIPPER_OPENING_MAX_M, Arm
from robot.transforms import interpolate_pose, min_jerk
from schemas.conversions import pose_from_matrix
from schemas.messages import EndEffectorTarget, TeleopEvent
from sim.errors import TeacherError
from sim.registry import DuplicateNameError, Registry, UnknownNameError
from sim.tasks.base import TaskConfig

logger = logging.getLogger(__name__)

TeacherMessage = EndEffectorTarget | TeleopEvent

#: Gripper opening a teacher uses for "open" (m).
OPEN_M = 0.08
#: Gripper command for "close": the fingers squeeze whatever they hold.
CLOSED_M = 0.0
#: A gripper counts as settled when its measured opening changed less than
#: GRIPPER_SETTLED_M over the last GRIPPER_SETTLE_WINDOW_S.
GRIPPER_SETTLED_M = 5e-4
GRIPPER_SETTLE_WINDOW_S = 0.1
#: A moving segment ends once the measured tool is this close to its target (m), as a person
#: watches the arm arrive before the next step; at most ``Segment.max_wait_s`` after its
#: duration. With the arm tracking well (a few mm) this adds nothing; when the commands lag
#: (a loaded machine), the gripper no longer closes before the fingers are around the block.
ARRIVAL_TOLERANCE_M = 0.01


class ObservedRobot(Protocol):
    """What a teacher sees of the robot (a :class:`sim.world.RobotStateSnapshot` fits)."""

    torso_from_tool: Mapping[Arm, np.ndarray]
    gripper_opening_m: Mapping[Arm, float]


@dataclass(frozen=True)
class Segment:
    """One motion of one arm.

    target: (4, 4) torso_from_tool at the end; None keeps the pose. gripper_m: commanded
    opening at the end (m); None keeps it. duration_s: nominal duration at speed 1.
    wait_gripper: after the duration, continue only when the gripper has settled (at most
    ``max_wait_s`` more); a segment with a target likewise waits until the measured tool
    is within ARRIVAL_TOLERANCE_M of it (same bound). events: teleop events emitted when the segment starts
    (kind, is_correction). label: for logs and tests. skill: the named skill of the paper
    this step belongs to (e.g. "grasp-and-lift"), to score segmentations against; "" if none.
    """

    arm: Arm
    duration_s: float
    target: np.ndarray | None = None
    gripper_m: float | None = None
    wait_gripper: bool = False
    max_wait_s: float = 1.5
    events: tuple[tuple[str, bool], ...] = ()
    label: str = ""
    skill: str = ""


@dataclass
class _ArmCommand:
    pose: np.ndarray
    gripper_m: float


@dataclass
class _Progress:
    index: int = 0
    start_ns: int = 0
    start: dict[Arm, _ArmCommand] = field(default_factory=dict)
    opening_history: dict[Arm, list[tuple[int, float]]] = field(default_factory=dict)


class Teacher(ABC):
    """A scripted demonstrator (see the module docstring)."""

    task: ClassVar[str]
    #: the events (kind, is_correction) that open the teacher's run, before its first segment's:
    #: a demonstration starts; a correction teacher stops the robot and starts a correction
    opens_with: ClassVar[tuple[tuple[str, bool], ...]] = (("demo_start", False),)

    def __init__(self, config: TaskConfig, *, seed: int = 0, speed: float = 1.0) -> None:
        if config.task != self.task:
            raise TeacherError(f"teacher for '{self.task}' given a '{config.task}' configuration")
        if not np.isfinite(speed) or speed <= 0:
            raise TeacherError(f"speed must be a positive number, got {speed}")
        self.config = config
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        #: Effective speed: requested x configuration's x a seeded per-run variation.
        self.speed = float(speed) * float(config.teacher_speed) * float(self.rng.uniform(0.85, 1.15))
        self.demo_id = f"{config.task}/{config.name}/teacher-seed-{self.seed}"
        self._segments: list[Segment] | None = None
        self._progress = _Progress()
        self._command: dict[Arm, _ArmCommand] = {}
        self._active_arm: Arm | None = None
        self._done = False

    # -------------------------------------------------------------- to implement

    @abstractmethod
    def plan(self, robot: ObservedRobot) -> list[Segment]:
        """The script, built from the configuration and the first observation."""

    # -------------------------------------------------------------- helpers for plans

    def duration(self, nominal_s: float) -> float:
        """A segment duration: nominal / speed, with a seeded +-10 % per-segment variation."""
        return float(nominal_s) / self.speed * float(self.rng.uniform(0.9, 1.1))

    # -------------------------------------------------------------- running

    @property
    def done(self) -> bool:
        """True once the demonstration has ended (demo_end emitted)."""
        return self._done

    @property
    def segments(self) -> list[Segment]:
        if self._segments is None:
            raise TeacherError("the teacher has not observed the robot yet: call step() first")
        return list(self._segments)

    @property
    def current_step(self) -> int:
        """Index of the script step under way (len(segments) once done)."""
        return self._progress.index

    @property
    def current_label(self) -> str:
        if self._segments is None or self._progress.index >= len(self._segments):
            return ""
        return self._segments[self._progress.index].label

    def _event(self, stamp_ns: int, kind: str, arm: Arm | None, *, is_correction: bool = False) -> TeleopEvent:
        return TeleopEvent(
            stamp_ns=stamp_ns, kind=kind, arm=arm, task=self.config.task, demo_id=self.demo_id, is_correction=is_correction
        )

    def _start_segment(self, stamp_ns: int, out: list[TeacherMessage]) -> None:
        assert self._segments is not None
        seg = self._segments[self._progress.index]
        if self._active_arm is not None and seg.arm != self._active_arm:
            out.append(self._event(stamp_ns, "arm_switch", seg.arm))
        self._active_arm = seg.arm
        for kind, is_correction in seg.events:
            out.append(self._event(stamp_ns, kind, seg.arm, is_correction=is_correction))
        self._progress.start_ns = stamp_ns
        self._progress.start = {a: _ArmCommand(c.pose.copy(), c.gripper_m) for a, c in self._command.items()}

    def _segment_finished(self, stamp_ns: int, seg: Segment, robot: ObservedRobot) -> bool:
        elapsed_s = (stamp_ns - self._progress.start_ns) * 1e-9
        if elapsed_s < seg.duration_s:
            return False
        if elapsed_s >= seg.duration_s + seg.max_wait_s:
            return True
        if seg.target is not None:
            measured = np.asarray(robot.torso_from_tool[seg.arm], dtype=float)
            if np.linalg.norm(measured[:3, 3] - seg.target[:3, 3]) > ARRIVAL_TOLERANCE_M:
                return False
        if not seg.wait_gripper:
            return True
        opening = float(robot.gripper_opening_m[seg.arm])
        window_ns = int(GRIPPER_SETTLE_WINDOW_S * 1e9)
        older = [o for t, o in self._progress.opening_history.get(seg.arm, []) if stamp_ns - t >= window_ns]
        return bool(older) and abs(opening - older[-1]) < GRIPPER_SETTLED_M

    def step(self, stamp_ns: int, robot: ObservedRobot) -> list[TeacherMessage]:
        """Messages to publish at sim time ``stamp_ns`` given the observed robot."""
        out: list[TeacherMessage] = []
        if self._done:
            return out
        if self._segments is None:
            for arm in ARMS:
                self._command[arm] = _ArmCommand(
                    np.asarray(robot.torso_from_tool[arm], dtype=float).copy(),
                    min(float(robot.gripper_opening_m[arm]), GRIPPER_OPENING_MAX_M),
                )
            self._segments = self.plan(robot)
            if not self._segments:
                raise TeacherError(f"{type(self).__name__} produced an empty plan")
            for kind, is_correction in self.opens_with:
                out.append(self._event(stamp_ns, kind, self._segments[0].arm, is_correction=is_correction))
            self._start_segment(stamp_ns, out)
        while True:
            seg = self._segments[self._progress.index]
            if not self._segment_finished(stamp_ns, seg, robot):
                break
            self._command[seg.arm] = self._segment_command(seg, 1.0)
            self._progress.index += 1
            if self._progress.index >= len(self._segments):
                out.append(self._target_message(stamp_ns, seg.arm))
                out.append(self._event(stamp_ns, "demo_end", seg.arm))
                self._done = True
                return out
            self._start_segment(stamp_ns, out)
        window_ns = int(GRIPPER_SETTLE_WINDOW_S * 1e9)
        for arm in ARMS:
            history = self._progress.opening_history.setdefault(arm, [])
            history.append((stamp_ns, float(robot.gripper_opening_m[arm])))
            while len(history) > 2 and stamp_ns - history[1][0] >= window_ns:
                history.pop(0)
        elapsed_s = (stamp_ns - self._progress.start_ns) * 1e-9
        fraction = min_jerk(elapsed_s / seg.duration_s) if seg.duration_s > 0 else 1.0
        self._command[seg.arm] = self._segment_command(seg, fraction)
        out.append(self._target_message(stamp_ns, seg.arm))
        return out

    def _segment_command(self, seg: Segment, fraction: float) -> _ArmCommand:
        start = self._progress.start[seg.arm]
        pose = start.pose if seg.target is None else interpolate_pose(start.pose, seg.target, fraction)
        grip = start.gripper_m if seg.gripper_m is None else (1 - fraction) * start.gripper_m + fraction * seg.gripper_m
        return _ArmCommand(pose, float(grip))

    def _target_message(self, stamp_ns: int, arm: Arm) -> EndEffectorTarget:
        command = self._command[arm]
        return EndEffectorTarget(
            stamp_ns=stamp_ns,
            arm=arm,
            torso_from_tool=pose_from_matrix(command.pose),
            gripper_opening_m=max(0.0, command.gripper_m),
        )


# ------------------------------------------------------------------ registry


class UnknownTeacherError(TeacherError, UnknownNameError):
    """No teacher is registered for the task asked for."""


class DuplicateTeacherError(TeacherError, DuplicateNameError):
    """Two different teacher classes were registered for one task."""


_TEACHERS: Registry[type[Teacher]] = Registry(
    "teacher for task", unknown_error=UnknownTeacherError, duplicate_error=DuplicateTeacherError
)
T = TypeVar("T", bound=type[Teacher])


def register_teacher(task: str) -> Callable[[T], T]:
    """Class decorator: register the scripted teacher of ``task``."""

    def decorator(cls: T) -> T:
        _TEACHERS.register(task, cls)
        cls.task = task
        return cls

    return decorator


def teacher_names() -> tuple[str, ...]:
    """Tasks that have a teacher."""
    return _TEACHERS.names()


def make_teacher(task: str, config: TaskConfig, *, seed: int = 0, speed: float = 1.0) -> Teacher:
    """The teacher of ``task`` set up for ``config``."""
    return _TEACHERS.get(task)(config, seed=seed, speed=speed)
