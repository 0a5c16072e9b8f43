"""The PR2 articulation inside a SAPIEN scene: loading, drives, software gripper coupling,
gravity compensation, and state read-out.

Fixed base with ``base_footprint`` at the world origin. Arms: force-mode PD drives plus
gravity compensation (``compute_passive_force`` into ``set_qf``) every physics step. Grippers:
mimic joints are off (see :mod:`robot.model`); each physics step both finger targets are
set to the commanded finger angle clipped to within ``gripper_squeeze_rad`` of the mean
measured finger angle (a bounded, constant squeeze when an object blocks them), and each
fingertip and parallel link follows its own finger's measured angle (pads stay parallel).
Self-collision is off: every robot shape is put in one ignore group.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import sapien

from robot.model import (
    ARM_JOINTS,
    ARMS,
    GRIPPER_JOINTS,
    HEAD_CAMERA_LINK,
    TOOL_FRAMES,
    TORSO_LINK,
    Arm,
    finger_angle_from_opening,
    opening_from_finger_angle,
    prepared_urdf_path,
)
from sim.config import DriveGains, PhysicsConfig, RobotConfig
from sim.errors import WorldError

logger = logging.getLogger(__name__)

#: Collision groups of every robot shape: g2 bit 30 (ignore group) with id group 1, so robot
#: shapes never collide with each other but still collide with everything else.
_ROBOT_IGNORE_BIT = 1 << 30
_ROBOT_ID_GROUP = 1

#: Joints driven to a fixed posture.
TORSO_JOINT = "torso_lift_joint"
HEAD_PAN_JOINT = "head_pan_joint"
HEAD_TILT_JOINT = "head_tilt_joint"
LASER_TILT_JOINT = "laser_tilt_mount_joint"

#: Joints a joint command may set (the 14 arm joints and the head); grippers are commanded
#: by opening, the torso is fixed.
COMMANDABLE_JOINTS: tuple[str, ...] = ARM_JOINTS["left"] + ARM_JOINTS["right"] + (HEAD_PAN_JOINT, HEAD_TILT_JOINT)


def matrix_from_sapien_pose(pose: sapien.Pose) -> np.ndarray:
    """(4, 4) float64 homogeneous matrix of a SAPIEN pose."""
    return np.asarray(pose.to_transformation_matrix(), dtype=float)


@dataclass(frozen=True)
class _GripperIndex:
    l_finger: int
    r_finger: int
    followers: tuple[tuple[int, int], ...]  # (follower joint, finger it follows)


class Pr2Sim:
    """The PR2 in a scene. Joint vectors are in :attr:`joint_names` order (SAPIEN's 30 active
    joints); angles in rad, the torso lift in m."""

    def __init__(
        self,
        scene: sapien.Scene,
        *,
        robot: RobotConfig,
        physics: PhysicsConfig,
        home_arm_rad: dict[Arm, np.ndarray],
    ) -> None:
        self._cfg = robot
        self._timestep_s = physics.timestep_s
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.set_material(physics.friction, physics.friction, physics.restitution)
        self.articulation = loader.load(str(prepared_urdf_path()))
        self.articulation.set_root_pose(sapien.Pose())
        self.articulation.set_solver_position_iterations(physics.solver_position_iterations)
        self.articulation.set_solver_velocity_iterations(physics.solver_velocity_iterations)
        self.articulation.set_sleep_threshold(0.0)
        self._joints = list(self.articulation.get_active_joints())
        self.joint_names: tuple[str, ...] = tuple(j.name for j in self._joints)
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        self._links = {link.name: link for link in self.articulation.get_links()}
        for link in self.articulation.get_links():
            for shape in link.get_collision_shapes():
                g0, g1, g2, _g3 = shape.get_collision_groups()
                shape.set_collision_groups([g0, g1, g2 | _ROBOT_IGNORE_BIT, _ROBOT_ID_GROUP])
        self._gripper = {arm: self._gripper_index(arm) for arm in ARMS}
        self._setup_drives()
        self._targets = np.zeros(len(self._joints))
        self._gripper_cmd_rad = {arm: 0.0 for arm in ARMS}
        self._initial_posture(home_arm_rad)

    # ------------------------------------------------------------------ setup

    def _gripper_index(self, arm: Arm) -> _GripperIndex:
        g = GRIPPER_JOINTS[arm]
        i = self._index
        return _GripperIndex(
            l_finger=i[g.l_finger],
            r_finger=i[g.r_finger],
            followers=(
                (i[g.l_finger_tip], i[g.l_finger]),
                (i[g.r_finger_tip], i[g.r_finger]),
                (i[g.l_parallel_root], i[g.l_finger]),
                (i[g.r_parallel_root], i[g.r_finger]),
            ),
        )

    def _gains_for(self, name: str) -> DriveGains:
        cfg = self._cfg
        if name == TORSO_JOINT:
            return cfg.torso_gains
        if name in (HEAD_PAN_JOINT, HEAD_TILT_JOINT, LASER_TILT_JOINT):
            return cfg.head_gains
        if any(name in ARM_JOINTS[arm] for arm in ARMS):
            return cfg.arm_gains
        return cfg.gripper_gains

    def _setup_drives(self) -> None:
        for joint in self._joints:
            gains = self._gains_for(joint.name)
            joint.set_friction(0.0)
            joint.set_drive_properties(gains.stiffness, gains.damping, mode="force")

    def _initial_posture(self, home_arm_rad: dict[Arm, np.ndarray]) -> None:
        q = np.zeros(len(self._joints))
        q[self._index[TORSO_JOINT]] = self._cfg.torso_lift_m
        q[self._index[HEAD_PAN_JOINT]] = self._cfg.head_pan_rad
        q[self._index[HEAD_TILT_JOINT]] = self._cfg.head_tilt_rad
        for arm in ARMS:
            home = np.asarray(home_arm_rad[arm], dtype=float)
            for name, value in zip(ARM_JOINTS[arm], home, strict=True):
                q[self._index[name]] = value
            angle = finger_angle_from_opening(0.08)
            self._gripper_cmd_rad[arm] = angle
            gi = self._gripper[arm]
            q[gi.l_finger] = q[gi.r_finger] = angle
            for follower, _finger in gi.followers:
                q[follower] = angle
        self.articulation.set_qpos(q)
        self.articulation.set_qvel(np.zeros_like(q))
        self._targets = q.copy()
        for joint, target in zip(self._joints, self._targets, strict=True):
            joint.set_drive_target(float(target))

    # ------------------------------------------------------------------ commands

    def set_joint_targets(self, names: tuple[str, ...] | list[str], positions_rad: np.ndarray) -> None:
        """Set position targets of commandable joints (arm joints, head pan/tilt); others keep theirs."""
        positions = np.asarray(positions_rad, dtype=float)
        if positions.shape != (len(names),):
            raise WorldError(f"{len(names)} joint names but positions of shape {positions.shape}")
        if not np.all(np.isfinite(positions)):
            raise WorldError("joint targets contain NaN or inf")
        for name, value in zip(names, positions, strict=True):
            if name not in COMMANDABLE_JOINTS:
                raise WorldError(f"joint '{name}' is not commandable (commandable: arm joints, head)")
            i = self._index[name]
            self._targets[i] = value
            self._joints[i].set_drive_target(float(value))

    def set_gripper_opening(self, arm: Arm, opening_m: float) -> None:
        """Command the pad gap of ``arm``'s gripper (m); clipped to the gripper's range."""
        if arm not in ARMS:
            raise WorldError(f"unknown arm '{arm}'")
        if not np.isfinite(opening_m) or opening_m < 0:
            raise WorldError(f"gripper opening must be a finite number >= 0 m, got {opening_m}")
        self._gripper_cmd_rad[arm] = finger_angle_from_opening(opening_m)

    def before_physics_step(self) -> None:
        """Gripper coupling and gravity compensation; call before every ``scene.step()``."""
        qpos = self.articulation.get_qpos()
        squeeze = self._cfg.gripper_squeeze_rad
        for arm in ARMS:
            gi = self._gripper[arm]
            mean = 0.5 * (float(qpos[gi.l_finger]) + float(qpos[gi.r_finger]))
            target = float(np.clip(self._gripper_cmd_rad[arm], mean - squeeze, mean + squeeze))
            self._joints[gi.l_finger].set_drive_target(target)
            self._joints[gi.r_finger].set_drive_target(target)
            for follower, finger in gi.followers:
                self._joints[follower].set_drive_target(float(qpos[finger]))
        self.articulation.set_qf(self.articulation.compute_passive_force(True, True))

    # ------------------------------------------------------------------ state

    def joint_positions(self) -> np.ndarray:
        """(30,) measured joint positions (rad; torso lift in m)."""
        return np.asarray(self.articulation.get_qpos(), dtype=float)

    def joint_velocities(self) -> np.ndarray:
        """(30,) measured joint velocities (rad/s; torso lift in m/s)."""
        return np.asarray(self.articulation.get_qvel(), dtype=float)

    def joint_efforts(self) -> np.ndarray:
        """(30,) what each joint's drive exerts now, stiffness * (target - q) - damping * qdot
        (Nm; N for the torso lift): the effort a real robot's joint state reports, gravity
        compensation not included (an arm at rest under no load reads about 0)."""
        q = self.articulation.get_qpos()
        qd = self.articulation.get_qvel()
        out = np.empty(len(self._joints))
        for i, joint in enumerate(self._joints):
            target = float(np.asarray(joint.get_drive_target()).reshape(-1)[0])
            out[i] = float(joint.get_stiffness()) * (target - float(q[i])) - float(joint.get_damping()) * float(qd[i])
        return out

    def joint_targets(self) -> np.ndarray:
        """(30,) current drive targets of the commandable and fixed joints."""
        return self._targets.copy()

    def arm_joint_positions(self, arm: Arm) -> np.ndarray:
        """(7,) measured angles of ``arm`` in kinematic order."""
        q = self.articulation.get_qpos()
        return np.array([q[self._index[n]] for n in ARM_JOINTS[arm]], dtype=float)

    def link_pose(self, link_name: str) -> np.ndarray:
        """(4, 4) world_from_link."""
        try:
            link = self._links[link_name]
        except KeyError:
            raise WorldError(f"no link '{link_name}' on the PR2") from None
        return matrix_from_sapien_pose(link.entity_pose)

    def world_from_torso(self) -> np.ndarray:
        """(4, 4) pose of ``torso_lift_link`` in the world."""
        return self.link_pose(TORSO_LINK)

    def torso_from_link(self, link_name: str) -> np.ndarray:
        """(4, 4) pose of a link in the torso frame."""
        return np.linalg.inv(self.world_from_torso()) @ self.link_pose(link_name)

    def torso_from_tool(self, arm: Arm) -> np.ndarray:
        """(4, 4) measured tool pose of ``arm`` in the torso frame."""
        return self.torso_from_link(TOOL_FRAMES[arm])

    def torso_from_camera(self) -> np.ndarray:
        """(4, 4) head camera optical frame in the torso frame."""
        return self.torso_from_link(HEAD_CAMERA_LINK)

    def gripper_opening(self, arm: Arm) -> float:
        """Measured pad gap of ``arm``'s gripper (m)."""
        gi = self._gripper[arm]
        q = self.articulation.get_qpos()
        return opening_from_finger_angle(0.5 * (float(q[gi.l_finger]) + float(q[gi.r_finger])))

    def finger_links(self, arm: Arm) -> tuple[object, ...]:
        """The finger and fingertip link components of ``arm`` (contact checks)."""
        p = "l" if arm == "left" else "r"
        names = ("l_finger_link", "r_finger_link", "l_finger_tip_link", "r_finger_tip_link")
        return tuple(self._links[f"{p}_gripper_{n}"] for n in names)
