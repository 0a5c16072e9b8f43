"""The correction teacher of the assembly task in the physics (SAPIEN, no bus): a stand-in for
the robot's replay makes the standard grasp (the move the demonstrations taught), the watcher
sees it go wrong in the paper's two contingencies and the correction teacher takes over and
finishes the task; in a straight layout the watcher stands down once the leg is held."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.messages import EndEffectorTarget, TeleopEvent
from sim.teachers.assembly import STANDARD_MAX_GRASP_YAW_RAD, AssemblyTeacher
from sim.teachers.assembly_corrections import AssemblyCorrectionTeacher, AssemblyWatcher
from sim.teachers.base import OPEN_M, Segment
from sim.teachers.pick_place import top_down_pose
from sim.teachers.runner import TargetTracker


class StandardGrasp(AssemblyTeacher):
    """What the robot replays from the demonstrations: the standard reach, descent, grasp and
    lift at the leg's middle with the wrist turned at most the standard angle, then holds still."""

    def plan(self, robot):
        leg = self.config.pose("leg")
        yaw = float(np.clip(np.arctan2(leg[1, 2], leg[0, 2]), -STANDARD_MAX_GRASP_YAW_RAD, STANDARD_MAX_GRASP_YAW_RAD))
        if self.family == "far":  # the arm stretches out towards the middle and stops short (the IK's closest pose)
            middle = self.grasp_pose(leg, yaw_rad=yaw)
            reach = top_down_pose(middle[:3, 3] + [0.0, 0.0, 0.08], yaw)
            return [Segment("left", 2.6, reach, OPEN_M, max_wait_s=0.0, label="reach"), Segment("left", 4.0, reach, label="wait")]
        pick, _grasp = self._plan_pick("left", leg, yaw_rad=yaw, lands_on_leg=self.family == "difficult-angle")
        return [*pick, Segment("left", 4.0, pick[-1].target, label="wait")]


def _replay_then_correct(world, kinematics, config, *, max_s: float = 150.0):
    """Tick the world under the stand-in replay, the watcher watching; once it calls the replay
    wrong, the correction teacher's messages instead. Returns (watcher, correction teacher or
    None, the correction's messages, the tick stamp of the takeover)."""
    tracker = TargetTracker(kinematics)
    robot = StandardGrasp(config, seed=1)
    watcher = AssemblyWatcher(config)
    correction, messages, takeover_ns = None, [], None
    for _ in range(int(max_s / world.config.control_period_s)):
        state = world.robot_state()
        if correction is None:
            out = robot.step(state.stamp_ns, state)
            if watcher.observe(state.stamp_ns, state) is not None:
                correction = AssemblyCorrectionTeacher(config, homes=watcher.homes, seed=4)
                takeover_ns = state.stamp_ns
                tracker.reset()
        if correction is not None:
            out = correction.step(state.stamp_ns, state)
            messages += out
        for message in out:
            if isinstance(message, EndEffectorTarget):
                world.apply(tracker.command(message, state))
        world.step()
        if (correction is not None and correction.done) or (correction is None and (robot.done or watcher.held and robot.current_step >= 4)):
            break
    for _ in range(int(1.0 / world.config.control_period_s)):
        world.step()
    return watcher, correction, messages, takeover_ns


@pytest.mark.parametrize(("name", "contingency"), [("difficult-angle-2", "missed grasp"), ("far-1", "stopped short")])
def test_the_watcher_takes_over_when_the_replay_goes_wrong_and_the_correction_finishes_the_task(physics_world, kinematics, name, contingency):
    config = physics_world.reset("assembly", config=name)
    watcher, correction, messages, takeover_ns = _replay_then_correct(physics_world, kinematics, config)
    assert watcher.verdict is not None and watcher.verdict.contingency == contingency, watcher.verdict
    assert correction is not None and correction.done
    events = [msg for msg in messages if isinstance(msg, TeleopEvent)]
    assert [(e.kind, e.is_correction) for e in events[:2]] == [("stop", True), ("demo_start", True)]
    assert events[0].stamp_ns == takeover_ns and messages[0] is events[0], "the stop comes first, at the takeover"
    assert events[-1].kind == "demo_end" and events[0].demo_id.endswith("correction-seed-4")
    assert physics_world.success(), f"the correction did not finish the task ({watcher.verdict.detail})"


def test_the_watcher_stands_down_once_the_leg_is_held(physics_world, kinematics):
    config = physics_world.reset("assembly", config="straight-2")
    watcher, correction, _messages, _t = _replay_then_correct(physics_world, kinematics, config, max_s=20.0)
    assert watcher.held and watcher.verdict is None and correction is None


def test_a_replay_the_planner_gives_up_on_is_wrong_until_the_leg_is_held():
    from sim.tasks import make_task

    config = make_task("assembly").configuration("far-1")
    watcher = AssemblyWatcher(config)
    verdict = watcher.planner_gave_up(5, "skill left/0@leg (replay1-0) refused: IK failed")
    assert verdict is not None and verdict.contingency == "gave up" and "IK failed" in verdict.detail
    assert watcher.verdict is verdict and watcher.planner_gave_up(9, "later") is verdict, "the first verdict stays"
    held = AssemblyWatcher(config)
    held.held = True
    assert held.planner_gave_up(5, "skill left/0@top refused") is None, "with the leg held the rest is not the person's business"


class _Seen:
    """What the watcher sees of the robot: the left tool still above the leg, an opening."""

    def __init__(self, opening: float) -> None:
        self.torso_from_tool = {"left": np.eye(4), "right": np.eye(4)}
        self.gripper_opening_m = {"left": opening, "right": 0.08}


@pytest.mark.parametrize(("settles_at", "held"), [(0.049, True), (0.039, False), (0.0, False)])
def test_a_gripper_settling_short_of_the_legs_width_closed_on_nothing(settles_at, held):
    """A replay closes the gripper to the demonstration's opening less the executor's squeeze:
    beside the leg it settles at 0.039 m, a missed grasp, where the leg holds the pads at 0.049."""
    from sim.tasks import make_task

    watcher = AssemblyWatcher(make_task("assembly").configuration("difficult-angle-1"))
    openings = [0.08] * 10 + list(np.linspace(0.08, settles_at, 10)) + [settles_at] * 40
    verdicts = [watcher.observe(k * 10_000_000, _Seen(o)) for k, o in enumerate(openings)]
    assert watcher.held == held
    if held:
        assert watcher.verdict is None
    else:
        assert watcher.verdict is not None and watcher.verdict.contingency == "missed grasp" and verdicts[-1] is watcher.verdict
