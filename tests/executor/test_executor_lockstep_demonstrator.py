"""Lockstep with a demonstrator: a tick is answered once the demonstrator's target for it came."""

from __future__ import annotations

import numpy as np
import pytest

from robot.kinematics import Pr2Kinematics
from schemas import messages as m
from schemas import topics as T
from services.executor.config import ExecutorConfig, TeleopTrackingConfig
from services.executor.core import ExecutorCore
from services.executor.skill_config import SkillConfig
from services.simulator.core import SimulatorCore
from sim.world import World

PERIOD_NS = 10_000_000


@pytest.fixture(scope="module")
def kin() -> Pr2Kinematics:
    return Pr2Kinematics()


def _commands(out: list) -> list[m.JointCommand]:
    return [x for t, x in out if t is T.JOINT_COMMAND]


def _target(state: m.RobotState, dz_m: float) -> m.EndEffectorTarget:
    pose = state.left.torso_from_tool
    moved = pose.model_copy(update={"position": pose.position.model_copy(update={"z": pose.position.z + dz_m})})
    return m.EndEffectorTarget(stamp_ns=state.stamp_ns, arm="left", torso_from_tool=moved, gripper_opening_m=0.08)


def _event(kind: str, stamp_ns: int) -> m.TeleopEvent:
    return m.TeleopEvent(stamp_ns=stamp_ns, kind=kind, arm="left", task="pick-place", demo_id="d")


def _ticks(world: SimulatorCore, n: int) -> list[dict]:
    return [dict(world.tick()) for _ in range(n)]


def test_a_demonstration_tick_waits_for_its_target_then_follows_it(kin: Pr2Kinematics) -> None:
    world = SimulatorCore(World(camera=None), camera_rate_hz=0, ground_truth_rate_hz=0, mode="lockstep")
    first = dict(world.reset("pick-place", config="demo-1"))
    core = ExecutorCore(kin, ExecutorConfig(), SkillConfig())
    assert [c.source for c in _commands(core.handle(first[T.CLOCK]))] == ["hold"]  # tick 0: answered from its clock
    assert _commands(core.handle(first[T.ROBOT_STATE])) == []
    tick1, tick2 = _ticks(world, 2)
    core.handle(tick1[T.CLOCK])
    state1 = tick1[T.ROBOT_STATE]
    # Before the demonstration starts, a state is answered at once (a hold: nothing to follow).
    assert [c.source for c in _commands(core.handle(state1))] == ["hold"]
    core.handle(_event("demo_start", state1.stamp_ns))
    core.handle(_target(state1, 0.0))
    core.handle(tick2[T.CLOCK])
    state2 = tick2[T.ROBOT_STATE]
    assert _commands(core.handle(state2)) == [], "the state waits for the demonstrator's answer"
    assert _commands(core.handle(tick2[T.CLOCK])) == [], "a re-announced clock does not release it"
    out = core.handle(_target(state2, 0.05))
    released = _commands(out)
    assert [c.stamp_ns for c in released] == [state2.stamp_ns + PERIOD_NS] and released[0].source == "teleop"
    # The answer already ramps toward the target of this very tick.
    reference = ExecutorCore(kin, ExecutorConfig(teleop=TeleopTrackingConfig(lockstep_waits_for_demonstrator=False)), SkillConfig())
    for msg in (first[T.CLOCK], first[T.ROBOT_STATE], tick1[T.CLOCK], state1, _event("demo_start", state1.stamp_ns),
                _target(state1, 0.0), tick2[T.CLOCK], _target(state2, 0.05)):
        reference.handle(msg)
    assert np.allclose(released[0].joint_positions_rad, _commands(reference.handle(state2))[0].joint_positions_rad)
    # After the demonstration ends, states are answered at once again.
    core.handle(_event("demo_end", state2.stamp_ns))
    (tick3,) = _ticks(world, 1)
    core.handle(tick3[T.CLOCK])
    assert len(_commands(core.handle(tick3[T.ROBOT_STATE]))) == 1


def test_a_silent_demonstrator_is_given_up_on(kin: Pr2Kinematics) -> None:
    world = SimulatorCore(World(camera=None), camera_rate_hz=0, ground_truth_rate_hz=0, mode="lockstep")
    first = dict(world.reset("pick-place", config="demo-1"))
    core = ExecutorCore(kin, ExecutorConfig(teleop=TeleopTrackingConfig(lockstep_demonstrator_patience=3)), SkillConfig())
    core.handle(first[T.CLOCK])
    core.handle(first[T.ROBOT_STATE])
    core.handle(_event("demo_start", first[T.ROBOT_STATE].stamp_ns))
    (tick1,) = _ticks(world, 1)
    core.handle(tick1[T.CLOCK])
    assert _commands(core.handle(tick1[T.ROBOT_STATE])) == []
    assert _commands(core.handle(tick1[T.CLOCK])) == []
    assert _commands(core.handle(tick1[T.CLOCK])) == []
    answer = _commands(core.handle(tick1[T.CLOCK]))
    assert [c.stamp_ns for c in answer] == [tick1[T.ROBOT_STATE].stamp_ns + PERIOD_NS]
    (tick2,) = _ticks(world, 1)
    core.handle(tick2[T.CLOCK])
    assert len(_commands(core.handle(tick2[T.ROBOT_STATE]))) == 1, "no more waiting in this demonstration"
