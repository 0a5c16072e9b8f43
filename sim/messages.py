"""World state -> wire messages (:mod:`schemas.messages`), and joint commands -> world targets.

Pure conversions for the simulator service: no bus, no clock. ``seq`` is left at 0; the
publisher numbers its messages.
"""

from __future__ import annotations

from schemas.conversions import pose_from_matrix
from schemas.messages import (
    ArmState,
    CameraImage,
    CameraIntrinsics,
    GroundTruthObject,
    GroundTruthPoses,
    JointCommand,
    RobotState,
)
from sim.camera import RgbdFrame, encode_color, encode_depth_png16
from sim.errors import WorldError
from sim.world import JointTargets, RobotStateSnapshot, World


def robot_state_message(state: RobotStateSnapshot) -> RobotState:
    """A :class:`RobotState` from a world snapshot (stamped with its sim time)."""
    return RobotState(
        stamp_ns=state.stamp_ns,
        joint_names=list(state.joint_names),
        joint_positions_rad=[float(v) for v in state.joint_positions_rad],
        joint_velocities_rad_s=[float(v) for v in state.joint_velocities_rad_s],
        joint_efforts_nm=None if state.joint_efforts_nm is None else [float(v) for v in state.joint_efforts_nm],
        left=ArmState(torso_from_tool=pose_from_matrix(state.torso_from_tool["left"]),
                      gripper_opening_m=float(state.gripper_opening_m["left"])),
        right=ArmState(torso_from_tool=pose_from_matrix(state.torso_from_tool["right"]),
                       gripper_opening_m=float(state.gripper_opening_m["right"])),
    )


def camera_image_message(
    world: World, frame: RgbdFrame, *, stamp_ns: int, color_encoding: str = "png", with_depth: bool = True
) -> CameraImage:
    """A :class:`CameraImage` of ``frame`` (colour PNG/JPEG, depth as lossless 16-bit PNG mm)."""
    cfg = world.camera_config
    return CameraImage(
        stamp_ns=stamp_ns,
        camera="head",
        intrinsics=CameraIntrinsics(width=cfg.width, height=cfg.height, fx=cfg.fx, fy=cfg.fy, cx=cfg.cx, cy=cfg.cy),
        torso_from_camera=pose_from_matrix(world.torso_from_camera()),
        color_encoding=color_encoding,  # type: ignore[arg-type]
        color=encode_color(frame.color, encoding=color_encoding),
        depth_encoding="png16" if with_depth else None,
        depth=encode_depth_png16(frame.depth_m) if with_depth else None,
        depth_scale_m=0.001,
    )


def ground_truth_message(world: World) -> GroundTruthPoses:
    """The true poses of the task's reported objects and the success predicate now."""
    config = world.task_config
    names = world.task.ground_truth_objects(config)
    return GroundTruthPoses(
        stamp_ns=world.time_ns,
        task=config.task,
        config=config.name,
        objects=[GroundTruthObject(name=n, torso_from_object=pose_from_matrix(world.object_pose(n))) for n in names],
        success=world.success(),
    )


def joint_targets_from_command(command: JointCommand) -> JointTargets:
    """A :class:`JointCommand` -> :class:`JointTargets` for :meth:`World.apply`."""
    if len(command.joint_names) != len(command.joint_positions_rad):
        raise WorldError(
            f"joint command has {len(command.joint_names)} names but {len(command.joint_positions_rad)} positions"
        )
    return JointTargets.of(
        command.joint_names,
        command.joint_positions_rad,
        left_gripper_opening_m=command.left_gripper_opening_m,
        right_gripper_opening_m=command.right_gripper_opening_m,
    )
