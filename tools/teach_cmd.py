"""`lfd teach TASK --config NAME|--seed S [--speed F]`: a scripted teacher demonstrates a task
through the running stack, as a person at the teleop console would.

It resets the simulator to the configuration, waits until the reset shows on the evaluation
topic, then steps the teacher on every robot state it receives and publishes its
end-effector targets and teleop events; the executor turns the targets into joint commands.
At the end it reports the task's success predicate from the simulator's evaluation topic.
Exit 0 when the task succeeded, 1 when it did not, 2 on a usage or bus error.
"""

from __future__ import annotations

import argparse
import sys
import threading
from dataclasses import dataclass, field

from schemas import messages as m
from schemas import topics as T
from schemas.conversions import matrix_from_pose
from services.bus.cli import add_bus_args, bus_config_from_args
from services.bus.errors import BusError
from services.bus.node import Inbox
from services.teleop.client import TeleopClient, TeleopError


class ObservedRobot:
    """The teacher's view of a RobotState message: tool poses (4, 4) and gripper openings."""

    def __init__(self, state: m.RobotState) -> None:
        self.torso_from_tool = {arm: matrix_from_pose(getattr(state, arm).torso_from_tool) for arm in m.ARMS}
        self.gripper_opening_m = {arm: getattr(state, arm).gripper_opening_m for arm in m.ARMS}


@dataclass
class ResetWatch:
    """Follows a reset on the bus: when it took effect and when perception caught up with it.

    Fed every message of the ground-truth and object-poses topics (others are ignored). The
    reset is in effect from the first :class:`~schemas.messages.GroundTruthPoses` of
    ``task`` / ``config`` (``reset_ns``, sim time); perception has caught up once it published
    :class:`~schemas.messages.ObjectPoses` of an image taken ``settle_s`` (sim seconds) or more
    after the reset (``perceived_ns``: that message's stamp), however far the simulator has
    run ahead of it meanwhile. Pure: no bus, no clock.
    """

    task: str
    config: str
    settle_s: float
    reset_ns: int | None = None
    perceived_ns: int | None = None

    @property
    def settle_ns(self) -> int:
        return int(self.settle_s * 1e9)

    def feed(self, msg: object) -> None:
        """Update from one message."""
        if isinstance(msg, m.GroundTruthPoses):
            if self.reset_ns is None and msg.task == self.task and msg.config == self.config:
                self.reset_ns = msg.stamp_ns
        elif isinstance(msg, m.ObjectPoses):
            if self.perceived_ns is None and self.settled(msg.stamp_ns):
                self.perceived_ns = msg.stamp_ns

    def settled(self, stamp_ns: int) -> bool:
        """True if the reset is in effect and ``stamp_ns`` is ``settle_s`` or more after it."""
        return self.reset_ns is not None and stamp_ns >= self.reset_ns + self.settle_ns

    @property
    def perceived(self) -> bool:
        """True once perception has published poses of an image taken ``settle_s`` after the reset."""
        return self.perceived_ns is not None


def register(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    parser.add_argument("task", help="task name (e.g. pick-place)")
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--config", help="a named configuration (e.g. demo-1)")
    which.add_argument("--seed", type=int, help="a configuration drawn from the task's sampler")
    parser.add_argument("--speed", type=float, default=1.0, help="demonstration speed factor (default 1)")
    parser.add_argument("--teacher-seed", type=int, default=0, help="seed of the teacher's speed variation")
    parser.add_argument("--timeout", type=float, default=180.0, help="give up after this many sim seconds")
    parser.add_argument("--settle", type=float, default=1.0, help="sim seconds to wait after the demonstration")
    parser.add_argument("--observe", type=float, default=1.0, help="sim seconds to look at the scene before starting")


def run(args: argparse.Namespace) -> int:
    from sim.errors import SimError
    from sim.tasks import make_task
    from sim.teachers import make_teacher

    try:
        task = make_task(args.task)
        config = task.configuration(args.config) if args.config is not None else task.sample(args.seed)
        teacher = make_teacher(args.task, config, seed=args.teacher_seed, speed=args.speed)
    except SimError as exc:
        print(f"lfd teach: {exc}", file=sys.stderr)
        return 2
    try:
        with TeleopClient(bus_config_from_args(args)) as client:
            return _teach(client, teacher, config, args)
    except (BusError, TeleopError) as exc:
        print(f"lfd teach: {exc}", file=sys.stderr)
        return 2


@dataclass
class TeachOutcome:
    success: bool | None
    start_ns: int | None  #: the teacher's first step
    end_ns: int | None  #: the demonstration's end
    reset_ns: int | None = None  #: the reset took effect
    timed_out: bool = False
    #: (stamp_ns, step index) whenever the teacher began a step of its script
    step_starts: list[tuple[int, int]] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return float("nan")
        return (self.end_ns - self.start_ns) * 1e-9


def teach_once(
    client: TeleopClient,
    states: Inbox,
    teacher,
    config,
    *,
    timeout_s: float = 180.0,
    settle_s: float = 1.0,
    observe_s: float = 1.0,
    wait_for_perception: bool = False,
) -> TeachOutcome:
    """Reset the simulator to ``config`` and let ``teacher`` demonstrate it through the bus.

    ``states`` is an inbox of robot states and ground truth on the client's node. The reset
    counts from the first ground-truth message of the new configuration; the teacher starts
    ``observe_s`` of sim time later (as a person looks at the table first: perception has
    seen the new scene by then, so the demonstration's first object poses are the new ones);
    the outcome's success is the task predicate ``settle_s`` after the demonstration ended.
    With ``wait_for_perception`` (``states`` must then also carry object poses), the teacher
    starts only once perception has published poses of an image taken ``observe_s`` after
    the reset, however far the simulator has run ahead of it meanwhile.
    """
    stop = threading.Event()
    if not client.wait_for_target_consumers(10.0):
        raise TeleopError("no executor listens to end-effector targets (is the executor running?)")
    client.wait_for_consumers(5.0)
    client.sim_control(m.SimControl(stamp_ns=0, command="reset", task=config.task, config=config.name))
    outcome = TeachOutcome(success=None, start_ns=None, end_ns=None)
    watch = ResetWatch(task=config.task, config=config.name, settle_s=observe_s)
    for _topic, msg in states.messages(stop, poll_s=10.0, drain_on_stop=False):
        watch.feed(msg)
        outcome.reset_ns = watch.reset_ns
        if isinstance(msg, m.ObjectPoses):
            continue
        if isinstance(msg, m.GroundTruthPoses):
            if outcome.end_ns is not None and msg.stamp_ns >= outcome.end_ns + int(settle_s * 1e9):
                outcome.success = msg.success
                return outcome
            continue
        if not isinstance(msg, m.RobotState) or outcome.reset_ns is None:
            continue
        if outcome.start_ns is None and (not watch.settled(msg.stamp_ns) or (wait_for_perception and not watch.perceived)):
            continue
        if outcome.start_ns is None:
            outcome.start_ns = msg.stamp_ns
        if (msg.stamp_ns - outcome.start_ns) * 1e-9 > timeout_s:
            outcome.timed_out = True
            return outcome
        if teacher.done:
            continue
        outputs = teacher.step(msg.stamp_ns, ObservedRobot(msg))
        if not outcome.step_starts or outcome.step_starts[-1][1] != teacher.current_step:
            outcome.step_starts.append((msg.stamp_ns, teacher.current_step))
        for out in outputs:
            if isinstance(out, m.TeleopEvent):
                client.event(out.kind, arm=out.arm, task=out.task, demo_id=out.demo_id, is_correction=out.is_correction, stamp_ns=out.stamp_ns)
            else:
                client.target(out.arm, out.torso_from_tool, out.gripper_opening_m, stamp_ns=out.stamp_ns)
        if teacher.done:
            outcome.end_ns = msg.stamp_ns
    raise TeleopError("the simulator went quiet (no robot state for 10 s)")


def _teach(client: TeleopClient, teacher, config, args: argparse.Namespace) -> int:
    states = client.node.inbox([T.ROBOT_STATE, T.GROUND_TRUTH])
    print(f"teaching {config.task} {config.name} (speed x{teacher.speed:.2f})", file=sys.stderr)
    outcome = teach_once(client, states, teacher, config, timeout_s=args.timeout, settle_s=args.settle, observe_s=args.observe)
    if outcome.timed_out:
        print(f"lfd teach: the demonstration did not finish within {args.timeout:.0f} s of sim time", file=sys.stderr)
        return 1
    print(f"{config.task} {config.name}: demonstration {outcome.duration_s:.1f} s, success {outcome.success}")
    return 0 if outcome.success else 1
