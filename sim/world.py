"""The simulated world: one SAPIEN scene with the PR2, a task's objects and the head camera.

This is the pure, in-process API the simulator service wraps::

    world = World()
    cfg = world.reset("pick-place", config="demo-1")      # or seed=17
    world.step(JointTargets.of(names, positions, left_gripper_opening_m=0.08))
    state = world.robot_state()          # joints, tool poses (torso frame), grippers
    frame = world.render()               # RGB-D from the head camera
    world.success()                      # the task's predicate on the physics state

Time is the number of control ticks times the control period; nothing reads the wall clock.
Determinism: :meth:`World.reset` builds a fresh scene, so the same task/config/seed and the
same command stream give the same state stream, bit for bit.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
import sapien

from robot.model import ARM_JOINTS, ARMS, CONTINUOUS_ARM_JOINTS, HEAD_CAMERA_LINK, Arm
from robot.transforms import wrap_near
from sim.camera import CameraConfig, HeadCamera, RgbdFrame
from sim.config import WorldConfig
from sim.errors import WorldError
from sim.fiducials import Fiducial
from sim.objects import ObjectSpec, build_object, check_unique_marker_ids
from sim.robot_sim import COMMANDABLE_JOINTS, Pr2Sim, matrix_from_sapien_pose
from sim.tasks import Task, TaskConfig, make_task

logger = logging.getLogger(__name__)

#: Arm posture at reset (rad, kinematic order): the tool top-down at (0.40, +-0.45, 0.0) m in
#: the torso frame, beside the table and out of the camera's view (an IK solution from
#: TOP_DOWN_SEED). The right arm mirrors the left (pans and rolls negated).
HOME_ARM_RAD: dict[Arm, np.ndarray] = {
    "left": np.array([1.155, -0.048, 1.005, -1.856, 1.341, -2.094, 2.364]),
}
HOME_ARM_RAD["right"] = HOME_ARM_RAD["left"] * np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])

_GRIPPER_PREFIX = "gripper:"
_CONTINUOUS_JOINTS = frozenset(name for arm in ARMS for name in CONTINUOUS_ARM_JOINTS[arm])
#: Links whose visuals are hidden: the head camera's optical frame sits inside the head
#: tilt shell, which otherwise shows as a band at the near plane across the image.
CAMERA_HIDDEN_LINKS = ("head_tilt_link",)


@dataclass(frozen=True)
class JointTargets:
    """A joint command: position targets (rad) for some commandable joints and optional
    gripper openings (m). Joints not named keep their previous targets."""

    names: tuple[str, ...] = ()
    positions_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gripper_opening_m: Mapping[Arm, float] = field(default_factory=dict)

    @classmethod
    def of(
        cls,
        names: tuple[str, ...] | list[str] = (),
        positions_rad: np.ndarray | list[float] = (),
        *,
        left_gripper_opening_m: float | None = None,
        right_gripper_opening_m: float | None = None,
    ) -> "JointTargets":
        grippers: dict[Arm, float] = {}
        if left_gripper_opening_m is not None:
            grippers["left"] = float(left_gripper_opening_m)
        if right_gripper_opening_m is not None:
            grippers["right"] = float(right_gripper_opening_m)
        return cls(tuple(names), np.asarray(positions_rad, dtype=float).reshape(-1), grippers)

    @classmethod
    def for_arm(cls, arm: Arm, arm_positions_rad: np.ndarray, *, gripper_opening_m: float | None = None) -> "JointTargets":
        """Targets of one arm's 7 joints (kinematic order) and optionally its gripper."""
        grippers = {} if gripper_opening_m is None else {arm: float(gripper_opening_m)}
        return cls(ARM_JOINTS[arm], np.asarray(arm_positions_rad, dtype=float).reshape(-1), grippers)


@dataclass(frozen=True)
class RobotStateSnapshot:
    """Measured robot state at ``stamp_ns``.

    joint_positions_rad / joint_velocities_rad_s: (30,) in ``joint_names`` order.
    torso_from_tool: arm -> (4, 4). gripper_opening_m: arm -> pad gap (m).
    joint_efforts_nm: (30,) the drives' efforts (:meth:`sim.robot_sim.Pr2Sim.joint_efforts`).
    """

    stamp_ns: int
    joint_names: tuple[str, ...]
    joint_positions_rad: np.ndarray
    joint_velocities_rad_s: np.ndarray
    torso_from_tool: Mapping[Arm, np.ndarray]
    gripper_opening_m: Mapping[Arm, float]
    joint_efforts_nm: np.ndarray | None = None

    def arm_joint_positions(self, arm: Arm) -> np.ndarray:
        """(7,) measured angles of ``arm`` in kinematic order."""
        index = {n: i for i, n in enumerate(self.joint_names)}
        return np.array([self.joint_positions_rad[index[n]] for n in ARM_JOINTS[arm]])


def _configure_physx(config: WorldConfig) -> None:
    """Process-wide PhysX defaults; they apply to scenes and bodies created afterwards."""
    p = config.physics
    sapien.physx.set_scene_config(
        gravity=np.array([0.0, 0.0, -p.gravity_m_s2], dtype=np.float32),
        enable_tgs=True,
        enable_pcm=True,
        enable_ccd=False,
        enable_enhanced_determinism=False,
        enable_friction_every_iteration=True,
        cpu_workers=0,
    )
    sapien.physx.set_default_material(p.friction, p.friction, p.restitution)
    sapien.physx.set_shape_config(contact_offset=p.contact_offset_m, rest_offset=p.rest_offset_m)
    sapien.physx.set_body_config(
        solver_position_iterations=p.solver_position_iterations,
        solver_velocity_iterations=p.solver_velocity_iterations,
        sleep_threshold=0.005,
    )


class World:
    """The PR2 and one task's objects in a SAPIEN scene (see the module docstring)."""

    def __init__(
        self,
        config: WorldConfig = WorldConfig(),
        *,
        camera: CameraConfig | None = CameraConfig(),
        home_arm_rad: Mapping[Arm, np.ndarray] | None = None,
    ) -> None:
        self.config = config
        self._substeps = config.substeps  # validates the control period
        self._camera_config = camera
        self._home = {arm: np.asarray((home_arm_rad or HOME_ARM_RAD)[arm], dtype=float) for arm in ARMS}
        self._scene: sapien.Scene | None = None
        self._robot: Pr2Sim | None = None
        self._camera: HeadCamera | None = None
        self._task: Task | None = None
        self._task_config: TaskConfig | None = None
        self._entities: dict[str, sapien.Entity] = {}
        self._specs: dict[str, ObjectSpec] = {}
        self._tick = 0
        self._torso_from_world = np.eye(4)
        self._task_state: dict = {}
        self._task_ticks = False

    # ------------------------------------------------------------------ lifecycle

    def reset(self, task: str, *, config: str | None = None, seed: int | None = None) -> TaskConfig:
        """Rebuild the scene for ``task`` in configuration ``config`` (a name) or the sampler's
        draw ``seed`` (default 0); time restarts at 0. Returns the configuration."""
        task_obj = make_task(task)
        if config is not None and seed is not None:
            raise WorldError("reset takes a configuration name or a seed, not both")
        task_config = task_obj.configuration(config) if config is not None else task_obj.sample(0 if seed is None else int(seed))
        specs = task_obj.objects(task_config)
        check_unique_marker_ids(specs)
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise WorldError(f"task '{task}' has duplicate object names: {names}")
        clashes = [n for n in names if n.startswith(_GRIPPER_PREFIX) or n.endswith("_link")]
        if clashes:
            raise WorldError(f"object names may not look like robot links or grippers: {clashes}")

        self._release()
        _configure_physx(self.config)
        scene = sapien.Scene()
        scene.set_timestep(self.config.physics.timestep_s)
        scene.add_ground(0.0)
        scene.set_ambient_light([0.45, 0.45, 0.45])
        scene.add_directional_light([0.3, 0.2, -1.0], [0.75, 0.75, 0.75], shadow=False)
        robot = Pr2Sim(scene, robot=self.config.robot, physics=self.config.physics, home_arm_rad=self._home)
        world_from_torso = robot.world_from_torso()
        self._torso_from_world = np.linalg.inv(world_from_torso)
        entities = {
            spec.name: build_object(scene, spec, world_from_torso=world_from_torso, friction=self.config.physics.friction)
            for spec in specs
        }
        camera = None
        if self._camera_config is not None:
            mount = robot.articulation.find_link_by_name(HEAD_CAMERA_LINK).entity
            camera = HeadCamera(scene, mount, self._camera_config)
            for name in CAMERA_HIDDEN_LINKS:
                body = robot.articulation.find_link_by_name(name).entity.find_component_by_type(
                    sapien.render.RenderBodyComponent
                )
                if body is not None:
                    body.visibility = 0.0
        self._scene, self._robot, self._camera = scene, robot, camera
        self._task, self._task_config = task_obj, task_config
        self._task_state = task_obj.initial_state(task_config)
        self._task_ticks = type(task_obj).on_tick is not Task.on_tick
        self._entities = entities
        self._specs = {s.name: s for s in specs}
        self._tick = 0
        logger.info("reset to task %s configuration %s", task, task_config.name)
        return task_config

    def _release(self) -> None:
        self._camera = None
        self._robot = None
        self._entities = {}
        self._scene = None

    def close(self) -> None:
        """Drop the scene (the world can be reset again)."""
        self._release()

    # ------------------------------------------------------------------ stepping

    def _require(self) -> tuple[sapien.Scene, Pr2Sim]:
        if self._scene is None or self._robot is None:
            raise WorldError("the world has no scene yet: call reset(task, ...) first")
        return self._scene, self._robot

    def apply(self, targets: JointTargets) -> None:
        """Set drive targets; they hold until changed."""
        _scene, robot = self._require()
        if len(targets.names) != targets.positions_rad.shape[0]:
            raise WorldError(f"{len(targets.names)} joint names but {targets.positions_rad.shape[0]} positions")
        if targets.names:
            robot.set_joint_targets(targets.names, self._on_measured_branch(robot, targets.names, targets.positions_rad))
        for arm, opening in targets.gripper_opening_m.items():
            robot.set_gripper_opening(arm, opening)

    @staticmethod
    def _on_measured_branch(robot: Pr2Sim, names: tuple[str, ...], positions_rad: np.ndarray) -> np.ndarray:
        """Targets of the continuous joints (forearm and wrist rolls) moved by whole turns to
        within pi of the measured angle; other joints unchanged.

        PhysX wraps a continuous joint's angle into [-2 pi, 2 pi] and its drive breaks down for
        targets beyond that (the wrist spins wildly), so a wrist rotated through several turns
        (screwing) only tracks if each target is expressed on the branch the joint is on now.
        The rotation commanded is the same modulo whole turns."""
        out = np.asarray(positions_rad, dtype=float).copy()
        measured = None
        for i, name in enumerate(names):
            if name in _CONTINUOUS_JOINTS:
                if measured is None:
                    measured = dict(zip(robot.joint_names, robot.joint_positions()))
                out[i] = wrap_near(out[i], float(measured[name]))
        return out

    def step(self, targets: JointTargets | None = None, *, ticks: int = 1) -> None:
        """Apply ``targets`` (if any) and advance ``ticks`` control periods."""
        scene, robot = self._require()
        if targets is not None:
            self.apply(targets)
        for _ in range(int(ticks)):
            for _ in range(self._substeps):
                robot.before_physics_step()
                scene.step()
            self._tick += 1
            if self._task_ticks:
                self.task.on_tick(self, self.task_config, self._task_state)

    @property
    def tick(self) -> int:
        """Control ticks since the last reset."""
        return self._tick

    @property
    def time_ns(self) -> int:
        """Sim time since the last reset (ns)."""
        return self._tick * self.config.control_period_ns

    # ------------------------------------------------------------------ robot state

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._require()[1].joint_names

    @property
    def commandable_joints(self) -> tuple[str, ...]:
        return COMMANDABLE_JOINTS

    def robot_state(self) -> RobotStateSnapshot:
        """Measured joints, tool poses (torso frame) and gripper openings now."""
        _scene, robot = self._require()
        return RobotStateSnapshot(
            stamp_ns=self.time_ns,
            joint_names=robot.joint_names,
            joint_positions_rad=robot.joint_positions(),
            joint_velocities_rad_s=robot.joint_velocities(),
            torso_from_tool={arm: robot.torso_from_tool(arm) for arm in ARMS},
            gripper_opening_m={arm: robot.gripper_opening(arm) for arm in ARMS},
            joint_efforts_nm=robot.joint_efforts(),
        )

    def gripper_opening(self, arm: Arm) -> float:
        return self._require()[1].gripper_opening(arm)

    @property
    def robot(self) -> Pr2Sim:
        """The PR2 (read-only use: link poses, targets)."""
        return self._require()[1]

    # ------------------------------------------------------------------ objects

    @property
    def task(self) -> Task:
        if self._task is None:
            raise WorldError("no task: call reset first")
        return self._task

    @property
    def task_config(self) -> TaskConfig:
        if self._task_config is None:
            raise WorldError("no task: call reset first")
        return self._task_config

    @property
    def task_state(self) -> dict:
        """The current task's per-episode record (see :meth:`sim.tasks.Task.on_tick`)."""
        return self._task_state

    def object_names(self) -> tuple[str, ...]:
        return tuple(self._entities)

    def _entity(self, name: str) -> sapien.Entity:
        try:
            return self._entities[name]
        except KeyError:
            raise WorldError(f"no object '{name}' (objects: {', '.join(self._entities)})") from None

    def object_pose(self, name: str) -> np.ndarray:
        """(4, 4) torso_from_object now."""
        return self._torso_from_world @ matrix_from_sapien_pose(self._entity(name).pose)

    def set_object_pose(self, name: str, torso_from_object: np.ndarray) -> None:
        """Teleport a dynamic object (scene setup and tests; never a control input), at rest."""
        pose = np.asarray(torso_from_object, dtype=float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise WorldError(f"object pose must be a finite (4, 4) transform, got shape {pose.shape}")
        entity = self._entity(name)
        body = entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        if body is None:
            raise WorldError(f"object '{name}' is static")
        entity.pose = sapien.Pose(np.linalg.inv(self._torso_from_world) @ pose)
        body.linear_velocity = np.zeros(3)
        body.angular_velocity = np.zeros(3)

    def object_poses(self) -> dict[str, np.ndarray]:
        """Name -> (4, 4) torso_from_object of every dynamic object."""
        return {n: self.object_pose(n) for n, s in self._specs.items() if not s.is_static}

    def object_velocity(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Linear (3,) m/s and angular (3,) rad/s velocity of an object, torso frame."""
        entity = self._entity(name)
        body = entity.find_component_by_type(sapien.physx.PhysxRigidBodyComponent)
        if body is None:
            return np.zeros(3), np.zeros(3)
        r = self._torso_from_world[:3, :3]
        return r @ np.asarray(body.linear_velocity, dtype=float), r @ np.asarray(body.angular_velocity, dtype=float)

    def fiducials(self) -> dict[str, tuple[Fiducial, ...]]:
        """Object name -> its markers (ids, sizes, object_from_marker)."""
        return {n: s.fiducials for n, s in self._specs.items() if s.fiducials}

    def _body_names(self, name: str) -> set[str]:
        """Entity names of a body: an object, or the fingertip links of a gripper."""
        if name.startswith(_GRIPPER_PREFIX):
            arm = name[len(_GRIPPER_PREFIX) :]
            if arm not in ARMS:
                raise WorldError(f"unknown gripper '{name}' (gripper:left or gripper:right)")
            return {link.name for link in self._require()[1].finger_links(arm)}  # type: ignore[attr-defined]
        return {self._entity(name).name}

    def contacts(self, name_a: str, name_b: str, *, max_separation_m: float = 1e-3) -> list[np.ndarray]:
        """Contact points (3,) in the torso frame between two bodies (object names or
        ``gripper:left`` / ``gripper:right``), within ``max_separation_m``."""
        scene, _robot = self._require()
        a, b = self._body_names(name_a), self._body_names(name_b)
        points: list[np.ndarray] = []
        if a & b:
            return points
        for contact in scene.get_contacts():
            n0, n1 = contact.bodies[0].entity.name, contact.bodies[1].entity.name
            if (n0 in a and n1 in b) or (n0 in b and n1 in a):
                for point in contact.points:
                    if point.separation <= max_separation_m:
                        points.append((self._torso_from_world @ np.append(point.position, 1.0))[:3])
        return points

    def in_contact(self, name_a: str, name_b: str) -> bool:
        """True if the two bodies touch now."""
        return bool(self.contacts(name_a, name_b))

    # ------------------------------------------------------------------ joints (task hooks)

    def attach_joint(
        self, parent: str, child: str, *, parent_from_anchor: np.ndarray, child_from_anchor: np.ndarray
    ) -> sapien.physx.PhysxDriveComponent:
        """A 6-DOF joint (PhysX D6, SAPIEN's drive component) from an anchor on object
        ``parent`` (static or dynamic) to an anchor on dynamic object ``child``; anchors are
        (4, 4) poses in each object's frame. Every axis starts free: the caller (a task's
        :meth:`sim.tasks.Task.on_tick`) sets its limits and drives. The two bodies stop
        colliding with each other while joined. Gone after :meth:`detach_joint` or a reset."""
        scene, _robot = self._require()
        anchors = [np.asarray(a, dtype=float) for a in (parent_from_anchor, child_from_anchor)]
        if any(a.shape != (4, 4) or not np.all(np.isfinite(a)) for a in anchors):
            raise WorldError("joint anchors must be finite (4, 4) transforms")
        parent_body = self._entity(parent).find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
        child_body = self._entity(child).find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        if child_body is None:
            raise WorldError(f"object '{child}' is static: a joint's child must be dynamic")
        return scene.create_drive(parent_body, sapien.Pose(anchors[0]), child_body, sapien.Pose(anchors[1]))

    def detach_joint(self, joint: sapien.physx.PhysxDriveComponent) -> None:
        """Remove a joint made by :meth:`attach_joint` (the bodies collide again)."""
        self._require()
        entity = joint.entity
        if entity is not None:
            entity.remove_component(joint)

    def success(self) -> bool:
        """The current task's success predicate on the physics state."""
        return bool(self.task.success(self, self.task_config))

    # ------------------------------------------------------------------ camera

    def _require_camera(self) -> HeadCamera:
        self._require()
        if self._camera is None:
            raise WorldError("this world was built without a camera")
        return self._camera

    def render(self) -> RgbdFrame:
        """RGB-D frame of the head camera now."""
        return self._require_camera().render()

    @property
    def camera_config(self) -> CameraConfig:
        return self._require_camera().config

    def torso_from_camera(self) -> np.ndarray:
        """(4, 4) head camera optical frame (z forward, x right, y down) in the torso frame."""
        return self._require()[1].torso_from_camera()


__all__ = ["CAMERA_HIDDEN_LINKS", "HOME_ARM_RAD", "JointTargets", "RobotStateSnapshot", "World"]
