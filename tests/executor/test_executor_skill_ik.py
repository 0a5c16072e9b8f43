"""Joint-path construction of a skill: IK gap filling, continuous-joint unwrapping, refusals."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.kinematics import TOP_DOWN_SEED, Pr2Kinematics
from robot.model import ARM_JOINTS
from schemas import messages as m
from schemas.conversions import pose_from_matrix
from services.executor.skill import SkillRefused, check_joint_steps, fill_ik_gaps, plan_skill, unwrap_path
from services.executor.skill_config import SkillConfig, SkillSafetyConfig


@pytest.fixture(scope="module")
def kin() -> Pr2Kinematics:
    return Pr2Kinematics()


class MissingIk:
    """The real kinematics, except that the solves number ``miss`` (1-based) report failure."""

    def __init__(self, kin: Pr2Kinematics, miss: set[int]) -> None:
        self.kin, self.miss, self.calls = kin, miss, 0

    def __getitem__(self, arm):
        return self.kin[arm]

    def solve_ik(self, arm, target, *, seed_rad, options):
        self.calls += 1
        result = self.kin.solve_ik(arm, target, seed_rad=seed_rad, options=options)
        if self.calls in self.miss:
            # a wild best attempt, as DLS can return when it fails
            return replace(result, success=False, position_error_m=0.05, joint_positions_rad=result.joint_positions_rad + 1.0)
        return result


def _state(kin: Pr2Kinematics, q_left: np.ndarray) -> m.RobotState:
    arms = {
        a: m.ArmState(torso_from_tool=pose_from_matrix(kin.torso_from_tool(a, q)), gripper_opening_m=0.08)
        for a, q in (("left", q_left), ("right", TOP_DOWN_SEED["right"]))
    }
    return m.RobotState(
        stamp_ns=0,
        joint_names=[*ARM_JOINTS["left"], *ARM_JOINTS["right"]],
        joint_positions_rad=[*q_left, *TOP_DOWN_SEED["right"]],
        joint_velocities_rad_s=[0.0] * 14,
        **arms,
    )


def _request(kin: Pr2Kinematics, offset_m=(0.0, -0.15, 0.0)) -> m.SkillRequest:
    t0 = kin.torso_from_tool("left", TOP_DOWN_SEED["left"])
    times = np.linspace(0.0, 2.0, 21)
    s = (1.0 - np.cos(np.pi * times / 2.0)) / 2.0
    traj = np.column_stack([t0[:3, 3] + s[:, None] * np.asarray(offset_m), np.tile(Rotation.from_matrix(t0[:3, :3]).as_quat(), (21, 1)), np.full(21, 0.08)])
    return m.SkillRequest(
        stamp_ns=0, request_id="r", arm="left", skill="left/0", exemplar=m.ExemplarRef(demo_id="d", arm="left", segment_index=0),
        times_s=times.tolist(), trajectory=traj.tolist(), frame="torso",
    )  # fmt: skip


def test_fill_ik_gaps_interpolates_between_hits():
    joints = np.zeros((6, 7))
    joints[:, 0] = [0.0, 9.0, 9.0, 3.0, 4.0, 5.0]
    hit = np.array([True, False, False, True, True, True])
    out = fill_ik_gaps(joints, hit, SkillSafetyConfig(max_ik_miss_fraction=0.5))
    np.testing.assert_allclose(out[:, 0], [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])


@pytest.mark.parametrize(
    ("hit", "reason"),
    [
        ([True, True, True, True, False], "goal unreachable"),
        ([True, False, False, True, True, True, True, True, True, True], "consecutive"),
        ([True, False, True, False, True, False, True, True], "plan samples"),
    ],
    ids=["goal-miss", "long-gap", "too-many"],
)
def test_fill_ik_gaps_refuses(hit, reason):
    hit = np.array(hit)
    safety = SkillSafetyConfig(max_consecutive_ik_misses=1, max_ik_miss_fraction=0.3)
    with pytest.raises(SkillRefused, match=reason):
        fill_ik_gaps(np.zeros((hit.size, 7)), hit, safety)


def test_unwrap_path_keeps_continuous_joints_continuous():
    mask = np.array([False, False, False, False, True, False, True])
    joints = np.zeros((3, 7))
    joints[:, 4] = [3.1, -3.1, 3.1]  # crosses +-pi: really 3.1 -> 3.18 -> 3.1
    joints[:, 6] = [0.0, 2 * np.pi + 0.1, 0.2]
    joints[:, 0] = [0.0, 2 * np.pi, 0.0]  # a limited joint is never shifted
    out = unwrap_path(joints, mask)
    np.testing.assert_allclose(out[:, 4], [3.1, 2 * np.pi - 3.1, 3.1])
    np.testing.assert_allclose(out[:, 6], [0.0, 0.1, 0.2])
    np.testing.assert_allclose(out[:, 0], joints[:, 0])


def test_joint_jump_is_refused():
    joints = np.zeros((3, 7))
    joints[2, 3] = 1.0
    with pytest.raises(SkillRefused, match="changed branch"):
        check_joint_steps(joints, SkillSafetyConfig(max_plan_joint_step_rad=0.5))


def test_plan_bridges_ik_misses_by_joint_interpolation(kin):
    state = _state(kin, TOP_DOWN_SEED["left"])
    clean = plan_skill(_request(kin), state, kinematics=kin, config=SkillConfig())
    missing = MissingIk(kin, miss={5, 6})  # plan samples 5 and 6
    bridged = plan_skill(_request(kin), state, kinematics=missing, config=SkillConfig())  # type: ignore[arg-type]
    assert clean.ik_misses == 0 and bridged.ik_misses == 2
    # The bridged samples lie between their neighbours, close to the true solutions (not at the wild attempts).
    np.testing.assert_allclose(bridged.knot_joints_rad[5:7], clean.knot_joints_rad[5:7], atol=0.02)
    np.testing.assert_allclose(bridged.commands.positions_rad[-1], clean.commands.positions_rad[-1], atol=1e-3)


def test_plan_starts_from_the_measured_continuous_joint_turn(kin):
    q = TOP_DOWN_SEED["left"].copy()
    q[6] += 2 * np.pi  # the wrist roll measured one turn further: same pose
    plan = plan_skill(_request(kin), _state(kin, q), kinematics=kin, config=SkillConfig())
    np.testing.assert_allclose(plan.commands.positions_rad[0], q)
    assert np.max(np.abs(np.diff(plan.commands.positions_rad, axis=0))) < 0.05, "no 2 pi jump to another turn"


def test_a_fast_wrist_turn_is_a_motion_when_the_tool_turns_as_far():
    """A screwing turn: the wrist roll steps 0.9 rad between two plan samples. Refused as a
    branch change when the planned tool does not turn (or turns less), run when it turns as far."""
    joints = np.zeros((3, 7))
    joints[2, 6] = 0.9
    safety = SkillSafetyConfig(max_plan_joint_step_rad=0.5)
    check_joint_steps(joints, safety, tool_turn_rad=np.array([0.0, 0.9]))
    with pytest.raises(SkillRefused, match="changed branch"):
        check_joint_steps(joints, safety, tool_turn_rad=np.array([0.0, 0.3]))
    with pytest.raises(SkillRefused, match="changed branch"):
        check_joint_steps(joints, safety)
    joints[2, 3] = 0.9  # the elbow does not turn the tool about its axis: still a jump
    with pytest.raises(SkillRefused, match="joint 3"):
        check_joint_steps(joints, safety, tool_turn_rad=np.array([0.0, 0.9]))
