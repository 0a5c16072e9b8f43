"""Executor settings."""

from __future__ import annotations

from pydantic import BaseModel, Field

from services.bus.config import BusConfig
from services.executor.skill_config import SkillConfig


class TeleopTrackingConfig(BaseModel):
    """How end-effector targets become joint commands."""

    max_joint_speed_rad_s: float = Field(
        default=3.0, gt=0, description="per-joint speed limit of the command ramp toward an IK solution (bounds jumps; teachers move slower)"
    )
    control_period_ns: int = Field(
        default=10_000_000, gt=0, description="fallback command spacing until the sim clock says otherwise"
    )
    ik_position_tolerance_m: float = Field(default=5e-4, gt=0, description="IK counts as solved below this tool position error")
    ik_orientation_tolerance_rad: float = Field(default=5e-3, gt=0, description="and below this orientation error")
    ik_max_iterations: int = Field(default=100, gt=0, description="DLS iterations per target (seeded by the last solution)")
    accept_position_error_m: float = Field(
        default=5e-3, gt=0, description="an unconverged IK result closer than this is still followed (near the workspace edge)"
    )
    lockstep_waits_for_demonstrator: bool = Field(
        default=True,
        description=(
            "lockstep only, between a demonstration's start and end events: answer the state of tick t only once a target "
            "stamped t or later has arrived (a scripted demonstrator answers every state), so the demonstration does not "
            "depend on how fast the demonstrator's process runs"
        ),
    )
    lockstep_demonstrator_patience: int = Field(
        default=20,
        ge=1,
        description="... but after this many re-announced clocks of one tick without its target, answer anyway and stop waiting until the next demonstration",
    )


class ExecutorConfig(BaseModel):
    bus: BusConfig = Field(default_factory=BusConfig)
    teleop: TeleopTrackingConfig = Field(default_factory=TeleopTrackingConfig)
    skill: SkillConfig = Field(default_factory=SkillConfig, description="DMP skill execution (plans, IK, safety limits)")
