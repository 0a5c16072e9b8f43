"""Settings of skill execution: a skill request -> DMP plan -> joint commands at the control rate.

Every threshold here is a safety or quality bound of :mod:`services.executor.skill`; each field
says its unit and what it protects against. Nothing here is task-specific.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from services.executor.dmp import DmpConfig, PoseDmpConfig


def skill_dmp(phase_convergence: float | None = None) -> PoseDmpConfig:
    """The pose DMP of a skill: the forcing term scaled by the goal offset (paper eq. 5).

    ``phase_convergence`` (None: the paper's 95 %, :class:`DmpConfig`): how far the phase has
    decayed at the demonstration's end. What is left of a new start's offset from the
    demonstrated one at that time is 1 minus it: a skill started 30 cm away from where its
    demonstrations started still has some 15 mm to go at 95 %, while its demonstrated descent is
    over (the assembly's insertion after a grasp turned 90 degrees landed its screw on the rim;
    docs/algorithms.md 8.10).

    Unscaled forcing (the DMP library's default) keeps the demonstration's absolute shape: with
    the goal moved 20-30 cm, a reach whose last part is a vertical descent starts descending
    before it is over the object and lands its fingers on it. Measured with a hand-built
    pick-place demonstration replayed in seed configurations on the SAPIEN PR2: unscaled 2 of 5
    (seeds 4-8), scaled 6 of 6 (seeds 1-6). Dimensions whose demonstrated displacement is below
    2 cm stay unscaled (a tiny displacement would scale the shape without bound), and so do
    dimensions that travel out and back (displacement below 90 % of the range of motion: a
    segment that returns home and then reaches, as a fast demonstration produces; scaling
    it by a new displacement 7x the demonstrated one bulged the plan 10-32 cm, seed-1
    experiment). The stretch is capped at 3x; ``max_plan_excursion_m`` refuses what
    scaling still blows up.
    """
    return PoseDmpConfig(
        dmp=DmpConfig(
            forcing_scaling="goal_offset",
            goal_offset_guard=0.02,
            goal_offset_min_range_fraction=0.9,
            goal_offset_max_ratio=3.0,
            **({} if phase_convergence is None else {"phase_convergence": phase_convergence}),
        )
    )


class SkillIkConfig(BaseModel):
    """Inverse kinematics of each plan sample (damped least squares, seeded by the previous one)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    position_tolerance_m: float = Field(default=5e-4, gt=0, description="a solve stops (converged) below this tool position error")
    orientation_tolerance_rad: float = Field(default=5e-3, gt=0, description="... and below this tool rotation error")
    max_iterations: int = Field(default=100, gt=0, description="DLS iterations per plan sample; the seed is the previous sample's solution")
    accept_position_error_m: float = Field(
        default=3e-3, gt=0, description="an unconverged solve closer than this still counts as a hit (near the workspace edge)"
    )
    accept_orientation_error_rad: float = Field(default=0.03, gt=0, description="... if its rotation error is also below this")


class SkillSafetyConfig(BaseModel):
    """When a skill is refused instead of run, and how fast it may move."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_exemplar_samples: int = Field(
        default=3, ge=3, description="fewest exemplar samples (10 Hz) accepted: fewer give no acceleration to fit the DMP on"
    )
    same_pose_position_m: float = Field(
        default=2e-3, gt=0, description="start and goal closer than this in position ..."
    )
    same_pose_rotation_rad: float = Field(default=0.02, gt=0, description="... and in rotation ...")
    same_pose_gripper_m: float = Field(
        default=2e-3, gt=0, description="... and in gripper opening count as the same pose: nothing to do, refused"
    )
    max_ik_miss_fraction: float = Field(
        default=0.25, ge=0, le=1, description="refuse when more than this fraction of plan samples has no IK solution"
    )
    max_consecutive_ik_misses: int = Field(
        default=5, ge=0, description="refuse when more consecutive plan samples than this (0.1 s each) miss: a gap too long to bridge"
    )
    max_plan_joint_step_rad: float = Field(
        default=0.5,
        gt=0,
        description="refuse when a joint moves more than this between two plan samples (an IK branch flip, not a motion)",
    )
    max_plan_excursion_m: float = Field(
        default=0.05,
        gt=0,
        description=(
            "refuse a Cartesian plan that leaves, by more than this, the box spanned by the start, the goal and the exemplar "
            "moved to start at the start and to end at the goal (a forcing term blown up by goal scaling)"
        ),
    )
    max_joint_speed_rad_s: float = Field(
        default=1.0, gt=0, description="every joint's commanded speed stays below this: the plan is slowed down uniformly to fit"
    )
    max_wrist_roll_speed_rad_s: float | None = Field(
        default=None, gt=0, le=3.6,
        description="the wrist roll's own limit (None: max_joint_speed_rad_s): the joint that only turns the gripper, as a screw's "
        "turn does (the PR2's URDF allows 3.6 rad/s); a screwing skill demonstrated at 2-4 rad/s is otherwise slowed 3-6 times",
    )

    def joint_speed_limits_rad_s(self) -> np.ndarray:
        """(7,) each arm joint's commanded speed limit, in kinematic order (the wrist roll last)."""
        limits = np.full(7, self.max_joint_speed_rad_s)
        if self.max_wrist_roll_speed_rad_s is not None:
            limits[6] = self.max_wrist_roll_speed_rad_s
        return limits
    unframed_goal: Literal["unchanged", "refuse"] = Field(
        default="unchanged",
        description=(
            "a request whose frame is None (no frame found for the segment): 'unchanged' runs it with the demonstrated goal "
            "(as the torso frame), 'refuse' refuses it"
        ),
    )


class ContactStopConfig(BaseModel):
    """A guarded move (docs/algorithms.md section 6): a skill whose arm is blocked stops pushing.

    Blocked: the measured tool has been more than ``lag_m`` from where the applied command puts
    it (forward kinematics) while moving slower than ``stalled_speed_m_s``, for ``ticks``
    consecutive control ticks. A moving arm that lags its command (a fast move) is not blocked;
    an arm pressed against the table, its command going on into it, is. With ``force_n`` set
    (and joint efforts in the robot state), also blocked when, for ``force_ticks`` consecutive
    ticks, the drives push the tool along its commanded motion harder than ``force_n`` (the
    efforts through the Jacobian at the command) while the tool does not speed up along it:
    a free arm pushed forward accelerates, so a push that does not is resisted. That stops a
    press at the touch, before a held object slides in the fingers (the stall above comes only
    once it has slid as far as it goes). The skill then holds
    the measured joints and ends ``done`` ("stopped at contact"), so the next decision is taken
    where the arm stopped; without it the command runs on into the obstacle and the drives push
    until the settle timeout (a held peg slides and tilts in the fingers)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = Field(default=False, description="off by default: the figures of pick-place and assembly were measured without it")
    lag_m: float = Field(default=0.005, gt=0, description="the measured tool this far from the commanded one ...")
    stalled_speed_m_s: float = Field(default=0.01, gt=0, description="... while it moves slower than this ...")
    ticks: int = Field(default=5, ge=1, description="... for this many consecutive control ticks: blocked")
    force_n: float | None = Field(
        default=None, gt=0, description="blocked too when the drives push the tool along its motion harder than this (N) ...",
    )
    force_ticks: int = Field(default=2, ge=1, description="... while it does not speed up along it, for this many ticks")
    speeding_up_m_s2: float = Field(default=1.0, gt=0, description="the tool speeds up when its acceleration along the motion is above this")
    force_after_m: float = Field(
        default=0.005, ge=0,
        description="the force guard watches once the tool has moved this far from where the skill started: a skill that "
        "starts in contact (a back-off from the table top) first has to leave it, and its first push is not a new touch",
    )


class SkillConfig(BaseModel):
    """Skill execution in the executor (DMP fit, plan, IK, interpolation, completion)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dmp: PoseDmpConfig = Field(default_factory=skill_dmp, description="the pose DMP fitted on each exemplar (see skill_dmp)")
    ik: SkillIkConfig = Field(default_factory=SkillIkConfig)
    safety: SkillSafetyConfig = Field(default_factory=SkillSafetyConfig)
    gripper_squeeze_m: float = Field(
        default=0.01,
        ge=0,
        description=(
            "gripper commands are this much below the plan's opening (not below 0): demonstrations record the measured pad "
            "gap, which while holding equals the object's width, and commanding exactly that grips with no force"
        ),
    )
    control_period_ns: int = Field(
        default=10_000_000, gt=0, description="command spacing until the sim clock says otherwise (10 ms ticks)"
    )
    settle_tolerance_rad: float = Field(
        default=0.02, gt=0, description="after the last command, the skill is done once every arm joint is this close to it"
    )
    settle_timeout_s: float = Field(
        default=2.0, ge=0, description="... or once this much sim time has passed holding it (reported as not settled)"
    )
    contact_stop: ContactStopConfig = Field(default_factory=ContactStopConfig, description="the guarded move (off by default)")
    progress_period_ticks: int = Field(
        default=10, gt=0, description="an 'executing' status with the progress fraction every this many ticks (10 Hz at 10 ms)"
    )
