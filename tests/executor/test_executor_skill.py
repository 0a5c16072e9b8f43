"""Skill execution on the real PR2 kinematics (pinocchio), no bus: DMP plan -> IK -> ticks.

The robot is a first-order lag on the joint commands (each tick it covers half of the way to
the command it was given), so completion waits for the arm to settle as on the simulator.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.kinematics import TOP_DOWN_SEED, Pr2Kinematics
from robot.model import ARM_JOINTS
from schemas import messages as m
from schemas.conversions import matrix_from_pose, pose_from_matrix
from schemas.geometry import Pose
from services.executor.config import ExecutorConfig
from services.executor.core import ExecutorCore
from services.executor.dmp import shift_goal_pose
from services.executor.skill import SkillRefused, SkillRunner, check_plan_excursion, joint_error_rad, plan_skill
from services.executor.skill_config import SkillConfig, SkillSafetyConfig

PERIOD_NS = 10_000_000


@pytest.fixture(scope="module")
def kin() -> Pr2Kinematics:
    return Pr2Kinematics()


class LagRobot:
    """Both arms' joints; each tick they move ``gain`` of the way to the last command."""

    def __init__(self, kin: Pr2Kinematics, gain: float = 0.5) -> None:
        self.kin = kin
        self.gain = gain
        self.q = {a: TOP_DOWN_SEED[a].copy() for a in m.ARMS}
        self.target = {a: self.q[a].copy() for a in m.ARMS}
        self.gripper = {a: 0.08 for a in m.ARMS}
        self.stamp_ns = 0

    def state(self) -> m.RobotState:
        arms = {
            a: m.ArmState(torso_from_tool=pose_from_matrix(self.kin.torso_from_tool(a, self.q[a])), gripper_opening_m=self.gripper[a])
            for a in m.ARMS
        }
        return m.RobotState(
            stamp_ns=self.stamp_ns,
            joint_names=[*ARM_JOINTS["left"], *ARM_JOINTS["right"]],
            joint_positions_rad=[*self.q["left"], *self.q["right"]],
            joint_velocities_rad_s=[0.0] * 14,
            **arms,
        )

    def apply(self, cmd: m.JointCommand) -> None:
        assert cmd.stamp_ns == self.stamp_ns + PERIOD_NS, "commands are stamped for the next tick"
        for a in m.ARMS:
            idx = [cmd.joint_names.index(n) for n in ARM_JOINTS[a] if n in cmd.joint_names]
            if idx:
                self.target[a] = np.array([cmd.joint_positions_rad[i] for i in idx])
        if cmd.left_gripper_opening_m is not None:
            self.gripper["left"] = cmd.left_gripper_opening_m
        if cmd.right_gripper_opening_m is not None:
            self.gripper["right"] = cmd.right_gripper_opening_m

    def step(self) -> None:
        for a in m.ARMS:
            self.q[a] = self.q[a] + self.gain * (self.target[a] - self.q[a])
        self.stamp_ns += PERIOD_NS

    def tool(self, arm: m.Arm) -> np.ndarray:
        return self.kin.torso_from_tool(arm, self.q[arm])


def reach_exemplar(kin: Pr2Kinematics, offset_m=(-0.10, -0.08, -0.06), *, duration_s: float = 3.0, n: int = 31):
    """A min-jerk-like reach from the top-down seed pose by ``offset_m``, gripper 0.08 -> 0.02 m."""
    t0 = kin.torso_from_tool("left", TOP_DOWN_SEED["left"])
    times = np.linspace(0.0, duration_s, n)
    s = (1.0 - np.cos(np.pi * times / duration_s)) / 2.0
    positions = t0[:3, 3][None] + s[:, None] * np.asarray(offset_m)
    quats = np.tile(Rotation.from_matrix(t0[:3, :3]).as_quat(), (n, 1))
    gripper = 0.08 - 0.06 * s
    return times, np.column_stack([positions, quats, gripper])


def request(times, traj, *, request_id="r1", frame="torso", at_start=None, now=None, arm="left") -> m.SkillRequest:
    return m.SkillRequest(
        stamp_ns=0,
        request_id=request_id,
        arm=arm,
        skill=f"{arm}/0",
        exemplar=m.ExemplarRef(demo_id="d0", arm=arm, segment_index=0),
        times_s=list(map(float, times)),
        trajectory=np.asarray(traj).tolist(),
        frame=frame,
        frame_pose_at_demo_start=at_start,
        frame_pose_now=now,
    )


def run(runner: SkillRunner, robot: LagRobot, max_ticks: int = 2000, on_tick=None):
    """Tick ``runner`` against ``robot`` until it finishes: (commands, statuses). ``on_tick(tick)``
    sees each tick before its command reaches the robot (the robot still where the tick found it)."""
    commands, statuses = [], []
    for _ in range(max_ticks):
        if runner.finished:
            break
        tick = runner.on_state(robot.state())
        if on_tick is not None:
            on_tick(tick)
        if tick.command is not None:
            robot.apply(tick.command)
            commands.append(tick.command)
        if tick.status is not None:
            statuses.append(tick.status)
        robot.step()
    return commands, statuses


def test_skill_reproduces_a_constructed_reach(kin):
    times, traj = reach_exemplar(kin)
    robot = LagRobot(kin)
    cfg = SkillConfig()
    plan = plan_skill(request(times, traj), robot.state(), kinematics=kin, config=cfg)
    assert plan.ik_misses == 0 and plan.converged
    np.testing.assert_allclose(plan.commands.positions_rad[0], TOP_DOWN_SEED["left"])
    # The Cartesian plan reproduces the exemplar (same start and goal), at its own times.
    np.testing.assert_allclose(plan.dmp_poses[: len(times), :3], traj[:, :3], atol=2e-3)
    runner = SkillRunner(plan, cfg)
    commands, statuses = run(runner, robot)
    assert statuses[-1].state == "done" and statuses[-1].progress == 1.0 and "settled" in statuses[-1].detail
    assert all(s.state == "executing" for s in statuses[:-1]) and statuses
    tool = robot.tool("left")
    assert np.linalg.norm(tool[:3, 3] - traj[-1, :3]) < 1e-3
    assert np.degrees(Rotation.from_matrix(tool[:3, :3] @ matrix_from_pose(Pose.from_list(traj[-1, :7]))[:3, :3].T).magnitude()) < 1.0
    # Commands follow the plan tick by tick and never exceed the joint speed limit.
    q = np.array([c.joint_positions_rad for c in commands])
    assert np.max(np.abs(np.diff(q, axis=0))) <= cfg.safety.max_joint_speed_rad_s * PERIOD_NS * 1e-9 * 1.001
    assert all(c.source == "skill" and c.right_gripper_opening_m is None for c in commands)
    # The gripper follows the plan's gripper dimension (less the squeeze), synchronised with the arm.
    grip = np.array([c.left_gripper_opening_m for c in commands]) + cfg.gripper_squeeze_m
    half = int(round(1.5 / 0.01)) - 1  # command for t = 1.5 s, half way through the exemplar
    assert abs(grip[half] - 0.05) < 5e-3 and abs(grip[-1] - 0.02) < 1e-3
    assert runner.max_tracking_error_rad < 0.05
    msg = plan.dmp_plan_message(0)
    assert msg.converged and msg.dt_s == pytest.approx(0.1) and len(msg.trajectory) == plan.dmp_poses.shape[0]


def test_skill_converges_to_a_goal_moved_with_its_frame(kin):
    times, traj = reach_exemplar(kin)
    block_demo = np.eye(4)
    block_demo[:3, 3] = traj[-1, :3] + [0.02, 0.0, -0.10]
    block_now = np.eye(4)
    block_now[:3, :3] = Rotation.from_euler("z", 0.3).as_matrix()
    block_now[:3, 3] = block_demo[:3, 3] + [0.04, -0.05, 0.0]
    req = request(times, traj, frame="red_block", at_start=pose_from_matrix(block_demo), now=pose_from_matrix(block_now))
    expected = shift_goal_pose(traj[-1], torso_from_object_demo=block_demo, torso_from_object_now=block_now)
    robot = LagRobot(kin)
    plan = plan_skill(req, robot.state(), kinematics=kin, config=SkillConfig())
    np.testing.assert_allclose(plan.goal_pose, expected)
    commands, statuses = run(SkillRunner(plan, SkillConfig()), robot)
    assert statuses[-1].state == "done"
    tool = robot.tool("left")
    goal = matrix_from_pose(Pose.from_list(expected[:7]))
    assert np.linalg.norm(tool[:3, 3] - goal[:3, 3]) < 1e-3
    assert np.degrees(Rotation.from_matrix(tool[:3, :3] @ goal[:3, :3].T).magnitude()) < 1.0
    # The goal moved by the object's motion, rotation included (6-DOF, not a translation only).
    assert np.linalg.norm(goal[:3, 3] - traj[-1, :3]) > 0.05
    assert abs(commands[-1].left_gripper_opening_m - (0.02 - SkillConfig().gripper_squeeze_m)) < 1e-3


def test_fast_exemplar_is_slowed_to_the_joint_speed_limit(kin):
    times, traj = reach_exemplar(kin, offset_m=(-0.15, -0.15, -0.05), duration_s=0.6, n=7)
    robot = LagRobot(kin)
    cfg = SkillConfig(safety=SkillSafetyConfig(max_joint_speed_rad_s=0.5))
    plan = plan_skill(request(times, traj), robot.state(), kinematics=kin, config=cfg)
    assert plan.commands.time_scale > 1.0
    steps = np.abs(np.diff(plan.commands.positions_rad, axis=0))
    assert steps.max() <= 0.5 * PERIOD_NS * 1e-9 * 1.001
    assert plan.dmp_plan_message(0).dt_s == pytest.approx(0.1 * plan.commands.time_scale)


def _nan_traj(traj):
    bad = traj.copy()
    bad[3, 1] = np.nan
    return bad


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda t, x: request(t[:2], x[:2]), "at least 3"),
        (lambda t, x: request(t, _nan_traj(x)), "NaN"),
        (lambda t, x: request(t, x, frame="red_block", at_start=Pose.from_list(x[0, :7])), "never seen"),
        (lambda t, x: request(t[::-1], x), "increasing"),
    ],
    ids=["too-few-samples", "non-finite", "frame-without-pose", "bad-times"],
)
def test_bad_requests_are_refused_with_the_reason(kin, make, reason):
    times, traj = reach_exemplar(kin)
    with pytest.raises(SkillRefused, match=reason):
        plan_skill(make(times, traj), LagRobot(kin).state(), kinematics=kin, config=SkillConfig())


def test_a_goal_equal_to_the_current_pose_is_done_without_moving(kin):
    from services.executor.skill import SkillAlreadyDone

    times, traj = reach_exemplar(kin)
    state = LagRobot(kin).state()
    still = np.tile(traj[0], (len(times), 1))
    with pytest.raises(SkillAlreadyDone, match="nothing to do"):
        plan_skill(request(times, still), state, kinematics=kin, config=SkillConfig())


def test_plan_straying_from_the_demonstrated_region_is_refused():
    exemplar = np.column_stack([np.linspace(0.0, 0.1, 11), np.zeros(11), np.zeros(11)])
    safety = SkillSafetyConfig(max_plan_excursion_m=0.05)
    start, goal = np.zeros(3), np.array([0.3, 0.0, 0.0])
    inside = np.column_stack([np.linspace(0.0, 0.3, 20), np.full(20, 0.04), np.zeros(20)])
    check_plan_excursion(inside, exemplar, start_m=start, goal_m=goal, safety=safety)
    outside = inside.copy()
    outside[10, 2] = 0.12
    with pytest.raises(SkillRefused, match="leaves the demonstrated region by 12.0 cm"):
        check_plan_excursion(outside, exemplar, start_m=start, goal_m=goal, safety=safety)


def test_unframed_goal_policy(kin):
    times, traj = reach_exemplar(kin)
    state = LagRobot(kin).state()
    plan = plan_skill(request(times, traj, frame=None), state, kinematics=kin, config=SkillConfig())
    np.testing.assert_allclose(plan.goal_pose, traj[-1])
    refuse = SkillConfig(safety=SkillSafetyConfig(unframed_goal="refuse"))
    with pytest.raises(SkillRefused, match="no coordinate frame"):
        plan_skill(request(times, traj, frame=None), state, kinematics=kin, config=refuse)


# ------------------------------------------------------------------ through the executor's core


def feed(core: ExecutorCore, robot: LagRobot, ticks: int):
    """Run ``ticks`` control ticks; returns the outputs of each."""
    outputs = []
    for _ in range(ticks):
        out = core.handle(robot.state())
        for _topic, msg in out:
            if isinstance(msg, m.JointCommand):
                robot.apply(msg)
        outputs.append(out)
        robot.step()
    return outputs


def _of(outputs, kind):
    return [msg for out in outputs for _t, msg in out if isinstance(msg, kind)]


def test_unreachable_goal_is_refused_and_the_arm_stays_still(kin):
    times, traj = reach_exemplar(kin, offset_m=(0.9, 0.0, 0.0))  # 1.7 m in front of the torso
    core = ExecutorCore(kin, ExecutorConfig(), SkillConfig())
    robot = LagRobot(kin)
    before = robot.q["left"].copy()
    feed(core, robot, 1)
    out = core.handle(request(times, traj))
    assert [type(msg) for _t, msg in out] == [m.ExecutorStatus]
    status = out[0][1]
    assert status.state == "refused" and status.request_id == "r1" and "unreachable" in status.detail
    later = feed(core, robot, 20)
    assert not _of(later, m.JointCommand)
    np.testing.assert_array_equal(robot.q["left"], before)


def test_stop_halts_the_skill_within_one_tick(kin):
    times, traj = reach_exemplar(kin)
    core = ExecutorCore(kin, ExecutorConfig(), SkillConfig())
    robot = LagRobot(kin)
    feed(core, robot, 1)
    started = core.handle(request(times, traj))
    assert [type(msg) for _t, msg in started] == [m.DmpPlan, m.ExecutorStatus]
    assert started[1][1].state == "executing"
    feed(core, robot, 60)
    moving = np.abs(robot.target["left"] - robot.q["left"]).max()
    assert moving > 1e-4, "the arm is moving when the stop comes"
    out = core.handle(m.TeleopEvent(stamp_ns=robot.stamp_ns, kind="stop"))
    assert [(msg.state, msg.request_id) for _t, msg in out] == [("stopped", "r1")]
    measured = robot.q["left"].copy()
    after = feed(core, robot, 1)
    hold = _of(after, m.JointCommand)
    assert len(hold) == 1 and hold[0].source == "hold"
    np.testing.assert_allclose(hold[0].joint_positions_rad, measured)
    quiet = feed(core, robot, 30)
    assert not _of(quiet, m.JointCommand), "nothing more is commanded after the hold"
    np.testing.assert_allclose(robot.q["left"], measured, atol=1e-9)
    refused = core.handle(request(times, traj, request_id="r2"))
    assert refused[0][1].state == "refused" and "resume" in refused[0][1].detail
    core.handle(m.TeleopEvent(stamp_ns=robot.stamp_ns, kind="resume"))
    times2, traj2 = reach_exemplar(kin, offset_m=(-0.05, 0.0, 0.0))
    out = core.handle(request(times2, traj2, request_id="r3"))
    assert out[-1][1].state == "executing"


def test_teleop_is_ignored_during_a_skill_and_restarts_from_the_measured_arm(kin):
    times, traj = reach_exemplar(kin, duration_s=1.0, n=11)
    core = ExecutorCore(kin, ExecutorConfig(), SkillConfig())
    robot = LagRobot(kin)
    feed(core, robot, 1)
    # A teleop target before the skill: the left arm starts moving up.
    t0 = robot.tool("left")
    up = t0.copy()
    up[2, 3] += 0.05
    target = m.EndEffectorTarget(stamp_ns=robot.stamp_ns, arm="left", torso_from_tool=pose_from_matrix(up), gripper_opening_m=0.08)
    assert core.handle(target) == []
    feed(core, robot, 5)
    core.handle(request(times, traj))
    ignored = core.handle(target.model_copy(update={"stamp_ns": robot.stamp_ns}))
    assert ignored[0][1].state == "refused" and "running" in ignored[0][1].detail
    outputs = feed(core, robot, 400)
    done = [s for s in _of(outputs, m.ExecutorStatus) if s.state == "done"]
    assert len(done) == 1 and core.runner is None
    end = robot.q["left"].copy()
    quiet = feed(core, robot, 10)
    assert not _of(quiet, m.JointCommand), "teleop does not drive the arm back to its old target"
    np.testing.assert_allclose(robot.q["left"], end, atol=1e-6)


def test_outputs_are_a_function_of_the_ordered_inputs(kin):
    def session() -> list[str]:
        times, traj = reach_exemplar(kin, duration_s=1.0, n=11)
        core = ExecutorCore(kin, ExecutorConfig(), SkillConfig())
        robot = LagRobot(kin)
        out = feed(core, robot, 1)
        out.append(core.handle(request(times, traj)))
        out += feed(core, robot, 150)
        return [msg.model_dump_json() for tick in out for _t, msg in tick]

    assert session() == session()


def test_executor_reports_a_no_motion_skill_done_and_commands_nothing(kin):
    times, traj = reach_exemplar(kin)
    core = ExecutorCore(kin, ExecutorConfig(), SkillConfig())
    robot = LagRobot(kin)
    before = robot.q["left"].copy()
    feed(core, robot, 1)
    out = core.handle(request(times, np.tile(traj[0], (len(times), 1))))
    assert [(msg.state, msg.request_id) for _t, msg in out] == [("done", "r1")]
    assert not _of(feed(core, robot, 10), m.JointCommand)
    np.testing.assert_array_equal(robot.q["left"], before)


class BlockedRobot(LagRobot):
    """A LagRobot whose left tool cannot go below ``floor_z`` (a table top in its way): a step
    that would take it lower is undone (the arm stalls where it touched)."""

    def __init__(self, kin: Pr2Kinematics, floor_z: float) -> None:
        super().__init__(kin)
        self.floor_z = floor_z

    def step(self) -> None:
        before = self.q["left"].copy()
        super().step()
        if self.tool("left")[2, 3] < self.floor_z:
            self.q["left"] = before


def test_a_guarded_move_stops_a_blocked_descent_where_it_touched_and_leaves_a_free_one_alone(kin):
    from services.executor.skill_config import ContactStopConfig

    times, traj = reach_exemplar(kin, offset_m=(0.0, 0.0, -0.08))  # straight down 8 cm
    start_z = float(traj[0, 2])
    guarded = SkillConfig(contact_stop=ContactStopConfig(enabled=True))
    # a table 3 cm below the start: the descent touches it with 5 cm of command still to go
    robot = BlockedRobot(kin, floor_z=start_z - 0.03)
    plan = plan_skill(request(times, traj), robot.state(), kinematics=kin, config=guarded)
    assert plan.tool_positions_m is not None and plan.tool_positions_m.shape == (plan.n_ticks, 3)
    np.testing.assert_allclose(plan.tool_positions_m[-1], traj[-1, :3], atol=1e-3)
    runner = SkillRunner(plan, guarded)
    commands, statuses = run(runner, robot)
    assert statuses[-1].state == "done" and statuses[-1].detail.startswith("stopped at contact"), statuses[-1].detail
    assert commands[-1].source == "hold", "held where it stopped, on the next tick"
    np.testing.assert_allclose(commands[-1].joint_positions_rad, robot.q["left"], atol=1e-9)
    assert runner.progress < 0.95, "stopped before the plan's end"
    assert robot.tool("left")[2, 3] == pytest.approx(start_z - 0.03, abs=3e-3), "where it touched"
    held = len(commands)
    # the same blocked descent without the guard runs its plan out and pushes until the settle timeout
    robot = BlockedRobot(kin, floor_z=start_z - 0.03)
    commands, statuses = run(SkillRunner(plan_skill(request(times, traj), robot.state(), kinematics=kin, config=SkillConfig()), SkillConfig()), robot)
    assert "not settled" in statuses[-1].detail and len(commands) > held
    # a free descent (nothing in the way) with the guard on: the skill runs to its end as before
    robot = LagRobot(kin)
    commands, statuses = run(SkillRunner(plan_skill(request(times, traj), robot.state(), kinematics=kin, config=guarded), guarded), robot)
    assert statuses[-1].state == "done" and "settled" in statuses[-1].detail and not statuses[-1].detail.startswith("stopped")
    assert np.linalg.norm(robot.tool("left")[:3, 3] - traj[-1, :3]) < 1e-3


def test_a_fast_move_that_lags_its_command_is_not_taken_for_contact(kin):
    """Lagging by more than the guard's distance while moving is tracking, not a block."""
    from services.executor.skill_config import ContactStopConfig

    times, traj = reach_exemplar(kin, offset_m=(-0.15, -0.12, 0.0), duration_s=1.0, n=11)
    guarded = SkillConfig(contact_stop=ContactStopConfig(enabled=True))
    robot = LagRobot(kin, gain=0.05)  # a sluggish arm: far behind its command while it moves
    plan = plan_skill(request(times, traj), robot.state(), kinematics=kin, config=guarded)
    lags = []
    runner = SkillRunner(plan, guarded)

    def lag(tick) -> None:
        if tick.command is not None and runner.plan.tool_positions_m is not None and runner.phase == "executing":
            lags.append(np.linalg.norm(plan.tool_positions_m[min(runner._next - 1, plan.n_ticks - 1)] - robot.tool("left")[:3, 3]))

    _commands, statuses = run(runner, robot, max_ticks=3000, on_tick=lag)
    last = statuses[-1]
    assert max(lags) > 0.005, "it did lag by more than the guard's distance"
    assert last.state == "done" and not last.detail.startswith("stopped at contact"), last.detail


class EffortRobot(BlockedRobot):
    """A BlockedRobot that reports its left arm's drive efforts. ``law`` 'drive': an overdamped
    joint drive, stiffness * (target - q) - damping * qdot with the damping that makes a free
    arm's effort zero (a blocked arm's is its spring); 'inertia': a free arm whose efforts are
    J^T (mass * its tool's acceleration), nothing resisting it."""

    def __init__(self, kin: Pr2Kinematics, floor_z: float, *, law: str = "drive", stiffness: float = 1e4, mass_kg: float = 5.0) -> None:
        super().__init__(kin, floor_z)
        self.law, self.stiffness, self.mass_kg = law, stiffness, mass_kg
        self.qdot = np.zeros(7)
        self.tools = [self.tool("left")[:3, 3]] * 3

    def step(self) -> None:
        before = self.q["left"].copy()
        super().step()
        self.qdot = (self.q["left"] - before) / (PERIOD_NS * 1e-9)
        self.tools = [*self.tools[1:], self.tool("left")[:3, 3]]

    def efforts(self) -> np.ndarray:
        if self.law == "drive":
            damping = self.stiffness * PERIOD_NS * 1e-9 / self.gain
            return self.stiffness * (self.target["left"] - self.q["left"]) - damping * self.qdot
        dt = PERIOD_NS * 1e-9
        accel = (self.tools[2] - 2 * self.tools[1] + self.tools[0]) / dt**2
        return self.kin["left"].jacobian(self.q["left"])[:3].T @ (self.mass_kg * accel)

    def state(self) -> m.RobotState:
        return super().state().model_copy(update={"joint_efforts_nm": [*self.efforts(), *[0.0] * 7]})


def _guarded(force_n: float | None, **settings) -> SkillConfig:
    from services.executor.skill_config import ContactStopConfig

    return SkillConfig(contact_stop=ContactStopConfig(enabled=True, force_n=force_n, **settings))


def test_the_force_guard_stops_a_press_at_the_touch_before_the_stall_guard(kin):
    times, traj = reach_exemplar(kin, offset_m=(0.0, 0.0, -0.08))  # straight down 8 cm
    touch_z = float(traj[0, 2]) - 0.03
    stops = {}
    for force_n in (None, 20.0):
        robot = EffortRobot(kin, floor_z=touch_z)
        plan = plan_skill(request(times, traj), robot.state(), kinematics=kin, config=_guarded(force_n))
        assert (plan.tool_force_from_efforts is not None) == (force_n is not None)
        runner = SkillRunner(plan, _guarded(force_n))
        commands, statuses = run(runner, robot)
        assert statuses[-1].state == "done" and statuses[-1].detail.startswith("stopped at contact"), statuses[-1].detail
        assert commands[-1].source == "hold"
        np.testing.assert_allclose(commands[-1].joint_positions_rad, robot.q["left"], atol=1e-9)
        # how far the command had run on past the touch when the arm was held: what a held object is pushed with
        overrun_m = touch_z - kin.torso_from_tool("left", np.asarray(commands[-2].joint_positions_rad))[2, 3]
        stops[force_n] = (statuses[-1].detail, overrun_m)
    assert "stalled" in stops[None][0] and "pushed" in stops[20.0][0], stops
    assert stops[20.0][1] < 0.003 < stops[None][1], f"the force guard holds within a few mm of the touch: {stops}"


def test_the_force_guard_leaves_a_free_move_alone_and_needs_efforts(kin):
    times, traj = reach_exemplar(kin, offset_m=(0.0, 0.0, -0.08))
    # free descents (the floor far below): an overdamped drive, and an arm whose efforts are its inertia's (they push it
    # forward while it speeds up and brake it as it slows down; a push that does not speed it up is a block)
    fast_times, fast = reach_exemplar(kin, offset_m=(0.0, 0.0, -0.08), duration_s=0.6, n=7)
    for law in ("drive", "inertia"):
        robot = EffortRobot(kin, floor_z=-10.0, law=law, mass_kg=20.0)
        guarded = _guarded(10.0, speeding_up_m_s2=0.1)  # a 20 kg arm at 0.1 m/s2 is pushed with 2 N
        plan = plan_skill(request(fast_times, fast), robot.state(), kinematics=kin, config=guarded)
        pushes = []
        runner = SkillRunner(plan, guarded)

        def push(_tick) -> None:  # called within this iteration only
            pushes.append(float(np.linalg.norm(plan.tool_force_from_efforts[min(runner._next - 1, plan.n_ticks - 1)] @ robot.efforts())))

        _commands, statuses = run(runner, robot, on_tick=push)
        last = statuses[-1]
        assert last.state == "done" and last.detail.startswith("settled"), (law, last.detail)
        if law == "inertia":
            assert max(pushes) > 20.0, "its drives did push it (and brake it) harder than the guard's force"
    # a robot state without efforts: the stall guard alone
    robot = BlockedRobot(kin, floor_z=float(traj[0, 2]) - 0.03)
    plan = plan_skill(request(times, traj), robot.state(), kinematics=kin, config=_guarded(20.0))
    commands, statuses = run(SkillRunner(plan, _guarded(20.0)), robot)
    assert "stalled" in statuses[-1].detail, statuses[-1].detail


def test_the_wrist_roll_may_have_its_own_speed_limit():
    """A screw's turn: the wrist roll turns 3 rad in 1 s while the shoulder moves 0.3 rad."""
    from services.executor.skill import interpolate_to_ticks
    from services.executor.skill_config import SkillSafetyConfig

    times = np.linspace(0.0, 1.0, 11)
    s = (1.0 - np.cos(np.pi * times)) / 2.0
    joints = np.zeros((11, 7))
    joints[:, 0], joints[:, 6] = 0.3 * s, 3.0 * s
    lower, upper = np.full(7, -10.0), np.full(7, 10.0)
    plans = {}
    for wrist in (None, 3.0):
        limits = SkillSafetyConfig(max_wrist_roll_speed_rad_s=wrist).joint_speed_limits_rad_s()
        assert limits[:6].tolist() == [1.0] * 6 and limits[6] == (1.0 if wrist is None else 3.0)
        ticks = interpolate_to_ticks(times, joints, np.full(11, 0.08), period_s=0.01, max_speed_rad_s=limits, lower_rad=lower, upper_rad=upper)
        speeds = np.abs(np.diff(ticks.positions_rad, axis=0)).max(axis=0) / 0.01
        assert np.all(speeds <= limits * 1.001), (wrist, speeds)
        plans[wrist] = ticks
    # pi/2 * 3 = 4.7 rad/s at the peak: 4.8x slower under the 1 rad/s limit, 1.6x under 3 rad/s
    assert plans[None].time_scale == pytest.approx(4.8, rel=0.05) and plans[3.0].time_scale == pytest.approx(1.6, rel=0.05)
    with pytest.raises(ValueError):
        SkillSafetyConfig(max_wrist_roll_speed_rad_s=5.0)  # beyond the URDF's 3.6 rad/s


def test_a_skill_that_starts_pressed_on_the_table_backs_off_under_the_force_guard(kin):
    """A back-off after a missed insertion starts where the press ended, on the table top, and
    its first samples still push down a little: the force guard waits until the tool has moved
    5 mm (without that wait it stopped such skills at 3% of their plan in a peg-in-hole run)."""
    times, traj = reach_exemplar(kin, offset_m=(0.0, 0.0, 0.05), duration_s=2.0, n=21)  # up 5 cm ...
    traj[:, 2] -= 0.003 * np.sin(np.pi * np.clip(times / 0.6, 0.0, 1.0))  # ... after dipping 3 mm in its first 0.6 s
    robot = EffortRobot(kin, floor_z=float(traj[0, 2]) - 1e-4)  # the tool starts on the table
    plan = plan_skill(request(times, traj), robot.state(), kinematics=kin, config=_guarded(20.0))
    commands, statuses = run(SkillRunner(plan, _guarded(20.0)), robot)
    assert statuses[-1].detail.startswith("settled"), statuses[-1].detail
    assert robot.tool("left")[2, 3] == pytest.approx(traj[-1, 2], abs=1e-3)
    # the same with the guard watching from the first tick: stopped where it started
    robot = EffortRobot(kin, floor_z=float(traj[0, 2]) - 1e-4)
    eager = _guarded(20.0, force_after_m=0.0)
    commands, statuses = run(SkillRunner(plan_skill(request(times, traj), robot.state(), kinematics=kin, config=eager), eager), robot)
    assert "pushed" in statuses[-1].detail, statuses[-1].detail


def test_joint_error_compares_the_continuous_rolls_modulo_a_turn():
    """A wrist commanded two turns on reads as its wrapped angle: that is no error; an upper-arm
    or roll error is still seen (joints in ARM_JOINTS order: the forearm roll is 5th, the wrist
    roll 7th)."""
    commanded = np.array([0.1, 0.2, 0.3, -0.4, 0.5, -0.6, -4.0 * np.pi + 0.05])
    measured = commanded.copy()
    measured[6] = 0.05  # the same physical angle
    assert joint_error_rad(measured, commanded, "left") == pytest.approx(0.0, abs=1e-9)
    measured[4] += 2.0 * np.pi + 0.01  # forearm roll a turn and 0.01 rad off
    assert joint_error_rad(measured, commanded, "left") == pytest.approx(0.01, abs=1e-9)
    measured[1] += 0.3  # shoulder lift: no wrapping
    assert joint_error_rad(measured, commanded, "right") == pytest.approx(0.3, abs=1e-9)


def test_the_skills_phase_convergence_is_a_setting_and_validated():
    """The paper's 95 % by default; a faster one leaves less of a new start's offset at tau
    (alpha = -ln(1 - c)); out of (0, 1) is refused."""
    from pydantic import ValidationError

    from services.executor.skill_config import skill_dmp

    assert skill_dmp().dmp.phase_convergence == pytest.approx(0.95)
    assert skill_dmp(0.999).dmp.alpha == pytest.approx(-np.log(0.001))
    assert skill_dmp(0.999).dmp.forcing_scaling == skill_dmp().dmp.forcing_scaling == "goal_offset"
    with pytest.raises(ValidationError):
        skill_dmp(1.0)
