"""Typed configuration of the simulated world. Every field has its unit and the reason it
exists; defaults are the values measured to work (docs/simulation.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

from sim.errors import WorldError


@dataclass(frozen=True)
class DriveGains:
    """A PD joint drive in force mode: torque = stiffness * (target - q) - damping * qdot."""

    stiffness: float
    damping: float

    def scaled(self, stiffness_scale: float) -> "DriveGains":
        """Stiffness times ``stiffness_scale``, damping times its square root: the same damping
        ratio (a joint's inertia unchanged), a softer or stiffer arm."""
        return DriveGains(self.stiffness * stiffness_scale, self.damping * stiffness_scale**0.5)


@dataclass(frozen=True)
class PhysicsConfig:
    """PhysX settings.

    timestep_s: one physics step. 1/240 .. 1/500 works; at 1/60 drives close slowly and
    penetration grows. 1/400 divides the 10 ms control period exactly.
    solver_*_iterations: TGS iterations; 8 position iterations is the minimum that held a
    0.5 kg block, 20/4 is comfortable.
    friction: static = dynamic Coulomb coefficient on the robot and every object; >= 0.5 so
    friction grasps hold (0.1 dropped 0.5 kg).
    """

    timestep_s: float = 1.0 / 400.0
    solver_position_iterations: int = 20
    solver_velocity_iterations: int = 4
    friction: float = 0.8
    restitution: float = 0.0
    gravity_m_s2: float = 9.81
    contact_offset_m: float = 0.002
    rest_offset_m: float = 0.0


@dataclass(frozen=True)
class RobotConfig:
    """PR2 drives and the fixed parts of its posture.

    torso_lift_m: torso lift joint position, held fixed (the torso frame is the reference
    frame of every pose). head_pan_rad / head_tilt_rad: head posture that keeps the table in
    the camera's view. arm_gains: 1e4 / 200 plus gravity compensation gave 0.004 mm static
    tool error. gripper_gains: stiffness 1000, damping 5 with a squeeze offset of
    gripper_squeeze_rad (0.003 rad: about 3 Nm per finger, about 20 N per pad).
    gripper_open_rate_rad_s: how fast the coupled finger target may open.
    """

    torso_lift_m: float = 0.15
    head_pan_rad: float = 0.0
    head_tilt_rad: float = 0.9
    arm_gains: DriveGains = DriveGains(stiffness=1e4, damping=200.0)
    torso_gains: DriveGains = DriveGains(stiffness=1e6, damping=1e4)
    head_gains: DriveGains = DriveGains(stiffness=1e3, damping=50.0)
    gripper_gains: DriveGains = DriveGains(stiffness=1000.0, damping=5.0)
    gripper_squeeze_rad: float = 0.003
    gripper_open_rate_rad_s: float = 1.0


@dataclass(frozen=True)
class WorldConfig:
    """The whole world: physics, robot, and the control tick.

    control_period_s: one call of :meth:`sim.world.World.step`; must be a whole number of
    physics steps (the simulator publishes robot state and applies joint commands at this rate).
    """

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    control_period_s: float = 0.01

    @property
    def substeps(self) -> int:
        """Physics steps per control tick."""
        ratio = self.control_period_s / self.physics.timestep_s
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-6:
            raise WorldError(
                f"control_period_s {self.control_period_s} is not a whole number of physics "
                f"steps of {self.physics.timestep_s} s"
            )
        return n

    @property
    def control_period_ns(self) -> int:
        return int(round(self.control_period_s * 1e9))

    @property
    def timestep_ns(self) -> int:
        return int(round(self.physics.timestep_s * 1e9))
