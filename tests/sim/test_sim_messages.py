import numpy as np
import pytest

from robot.model import ARM_JOINTS
from robot.transforms import xyz_quat_to_matrix
from schemas.messages import CameraImage, GroundTruthPoses, JointCommand, RobotState
from sim.camera import decode_color, decode_depth_png16
from sim.errors import WorldError
from sim.messages import (
    camera_image_message,
    ground_truth_message,
    joint_targets_from_command,
    robot_state_message,
)
from sim.world import HOME_ARM_RAD


def test_robot_state_and_ground_truth_messages_validate(physics_world):
    physics_world.reset("pick-place", config="demo-3")
    physics_world.step(ticks=5)
    state = physics_world.robot_state()
    msg = RobotState.model_validate_json(robot_state_message(state).model_dump_json())
    assert msg.stamp_ns == 5 * physics_world.config.control_period_ns
    assert len(msg.joint_names) == 30
    tool = xyz_quat_to_matrix(np.array(msg.left.torso_from_tool.as_list()))
    assert np.allclose(tool, state.torso_from_tool["left"], atol=1e-6)
    truth = GroundTruthPoses.model_validate_json(ground_truth_message(physics_world).model_dump_json())
    assert truth.task == "pick-place" and truth.config == "demo-3" and truth.success is False
    assert {o.name for o in truth.objects} == {"red_block", "green_block"}


def test_camera_message_round_trips(camera_world):
    camera_world.reset("pick-place", config="demo-1")
    frame = camera_world.render()
    msg = CameraImage.model_validate_json(camera_image_message(camera_world, frame, stamp_ns=0).model_dump_json())
    assert msg.intrinsics.fx == 525.0 and msg.depth_encoding == "png16"
    assert np.array_equal(decode_color(msg.color), frame.color)
    assert decode_depth_png16(msg.depth).shape == (480, 640)


def test_joint_command_becomes_targets(physics_world):
    physics_world.reset("pick-place", config="demo-1")
    command = JointCommand(stamp_ns=0, joint_names=list(ARM_JOINTS["right"]),
                           joint_positions_rad=list(HOME_ARM_RAD["right"] + 0.05), right_gripper_opening_m=0.02)
    physics_world.step(joint_targets_from_command(command), ticks=100)
    assert np.allclose(physics_world.robot.arm_joint_positions("right"), HOME_ARM_RAD["right"] + 0.05, atol=2e-3)
    assert physics_world.gripper_opening("right") == pytest.approx(0.02, abs=2e-3)
    bad = JointCommand(stamp_ns=0, joint_names=["r_shoulder_pan_joint"], joint_positions_rad=[0.0, 1.0])
    with pytest.raises(WorldError):
        joint_targets_from_command(bad)
