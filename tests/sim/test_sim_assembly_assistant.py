"""The assembly experiment's scripted assistant (sim/teachers/assembly_assistant.py): it never
moves anything more than 5 cm (nor does the bus or the simulator let it), it stays out of the
way when the skills went right, and in the physics its assist mends a grasp that came down
2.5 cm off the leg."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from schemas.messages import MAX_ASSIST_M, EndEffectorTarget, SimControl
from sim.errors import SimError
from sim.tasks.assembly import leg_from_tip, lying_leg_pose, top_from_hole, top_pose
from sim.teachers.assembly import AssemblyTeacher
from sim.teachers.assembly_assistant import INSERT_SLACK_M, ON_TOP_M, AssemblyAssistant
from sim.teachers.base import OPEN_M, Segment
from sim.teachers.runner import TargetTracker


@dataclass
class Robot:
    """What the assistant sees of the robot."""

    torso_from_tool: dict
    gripper_opening_m: dict


def _robot(left_xyz, opening: float) -> Robot:
    tool = np.eye(4)
    tool[:3, 3] = left_xyz
    return Robot({"left": tool, "right": np.eye(4)}, {"left": opening, "right": 0.08})


def _close_over(assistant: AssemblyAssistant, tool_xyz, objects) -> list:
    """The gripper open over ``tool_xyz``, then closing: what the assistant does."""
    out = [assistant.observe(0, _robot(tool_xyz, 0.08), objects)]
    for k, opening in enumerate((0.078, 0.07, 0.06, 0.05)):
        out.append(assistant.observe((k + 1) * 10_000_000, _robot(tool_xyz, opening), objects))
    return [a for a in out if a is not None]


def test_a_grasp_off_the_leg_slides_the_leg_under_the_fingers():
    leg = lying_leg_pose(0.55, 0.26, 0.0)  # along torso x
    objects = {"leg": leg, "top": top_pose(0.62, -0.04, 0.0)}
    assistant = AssemblyAssistant()
    (assist,) = _close_over(assistant, leg[:3, 3] + [0.03, 0.025, 0.0], objects)
    assert assist.object == "leg"
    np.testing.assert_allclose(assist.offset_m, [0.0, 0.025, 0.0], atol=1e-9)  # across the axis only
    assert assistant.assists == [assist]
    # at most one per trial: a second bad grasp is left as it is
    assert _close_over(assistant, leg[:3, 3] + [0.0, 0.03, 0.0], objects) == []


@pytest.mark.parametrize("offset", [[0.0, 0.005, 0.0], [0.0, 0.08, 0.0], [0.15, 0.0, 0.0], [0.0, 0.02, 0.12]],
                         ids=["on the axis", "beyond 5 cm", "beyond the leg's end", "high above"])  # fmt: skip
def test_no_assist_when_the_grasp_is_right_or_beyond_a_small_move(offset):
    leg = lying_leg_pose(0.55, 0.26, 0.0)
    assert _close_over(AssemblyAssistant(), leg[:3, 3] + offset, {"leg": leg, "top": top_pose(0.62, -0.04, 0.0)}) == []


def _leg_with_tip_at(tip_xyz) -> np.ndarray:
    """An upright leg (screw down) whose screw tip is at ``tip_xyz``."""
    leg = np.eye(4)
    # leg z runs from the screw end to the free end: upright, screw down, it is the torso's z
    leg[:3, 3] = 0.0
    tip = (leg @ leg_from_tip())[:3, 3]
    leg[:3, 3] = np.asarray(tip_xyz, float) - tip
    return leg


def test_a_screw_resting_beside_the_hole_gets_the_top_slid_under_it():
    top = top_pose(0.62, -0.04, 0.0)
    hole = (top @ top_from_hole())[:3, 3]
    objects = {"leg": _leg_with_tip_at(hole + [0.02, -0.01, 0.002]), "top": top}
    assistant = AssemblyAssistant()
    held_at = objects["leg"][:3, 3]  # the fingers round the leg's middle
    out = [assistant.observe(k * 100_000_000, _robot(held_at, 0.05), objects) for k in range(7)]
    assists = [a for a in out if a is not None]
    assert len(assists) == 1 and assists[0].object == "top"
    np.testing.assert_allclose(assists[0].offset_m, [0.02, -0.01, 0.0], atol=1e-9)
    # hovering above the top (not resting on it), or in the hole: nothing to do
    for tip in (hole + [0.02, 0.0, ON_TOP_M + 0.02], hole + [0.001, 0.0, -0.01]):
        quiet = AssemblyAssistant()
        objects = {"leg": _leg_with_tip_at(tip), "top": top}
        assert all(quiet.observe(k * 100_000_000, _robot(objects["leg"][:3, 3], 0.05), objects) is None for k in range(7))
    # a leg lying beside the top has its screw at the top's height, and a half-closed gripper is not holding it
    lying = lying_leg_pose(hole[0] + 0.02, hole[1] + 0.138, np.pi / 2)  # its screw 2 cm beside the hole
    tip = (lying @ leg_from_tip())[:3, 3]
    assert abs(tip[2] - hole[2]) < ON_TOP_M and 0.005 < np.linalg.norm(tip[:2] - hole[:2]) < 0.05
    quiet = AssemblyAssistant()
    assert all(quiet.observe(k * 100_000_000, _robot(lying[:3, 3] + [0.0, 0.0, 0.05], 0.05), {"leg": lying, "top": top}) is None
               for k in range(7))  # fmt: skip


def test_a_screw_resting_on_the_rim_inside_the_engagement_radius_gets_the_top_slid_under_it():
    """A tip 4.6 mm off the axis, 2.5 mm above the surface, blocked by the rim, within the
    thread's engagement radius; within the screw's room in the hole (1 mm) it is left alone."""
    top = top_pose(0.62, -0.04, 0.0)
    hole = (top @ top_from_hole())[:3, 3]
    for off, helped in ((np.array([0.0039, -0.0024, 0.0025]), True), (np.array([0.001, 0.0, 0.0025]), False)):
        objects = {"leg": _leg_with_tip_at(hole + off), "top": top}
        assistant = AssemblyAssistant()
        out = [assistant.observe(k * 100_000_000, _robot(objects["leg"][:3, 3], 0.05), objects) for k in range(7)]
        assists = [a for a in out if a is not None]
        assert len(assists) == int(helped), (off, assists)
        if helped:
            assert assists[0].object == "top" and float(np.linalg.norm(off[:2])) > INSERT_SLACK_M
            np.testing.assert_allclose(assists[0].offset_m, [off[0], off[1], 0.0], atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(
    tool=st.tuples(*[st.floats(-0.2, 0.2)] * 3),
    leg_xy_yaw=st.tuples(st.floats(0.4, 0.9), st.floats(0.0, 0.4), st.floats(-np.pi, np.pi)),
    tip=st.tuples(st.floats(-0.08, 0.08), st.floats(-0.08, 0.08), st.floats(-0.01, 0.03)),
    openings=st.lists(st.floats(0.0, 0.09), min_size=2, max_size=12),
)
def test_an_assist_never_moves_anything_more_than_5_cm(tool, leg_xy_yaw, tip, openings):
    top = top_pose(0.62, -0.04, 0.0)
    lying = lying_leg_pose(*leg_xy_yaw)
    hole = (top @ top_from_hole())[:3, 3]
    for leg in (lying, _leg_with_tip_at(hole + tip)):
        assistant = AssemblyAssistant()
        for k, opening in enumerate(openings):
            assistant.observe(k * 100_000_000, _robot(leg[:3, 3] + tool, opening), {"leg": leg, "top": top})
        for assist in assistant.assists:
            assert np.linalg.norm(assist.offset_m) <= MAX_ASSIST_M + 1e-9
            SimControl(stamp_ns=0, command="assist", object=assist.object, offset_m=assist.offset_m)  # the bus takes it


def test_the_bus_and_the_simulator_refuse_more_than_5_cm(physics_world):
    with pytest.raises(ValidationError, match="at most 5 cm"):
        SimControl(stamp_ns=0, command="assist", object="leg", offset_m=(0.04, 0.04, 0.0))
    with pytest.raises(ValidationError, match="needs the object"):
        SimControl(stamp_ns=0, command="assist", offset_m=(0.01, 0.0, 0.0))
    from services.simulator.core import SimulatorCore

    core = SimulatorCore(physics_world)
    core.reset("assembly", config="demo-1")
    before = physics_world.object_pose("leg")
    with pytest.raises(SimError, match="at most 5 cm"):
        core.assist("leg", (0.0, 0.06, 0.0))
    with pytest.raises(SimError, match="no object 'lamp'"):
        core.assist("lamp", (0.0, 0.01, 0.0))
    np.testing.assert_allclose(physics_world.object_pose("leg"), before)
    after = core.assist("leg", (0.0, 0.03, 0.0))
    np.testing.assert_allclose(after[:3, 3] - before[:3, 3], [0.0, 0.03, 0.0], atol=1e-6)
    np.testing.assert_allclose(physics_world.object_pose("leg")[:3, 3], after[:3, 3], atol=1e-6)


class OffsetGrasp(AssemblyTeacher):
    """A replay whose grasp comes down 2.5 cm beside the leg's axis: reach, descend, close, lift."""

    def plan(self, robot):
        leg = self.config.pose("leg")
        aside = leg.copy()
        aside[:3, 3] += [0.0, 0.025, 0.0]
        pick, _grasp = self._plan_pick("left", aside, yaw_rad=0.0)
        return [*pick, Segment("left", 2.0, pick[-1].target, label="wait")]


def _run(world, kinematics, *, assistant: AssemblyAssistant | None, max_s: float = 20.0) -> float:
    """The offset grasp in the physics, the assistant's assists applied as the simulator does;
    returns how high the leg ended above where it lay (m)."""
    from services.simulator.core import SimulatorCore

    core = SimulatorCore(world)
    core.reset("assembly", config="straight-1")
    start_z = world.object_pose("leg")[2, 3]
    tracker = TargetTracker(kinematics)
    robot = OffsetGrasp(world.task_config, seed=2)
    for _ in range(int(max_s / world.config.control_period_s)):
        state = world.robot_state()
        for message in robot.step(state.stamp_ns, state):
            if isinstance(message, EndEffectorTarget):
                world.apply(tracker.command(message, state))
        if assistant is not None:
            assist = assistant.observe(state.stamp_ns, state, world.object_poses())
            if assist is not None:
                core.assist(assist.object, assist.offset_m)
        world.step()
        if robot.done:
            break
    return float(world.object_pose("leg")[2, 3] - start_z)


def test_in_the_physics_the_assist_mends_a_grasp_that_came_down_off_the_leg(physics_world, kinematics):
    assert OPEN_M > 0.06
    assert _run(physics_world, kinematics, assistant=None) < 0.02, "2.5 cm off the axis, the fingers miss the leg"
    assistant = AssemblyAssistant()
    lifted = _run(physics_world, kinematics, assistant=assistant)
    assert [a.object for a in assistant.assists] == ["leg"], assistant.assists
    assert lifted > 0.08, f"with the leg slid under the fingers it is lifted ({lifted * 100:.1f} cm)"


class _Client:
    def __init__(self) -> None:
        self.sent: list[SimControl] = []

    def sim_control(self, msg: SimControl) -> SimControl:
        self.sent.append(msg)
        return msg


def test_lfd_teleop_sim_assist_sends_a_small_move_and_refuses_a_large_one(capsys):
    import argparse

    from tools.teleop_cmd import _sim

    client = _Client()
    ok = argparse.Namespace(command="assist", task=None, config=None, seed=None, steps=1, mode=None, object="leg", offset=[0.0, 0.02, 0.0])
    assert _sim(client, ok) == 0 and client.sent[0].object == "leg" and client.sent[0].offset_m == (0.0, 0.02, 0.0)
    big = argparse.Namespace(**{**vars(ok), "offset": [0.0, 0.06, 0.0]})
    assert _sim(client, big) == 2 and len(client.sent) == 1
    assert "at most 5 cm" in capsys.readouterr().err
