import numpy as np
import pytest

from robot.model import ARM_JOINTS
from sim.errors import SimError, TaskError, WorldError
from sim.world import HOME_ARM_RAD, JointTargets, World


def test_reset_state_is_home_and_consistent(physics_world, kinematics):
    physics_world.reset("pick-place", config="demo-1")
    state = physics_world.robot_state()
    assert state.stamp_ns == 0
    assert state.joint_positions_rad.shape == (30,) and state.joint_velocities_rad_s.shape == (30,)
    for arm in ("left", "right"):
        assert np.allclose(state.arm_joint_positions(arm), HOME_ARM_RAD[arm], atol=1e-5)
        fk = kinematics.torso_from_tool(arm, state.arm_joint_positions(arm))
        assert np.allclose(fk, state.torso_from_tool[arm], atol=1e-5)
        assert state.gripper_opening_m[arm] == pytest.approx(0.08, abs=1e-3)
    assert set(physics_world.object_poses()) == {"red_block", "green_block"}


def test_arm_tracks_a_target_and_gripper_follows_opening(physics_world, kinematics):
    physics_world.reset("pick-place", config="demo-1")
    target = kinematics.torso_from_tool("left", HOME_ARM_RAD["left"])
    target[:3, 3] += [0.1, -0.05, -0.03]
    result = kinematics.solve_ik("left", target, seed_rad=HOME_ARM_RAD["left"])
    assert result.success
    physics_world.step(JointTargets.for_arm("left", result.joint_positions_rad, gripper_opening_m=0.03), ticks=150)
    state = physics_world.robot_state()
    assert np.linalg.norm(state.torso_from_tool["left"][:3, 3] - target[:3, 3]) < 1e-3
    assert state.gripper_opening_m["left"] == pytest.approx(0.03, abs=1.5e-3)
    assert state.gripper_opening_m["right"] == pytest.approx(0.08, abs=1e-3)  # untouched arm holds
    assert state.stamp_ns == 150 * physics_world.config.control_period_ns


def _command_stream(n: int) -> list[JointTargets]:
    rng = np.random.default_rng(7)
    base = HOME_ARM_RAD["left"]
    out = []
    for k in range(n):
        q = base + 0.3 * np.sin(0.05 * k + rng.uniform(0, 0.1, size=7))
        out.append(JointTargets.for_arm("left", q, gripper_opening_m=0.08 - 0.0005 * k))
    return out


def _record(world: World, commands: list[JointTargets]) -> list[np.ndarray]:
    world.reset("pick-place", seed=3)
    stream = []
    for command in commands:
        world.step(command)
        s = world.robot_state()
        poses = world.object_poses()
        stream.append(np.concatenate([
            [s.stamp_ns], s.joint_positions_rad, s.joint_velocities_rad_s,
            s.torso_from_tool["left"].ravel(), [s.gripper_opening_m["left"]],
            poses["red_block"].ravel(), poses["green_block"].ravel(),
        ]))
    return stream


def test_same_task_seed_and_commands_give_identical_state_streams(physics_world):
    commands = _command_stream(120)
    first = _record(physics_world, commands)
    second = _record(physics_world, commands)
    assert len(first) == len(second) == 120
    for a, b in zip(first, second):
        assert np.array_equal(a, b)
    # and the stream does depend on the commands
    other = _record(physics_world, _command_stream(60)[::-1] + _command_stream(60))
    assert not np.array_equal(first[-1], other[-1])


def test_bad_use_raises_world_errors(physics_world):
    fresh = World(camera=None)
    with pytest.raises(WorldError):
        fresh.step()
    with pytest.raises(TaskError):
        fresh.reset("no-such-task")
    with pytest.raises(WorldError):
        physics_world.reset("pick-place", config="demo-1", seed=1)
    physics_world.reset("pick-place", config="demo-1")
    with pytest.raises(WorldError, match="not commandable"):
        physics_world.step(JointTargets.of(["torso_lift_joint"], [0.2]))
    with pytest.raises(WorldError):
        physics_world.step(JointTargets.of(ARM_JOINTS["left"], [0.0] * 6))
    with pytest.raises(WorldError):
        physics_world.step(JointTargets.of(left_gripper_opening_m=float("nan")))
    with pytest.raises(WorldError):
        physics_world.object_pose("blue_block")
    with pytest.raises(WorldError):
        physics_world.render()  # built without a camera
    assert issubclass(WorldError, SimError)


def test_joint_efforts_are_the_drives_and_show_an_arm_pressing_on_the_table(physics_world, kinematics):
    from sim.teachers.pick_place import top_down_pose

    config = physics_world.reset("peg-in-hole", config="demo-1")
    surface_z = float(config.pose("hole")[2, 3])
    spot = config.pose("hole")[:3, 3] + [0.0, 0.08, 0.0]  # bare table top beside the hole
    gains = physics_world.config.robot.arm_gains
    forces = {}
    for name, height_m in (("in the air", 0.06), ("pressing", -0.03)):
        target = top_down_pose(np.array([spot[0], spot[1], surface_z + height_m]), 0.0)
        result = kinematics.solve_ik("left", target, seed_rad=HOME_ARM_RAD["left"])
        assert result.success
        physics_world.step(JointTargets.for_arm("left", result.joint_positions_rad), ticks=300)
        state = physics_world.robot_state()
        index = [physics_world.joint_names.index(n) for n in ARM_JOINTS["left"]]
        q, qd = state.joint_positions_rad[index], state.joint_velocities_rad_s[index]
        tau = state.joint_efforts_nm[index]
        expected = gains.stiffness * (physics_world.robot.joint_targets()[index] - q) - gains.damping * qd
        np.testing.assert_allclose(tau, expected, rtol=1e-4, atol=1e-3)  # PhysX keeps the drive properties in float32
        forces[name] = np.linalg.pinv(kinematics["left"].jacobian(q).T)[:3] @ tau
    assert np.linalg.norm(forces["in the air"]) < 2.0, forces
    assert forces["pressing"][2] < -50.0 and abs(forces["pressing"][2]) > 5 * np.linalg.norm(forces["pressing"][:2]), forces


def test_scaled_drive_gains_keep_the_damping_ratio():
    from sim.config import DriveGains

    soft = DriveGains(stiffness=1e4, damping=200.0).scaled(0.25)
    assert soft == DriveGains(stiffness=2500.0, damping=100.0)  # damping / sqrt(stiffness) unchanged
    from pydantic import ValidationError

    from services.simulator.config import SimulatorConfig

    assert SimulatorConfig(arm_stiffness_scale=0.3).arm_stiffness_scale == 0.3
    with pytest.raises(ValidationError):
        SimulatorConfig(arm_stiffness_scale=0.0)
