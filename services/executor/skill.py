"""Skill execution (pure logic, no I/O): a skill request becomes a DMP plan, then joint commands.

Pipeline of :func:`plan_skill` (paper 3.2.4, docs/algorithms.md sections 5-6):

1. Check the exemplar: (T, 8) tool pose + gripper in the torso frame at times (T,) s, at least
   ``min_exemplar_samples``, finite, strictly increasing times.
2. Fit a pose DMP on it (:func:`services.executor.dmp.fit_pose_dmp`).
3. Goal: the exemplar's last sample, moved with the segment's frame object (full 6-DOF,
   :func:`services.executor.dmp.shift_goal_pose`): the demonstrated goal relative to the
   object's pose at the start of the demonstration, mapped through its pose now. The torso
   frame leaves it unchanged; a request without a frame (None) is run unchanged or refused
   (``safety.unframed_goal``). Refused when the goal equals the start (nothing to do).
4. Plan from the robot's current tool pose and gripper opening (at rest) to that goal, at the
   DMP's 0.1 s until every dimension is within its threshold. A plan that never converges is
   refused.
5. Joint path: IK for each plan sample, seeded by the previous solution; sample 0 is the
   measured arm configuration itself. Misses (no solution within the acceptance tolerances)
   are filled by joint-space interpolation between the neighbouring hits; refused when the
   final goal misses, when too many samples miss or a gap is too long, or when a joint jumps
   between two samples (an IK branch flip). Continuous joints are unwrapped along the path.
   A plan that strays far from the demonstrated region is refused (``max_plan_excursion_m``).
6. Interpolation to the control period with a clamped cubic spline (zero velocity at both
   ends), uniformly slowed down so that no joint exceeds ``max_joint_speed_rad_s``; the
   gripper opening of the plan, less ``gripper_squeeze_m`` (a demonstrated grasp is the
   object's width: commanding it exactly would grip with no force), is interpolated on the
   same time base.

:class:`SkillRunner` then plays the result, one :class:`JointCommand` per robot state (stamped
for the next tick), reports progress and completion as :class:`ExecutorStatus`, and on a stop
event holds the arm at its measured position on the very next tick.
Every refusal is a :class:`SkillRefused` whose message is the reason; nothing is commanded.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from robot.errors import KinematicsError
from robot.kinematics import IkOptions, Pr2Kinematics
from robot.model import ARM_JOINTS, CONTINUOUS_ARM_JOINTS, GRIPPER_OPENING_MAX_M
from robot.transforms import quaternion_angles_rad, wrap_near
from schemas.conversions import matrix_from_pose
from schemas.messages import TORSO_FRAME, Arm, DmpPlan, ExecutorStatus, JointCommand, RobotState, SkillRequest, TeleopEvent
from services.executor.dmp import DmpError, fit_pose_dmp, shift_goal_pose
from services.executor.skill_config import SkillConfig, SkillIkConfig, SkillSafetyConfig

log = logging.getLogger(__name__)

POSE_WIDTH = 8
ARM_DOF = 7


class SkillError(Exception):
    """Base of every error of skill execution."""


class SkillRefused(SkillError):
    """A skill request that will not be run; the message is the reason (sent as the status detail)."""


class SkillAlreadyDone(SkillError):
    """The skill's (frame-shifted) goal is where the arm already is: done without moving."""


# --------------------------------------------------------------------------- inputs


def _in_arm_order(state: RobotState, values: list[float], arm: Arm) -> np.ndarray | None:
    """(7,) the entries of ``values`` (in ``state.joint_names`` order) for ``arm``'s joints in
    kinematic order; None when the state lacks one of them."""
    index = {name: i for i, name in enumerate(state.joint_names)}
    if any(name not in index for name in ARM_JOINTS[arm]):
        return None
    return np.array([values[index[name]] for name in ARM_JOINTS[arm]], dtype=float)


def arm_joint_efforts(state: RobotState, arm: Arm) -> np.ndarray | None:
    """(7,) measured drive efforts (Nm) of ``arm`` in kinematic order; None when the state has none."""
    efforts = state.joint_efforts_nm
    tau = None if efforts is None or len(efforts) != len(state.joint_names) else _in_arm_order(state, efforts, arm)
    return tau if tau is not None and np.all(np.isfinite(tau)) else None


def arm_joint_positions(state: RobotState, arm: Arm) -> np.ndarray:
    """(7,) measured angles (rad) of ``arm`` in kinematic order, from a robot state."""
    q = _in_arm_order(state, state.joint_positions_rad, arm)
    if q is None:
        missing = [name for name in ARM_JOINTS[arm] if name not in state.joint_names]
        raise SkillRefused(f"robot state has no {', '.join(missing)}")
    if not np.all(np.isfinite(q)):
        raise SkillRefused(f"measured {arm} arm joints are not finite")
    return q


def arm_pose_sample(state: RobotState, arm: Arm) -> np.ndarray:
    """(8,) the arm's measured tool pose (position m, quaternion xyzw) and gripper opening (m)."""
    arm_state = state.left if arm == "left" else state.right
    sample = np.array([*arm_state.torso_from_tool.as_list(), arm_state.gripper_opening_m], dtype=float)
    if not np.all(np.isfinite(sample)):
        raise SkillRefused(f"measured {arm} tool pose is not finite")
    norm = float(np.linalg.norm(sample[3:7]))
    if not 0.9 < norm < 1.1:
        raise SkillRefused(f"measured {arm} tool quaternion has norm {norm:.3f}")
    sample[3:7] /= norm
    return sample


def exemplar_arrays(request: SkillRequest, safety: SkillSafetyConfig) -> tuple[np.ndarray, np.ndarray]:
    """The request's exemplar as times (T,) s from 0 and samples (T, 8), validated."""
    times_s = np.asarray(request.times_s, dtype=float)
    n = times_s.shape[0]
    if n < safety.min_exemplar_samples:
        raise SkillRefused(f"exemplar has {n} samples; a skill needs at least {safety.min_exemplar_samples}")
    try:
        samples = np.asarray(request.trajectory, dtype=float)
    except ValueError:
        raise SkillRefused("exemplar trajectory rows have different lengths") from None
    if samples.shape != (n, POSE_WIDTH):
        raise SkillRefused(f"exemplar trajectory must be ({n}, {POSE_WIDTH}) to match its times, got {samples.shape}")
    if not (np.all(np.isfinite(times_s)) and np.all(np.isfinite(samples))):
        raise SkillRefused("exemplar contains NaN or infinity")
    if np.any(np.diff(times_s) <= 0.0):
        raise SkillRefused("exemplar times are not strictly increasing")
    return times_s - times_s[0], samples


def skill_goal(request: SkillRequest, demo_goal: np.ndarray, safety: SkillSafetyConfig) -> np.ndarray:
    """(8,) the demonstrated goal moved with the request's frame (see the module docstring)."""
    frame = request.frame
    if frame is None:
        if safety.unframed_goal == "refuse":
            raise SkillRefused("the segment has no coordinate frame; its goal cannot be generalised")
        return demo_goal.copy()
    if frame == TORSO_FRAME:
        return demo_goal.copy()
    if request.frame_pose_at_demo_start is None:
        raise SkillRefused(f"frame {frame!r} without its pose at the start of the demonstration")
    if request.frame_pose_now is None:
        raise SkillRefused(f"frame {frame!r} has no current pose (never seen by perception)")
    try:
        return shift_goal_pose(
            demo_goal,
            torso_from_object_demo=matrix_from_pose(request.frame_pose_at_demo_start),
            torso_from_object_now=matrix_from_pose(request.frame_pose_now),
        )
    except (DmpError, ValueError) as exc:
        raise SkillRefused(f"frame {frame!r}: {exc}") from None


def check_plan_excursion(
    positions_m: np.ndarray, exemplar_m: np.ndarray, *, start_m: np.ndarray, goal_m: np.ndarray, safety: SkillSafetyConfig
) -> None:
    """Refuse a plan (K, 3) that leaves the box spanned by start (3,), goal (3,) and the exemplar
    (T, 3) translated to begin at the start and to end at the goal, by more than
    ``max_plan_excursion_m`` on some axis."""
    points = np.vstack([start_m, goal_m, exemplar_m - exemplar_m[0] + start_m, exemplar_m - exemplar_m[-1] + goal_m])
    lower, upper = points.min(axis=0), points.max(axis=0)
    excess = np.maximum(lower - positions_m, positions_m - upper).max(initial=0.0)
    if excess > safety.max_plan_excursion_m:
        raise SkillRefused(
            f"DMP plan leaves the demonstrated region by {excess * 100:.1f} cm (limit {safety.max_plan_excursion_m * 100:.0f} cm)"
        )


# --------------------------------------------------------------------------- joint path


def solve_joint_path(
    kinematics: Pr2Kinematics, arm: Arm, poses: np.ndarray, *, start_rad: np.ndarray, ik: SkillIkConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IK along a Cartesian plan.

    poses (K, 8) tool pose + gripper (gripper ignored); start_rad (7,) is taken as sample 0's
    solution (the plan starts at the measured pose). Each later sample is seeded by the last hit.
    Returns joints (K, 7) rad (best attempt where missed), hit (K,) bool, position errors (K,) m.
    """
    options = IkOptions(
        position_tolerance_m=ik.position_tolerance_m,
        orientation_tolerance_rad=ik.orientation_tolerance_rad,
        max_iterations=ik.max_iterations,
    )
    k_total = poses.shape[0]
    joints = np.empty((k_total, ARM_DOF))
    hit = np.zeros(k_total, dtype=bool)
    errors = np.zeros(k_total)
    joints[0], hit[0] = start_rad, True
    seed = start_rad
    target = np.eye(4)
    for k in range(1, k_total):
        target[:3, :3] = Rotation.from_quat(poses[k, 3:7]).as_matrix()
        target[:3, 3] = poses[k, :3]
        result = kinematics.solve_ik(arm, target, seed_rad=seed, options=options)
        joints[k] = result.joint_positions_rad
        errors[k] = result.position_error_m
        hit[k] = result.success or (
            result.position_error_m <= ik.accept_position_error_m and result.orientation_error_rad <= ik.accept_orientation_error_rad
        )
        if hit[k]:
            seed = result.joint_positions_rad
    return joints, hit, errors


def fill_ik_gaps(joints: np.ndarray, hit: np.ndarray, safety: SkillSafetyConfig) -> np.ndarray:
    """(K, 7) joints with every miss replaced by linear joint-space interpolation between the hits
    around it (by sample index, i.e. time). Refused when the goal (last sample) misses, more than
    ``max_ik_miss_fraction`` of the samples miss, or a run of misses exceeds
    ``max_consecutive_ik_misses``."""
    k_total = joints.shape[0]
    if not hit[-1]:
        raise SkillRefused("goal unreachable: no IK solution for the final pose")
    misses = int(np.count_nonzero(~hit))
    if misses > safety.max_ik_miss_fraction * k_total:
        raise SkillRefused(f"IK failed on {misses} of {k_total} plan samples (more than {safety.max_ik_miss_fraction:.0%})")
    longest, run = 0, 0
    for h in hit:
        run = 0 if h else run + 1
        longest = max(longest, run)
    if longest > safety.max_consecutive_ik_misses:
        raise SkillRefused(f"IK failed on {longest} consecutive plan samples (at most {safety.max_consecutive_ik_misses} are bridged)")
    if misses == 0:
        return joints.copy()
    good = np.flatnonzero(hit)
    index = np.arange(k_total)
    out = joints.copy()
    for j in range(ARM_DOF):
        out[~hit, j] = np.interp(index[~hit], good, joints[good, j])
    return out


def unwrap_path(joints: np.ndarray, continuous_mask: np.ndarray) -> np.ndarray:
    """(K, 7) joints with each continuous joint shifted by multiples of 2 pi to within pi of
    the previous sample (sample 0, the measured configuration, is kept as is)."""
    out = joints.copy()
    c = np.asarray(continuous_mask, dtype=bool)
    for k in range(1, out.shape[0]):
        out[k, c] = wrap_near(out[k, c], out[k - 1, c])
    return out


def check_joint_steps(joints: np.ndarray, safety: SkillSafetyConfig, tool_turn_rad: np.ndarray | None = None) -> None:
    """Refuse a path in which some joint moves more than ``max_plan_joint_step_rad`` between two
    consecutive plan samples (a jump to another IK branch, not a motion). ``tool_turn_rad``
    (K-1,): how far the planned tool turns between the samples; the wrist roll, which turns the
    tool about its own axis, may step that far (plus 0.1 rad): a fast screwing turn is a motion."""
    if joints.shape[0] < 2:
        return
    steps = np.abs(np.diff(joints, axis=0))
    allowed = np.full(steps.shape, safety.max_plan_joint_step_rad)
    if tool_turn_rad is not None:
        allowed[:, 6] = np.maximum(allowed[:, 6], np.asarray(tool_turn_rad, dtype=float) + 0.1)
    excess = steps - allowed
    if float(excess.max()) > 0.0:
        k, j = np.unravel_index(int(np.argmax(excess)), steps.shape)
        worst = float(steps[k, j])
        raise SkillRefused(
            f"joint {j} would jump {worst:.2f} rad between plan samples {k} and {k + 1} "
            f"(limit {float(allowed[k, j]):.2f} rad): the IK changed branch"
        )


@dataclass(frozen=True)
class TickTrajectory:
    """Commands at the control period: positions_rad (N, 7), gripper_m (N,); sample 0 is the start.

    time_scale >= 1 is how much the plan was slowed down to respect the joint speed limit;
    peak_speed_rad_s the largest joint speed of the result.
    """

    positions_rad: np.ndarray
    gripper_m: np.ndarray
    time_scale: float
    peak_speed_rad_s: float


def interpolate_to_ticks(
    times_s: np.ndarray,
    joints: np.ndarray,
    gripper_m: np.ndarray,
    *,
    period_s: float,
    max_speed_rad_s: float | np.ndarray,
    lower_rad: np.ndarray,
    upper_rad: np.ndarray,
) -> TickTrajectory:
    """Clamped cubic spline through the plan's joints (K, 7) at times (K,) s, sampled every
    ``period_s``, slowed down uniformly so no joint exceeds ``max_speed_rad_s`` (one limit, or
    (7,) per joint); gripper (K,)
    on the same time base (clipped to the gripper's range); joints clipped to their limits."""
    spline = CubicSpline(times_s, joints, axis=0, bc_type="clamped")
    # The spline's speed peaks between knots; sample it finely to find the peak.
    dense = np.linspace(times_s[0], times_s[-1], max(200, 20 * times_s.shape[0]))
    peak = float(np.max(np.abs(spline(dense, 1)) / max_speed_rad_s)) if times_s.shape[0] > 1 else 0.0  # of the limit
    scale = max(1.0, peak * 1.02)
    if scale > 1.0:
        spline = CubicSpline(times_s * scale, joints, axis=0, bc_type="clamped")
    end_s = float(times_s[-1] * scale)
    n_ticks = int(np.floor(end_s / period_s + 1e-9)) + 1
    ticks_s = np.arange(n_ticks) * period_s
    if ticks_s[-1] < end_s - 1e-9:
        ticks_s = np.append(ticks_s, end_s)
    positions = np.clip(spline(ticks_s), lower_rad, upper_rad)
    positions[0], positions[-1] = joints[0], np.clip(joints[-1], lower_rad, upper_rad)
    grip_spline = CubicSpline(times_s * scale, gripper_m, bc_type="clamped")
    gripper = np.clip(grip_spline(ticks_s), 0.0, GRIPPER_OPENING_MAX_M)
    steps = np.abs(np.diff(positions, axis=0)) / period_s if positions.shape[0] > 1 else np.zeros((1, ARM_DOF))
    return TickTrajectory(positions_rad=positions, gripper_m=gripper, time_scale=scale, peak_speed_rad_s=float(steps.max()))


# --------------------------------------------------------------------------- planning


@dataclass(frozen=True)
class SkillPlan:
    """Everything a skill run needs, decided once when the request arrives.

    dmp_times_s (K,) and dmp_poses (K, 8): the Cartesian DMP plan (torso frame) from the
    measured start to ``goal_pose`` (8,); knot_joints_rad (K, 7): its IK (gaps filled);
    commands: the tick trajectory at ``period_ns`` (its sample 0 is the measured start).
    """

    request_id: str
    arm: Arm
    joint_names: tuple[str, ...]
    dmp_times_s: np.ndarray
    dmp_poses: np.ndarray
    converged: bool
    goal_pose: np.ndarray
    knot_joints_rad: np.ndarray
    ik_misses: int
    period_ns: int
    commands: TickTrajectory
    #: (N, 3) the tool position (torso frame) each tick's command puts the arm at, for the guarded
    #: move (``config.contact_stop``); None when it is off
    tool_positions_m: np.ndarray | None = None
    #: (N, 3, 7) the tool force (torso frame, N) the arm's joint efforts exert, at each tick's
    #: command (the force rows of pinv(J^T)); None unless the guard watches the force
    tool_force_from_efforts: np.ndarray | None = None

    @property
    def n_ticks(self) -> int:
        return int(self.commands.positions_rad.shape[0])

    @property
    def duration_s(self) -> float:
        return (self.n_ticks - 1) * self.period_ns * 1e-9

    def dmp_plan_message(self, stamp_ns: int) -> DmpPlan:
        """The plan as published: its sample spacing includes the slow-down for the speed limit."""
        dt_s = float(self.dmp_times_s[1] - self.dmp_times_s[0]) if self.dmp_times_s.shape[0] > 1 else 0.1
        return DmpPlan(
            stamp_ns=stamp_ns,
            request_id=self.request_id,
            arm=self.arm,
            dt_s=dt_s * self.commands.time_scale,
            trajectory=self.dmp_poses.tolist(),
            converged=self.converged,
        )


def plan_skill(
    request: SkillRequest,
    state: RobotState,
    *,
    kinematics: Pr2Kinematics,
    config: SkillConfig,
    control_period_ns: int | None = None,
) -> SkillPlan:
    """Turn a request into a :class:`SkillPlan` from the measured ``state``; :class:`SkillRefused`
    (with the reason) when it must not run. See the module docstring for the steps."""
    safety = config.safety
    times_s, exemplar = exemplar_arrays(request, safety)
    start_rad = arm_joint_positions(state, request.arm)
    start_pose = arm_pose_sample(state, request.arm)
    if np.dot(start_pose[3:7], exemplar[0, 3:7]) < 0.0:
        start_pose[3:7] *= -1.0  # same rotation, the exemplar's hemisphere
    try:
        model = fit_pose_dmp(times_s, exemplar, config.dmp)
    except DmpError as exc:
        raise SkillRefused(f"cannot fit a DMP on the exemplar: {exc}") from None
    goal = skill_goal(request, model.demo_goal, safety)
    if (
        np.linalg.norm(goal[:3] - start_pose[:3]) < safety.same_pose_position_m
        and quaternion_angles_rad(goal[3:7], start_pose[3:7]) < safety.same_pose_rotation_rad
        and abs(goal[7] - start_pose[7]) < safety.same_pose_gripper_m
    ):
        raise SkillAlreadyDone("the goal equals the current pose: nothing to do")
    try:
        dmp_plan = model.plan(start=start_pose, goal=goal)
    except DmpError as exc:
        raise SkillRefused(f"DMP plan failed: {exc}") from None
    poses = np.asarray(dmp_plan.poses, dtype=float)
    if not np.all(np.isfinite(poses)):
        raise SkillRefused("DMP plan is not finite")
    if not dmp_plan.converged:
        raise SkillRefused(f"DMP plan did not reach its goal within {poses.shape[0]} samples")
    if poses.shape[0] < 2:
        raise SkillRefused("DMP plan has a single sample")
    check_plan_excursion(poses[:, :3], exemplar[:, :3], start_m=start_pose[:3], goal_m=goal[:3], safety=safety)
    try:
        joints, hit, errors = solve_joint_path(kinematics, request.arm, poses, start_rad=start_rad, ik=config.ik)
    except KinematicsError as exc:
        raise SkillRefused(f"IK: {exc}") from None
    if not hit[-1]:
        raise SkillRefused(f"goal unreachable: the closest IK solution is {errors[-1] * 1e3:.1f} mm off")
    arm_kin = kinematics[request.arm]
    joints = unwrap_path(fill_ik_gaps(joints, hit, safety), arm_kin.continuous_mask)
    rotations = Rotation.from_quat(poses[:, 3:7])
    check_joint_steps(joints, safety, tool_turn_rad=(rotations[:-1].inv() * rotations[1:]).magnitude())
    period_ns = control_period_ns or config.control_period_ns
    ticks = interpolate_to_ticks(
        np.asarray(dmp_plan.times_s, dtype=float),
        joints,
        np.maximum(poses[:, 7] - config.gripper_squeeze_m, 0.0),
        period_s=period_ns * 1e-9,
        max_speed_rad_s=safety.joint_speed_limits_rad_s(),
        lower_rad=arm_kin.lower_rad,
        upper_rad=arm_kin.upper_rad,
    )
    if not (np.all(np.isfinite(ticks.positions_rad)) and np.all(np.isfinite(ticks.gripper_m))):
        raise SkillRefused("interpolated joint trajectory is not finite")
    misses = int(np.count_nonzero(~hit))
    tool_positions = force_maps = None
    if config.contact_stop.enabled:
        tool_positions = np.array([arm_kin.torso_from_tool(q)[:3, 3] for q in ticks.positions_rad])
        if config.contact_stop.force_n is not None:
            force_maps = np.array([np.linalg.pinv(arm_kin.jacobian(q).T)[:3] for q in ticks.positions_rad])
    log.info(
        "skill %s (%s arm, frame %s): %d plan samples, %d IK misses, %.2f s at %.2fx slow-down, peak %.2f rad/s",
        request.request_id, request.arm, request.frame, poses.shape[0], misses,
        (ticks.positions_rad.shape[0] - 1) * period_ns * 1e-9, ticks.time_scale, ticks.peak_speed_rad_s,
    )  # fmt: skip
    return SkillPlan(
        request_id=request.request_id,
        arm=request.arm,
        joint_names=ARM_JOINTS[request.arm],
        dmp_times_s=np.asarray(dmp_plan.times_s, dtype=float),
        dmp_poses=poses,
        converged=bool(dmp_plan.converged),
        goal_pose=goal,
        knot_joints_rad=joints,
        ik_misses=misses,
        period_ns=period_ns,
        commands=ticks,
        tool_positions_m=tool_positions,
        tool_force_from_efforts=force_maps,
    )


# --------------------------------------------------------------------------- running

RunnerPhase = Literal["executing", "settling", "done", "stopped"]


@dataclass(frozen=True)
class SkillTick:
    """What one robot state produces: at most one command and at most one status."""

    command: JointCommand | None = None
    status: ExecutorStatus | None = None


@dataclass
class SkillRunner:
    """Plays a :class:`SkillPlan`: feed it every robot state (one per control tick) in bus order.

    Tick i after the start commands trajectory sample i (stamped for the next tick); after the
    last sample it holds it until the arm has settled (or ``settle_timeout_s``), then reports
    ``done``. A stop event makes the next tick command the measured joints (source 'hold') and
    ends the run. With ``config.contact_stop`` enabled, an arm that is blocked (its tool stalled
    and short of where the applied command puts it, see :class:`ContactStopConfig`) is held
    where it is on the next tick and the run ends ``done`` ("stopped at contact").
    ``max_tracking_error_rad`` is the largest |measured - commanded| over the
    arm's joints at the end of the tick each command was applied in (state stamped one period
    after the command).
    """

    plan: SkillPlan
    config: SkillConfig = field(default_factory=SkillConfig)
    phase: RunnerPhase = "executing"
    max_tracking_error_rad: float = 0.0
    _next: int = 1
    _ticks: int = 0
    _settle_ticks: int = 0
    _hold_pending: bool = False
    #: stamp a command is for -> (its joints, the plan tick it commands)
    _sent: dict[int, tuple[np.ndarray, int]] = field(default_factory=dict)
    _last_rad: np.ndarray | None = None
    _last_gripper_m: float | None = None
    _last_tool_m: np.ndarray | None = None
    _last_tool_velocity_m_s: np.ndarray | None = None
    _start_tool_m: np.ndarray | None = None
    _force_armed: bool = False
    _stalled_ticks: int = 0
    _pushed_ticks: int = 0

    def _blocked(self, state: RobotState, applied_tick: int | None) -> str:
        """'' or, when the guarded move finds the arm blocked on this state (``applied_tick``:
        the plan tick of the command applied in the tick it ends), why."""
        guard = self.config.contact_stop
        if not guard.enabled or self.plan.tool_positions_m is None:
            return ""
        arm_state = state.left if self.plan.arm == "left" else state.right
        tool = np.asarray(arm_state.torso_from_tool.position.as_list(), dtype=float)
        previous, self._last_tool_m = self._last_tool_m, tool
        if self._start_tool_m is None:
            self._start_tool_m = tool
        self._force_armed = self._force_armed or float(np.linalg.norm(tool - self._start_tool_m)) >= guard.force_after_m
        if applied_tick is None or previous is None:
            return ""
        period_s = self.plan.period_ns * 1e-9
        commanded = self.plan.tool_positions_m[applied_tick]
        lag_m = float(np.linalg.norm(commanded - tool))
        velocity = (tool - previous) / period_s
        previous_velocity, self._last_tool_velocity_m_s = self._last_tool_velocity_m_s, velocity
        speed_m_s = float(np.linalg.norm(velocity))
        self._stalled_ticks = self._stalled_ticks + 1 if lag_m > guard.lag_m and speed_m_s < guard.stalled_speed_m_s else 0
        if self._stalled_ticks >= guard.ticks:
            return f"stopped at contact: the tool stalled {lag_m * 1e3:.1f} mm short of its command at {self.progress:.0%} of the plan"
        push_n = self._push_n(state, applied_tick, tool, velocity, previous_velocity)
        self._pushed_ticks = self._pushed_ticks + 1 if push_n is not None and push_n > guard.force_n else 0
        if self._pushed_ticks >= guard.force_ticks:
            return f"stopped at contact: the arm pushed {push_n:.0f} N and the tool did not give, at {self.progress:.0%} of the plan"
        return ""

    def _push_n(self, state: RobotState, tick: int, tool: np.ndarray, velocity: np.ndarray, previous_velocity: np.ndarray | None) -> float | None:
        """How hard (N) the drives push the tool along its commanded motion while it does not
        speed up along it (None when that is not the case, or cannot be told)."""
        maps = self.plan.tool_force_from_efforts
        if self.config.contact_stop.force_n is None or maps is None or previous_velocity is None or not self._force_armed:
            return None
        efforts = arm_joint_efforts(state, self.plan.arm)
        if efforts is None:
            return None
        positions = self.plan.tool_positions_m
        motion = positions[tick] - positions[max(tick - 1, 0)]
        if np.linalg.norm(motion) < 1e-5:  # the command stands still (it has arrived): towards it
            motion = positions[tick] - tool
        norm = float(np.linalg.norm(motion))
        if norm < 1e-4:
            return None
        along = motion / norm
        accel_m_s2 = float((velocity - previous_velocity) @ along) / (self.plan.period_ns * 1e-9)
        push_n = float((maps[tick] @ efforts) @ along)
        return push_n if accel_m_s2 <= self.config.contact_stop.speeding_up_m_s2 else None

    def __post_init__(self) -> None:
        self._last_rad = self.plan.commands.positions_rad[0].copy()
        self._last_gripper_m = float(self.plan.commands.gripper_m[0])

    @property
    def request_id(self) -> str:
        return self.plan.request_id

    @property
    def finished(self) -> bool:
        """True once nothing more will be commanded (done, or stopped and held)."""
        return self.phase == "done" or (self.phase == "stopped" and not self._hold_pending)

    @property
    def progress(self) -> float:
        return min(1.0, (self._next - 1) / max(1, self.plan.n_ticks - 1))

    def _status(self, stamp_ns: int, state: str, detail: str = "", progress: float | None = None) -> ExecutorStatus:
        return ExecutorStatus(
            stamp_ns=stamp_ns,
            state=state,  # type: ignore[arg-type]
            request_id=self.plan.request_id,
            arm=self.plan.arm,
            progress=self.progress if progress is None else progress,
            detail=detail,
        )

    def start_status(self, stamp_ns: int) -> ExecutorStatus:
        """The 'executing' status sent when the run starts."""
        p = self.plan
        detail = f"{p.n_ticks - 1} ticks ({p.duration_s:.2f} s), {p.ik_misses} IK misses filled, slow-down {p.commands.time_scale:.2f}x"
        return self._status(stamp_ns, "executing", detail, progress=0.0)

    def _command(self, stamp_ns: int, positions_rad: np.ndarray, gripper_m: float, source: str) -> JointCommand:
        return JointCommand(
            stamp_ns=stamp_ns + self.plan.period_ns,
            joint_names=list(self.plan.joint_names),
            joint_positions_rad=[float(v) for v in positions_rad],
            left_gripper_opening_m=gripper_m if self.plan.arm == "left" else None,
            right_gripper_opening_m=gripper_m if self.plan.arm == "right" else None,
            source=source,  # type: ignore[arg-type]
        )

    def on_event(self, event: TeleopEvent) -> ExecutorStatus | None:
        """A stop halts the run on the next tick; other events do not concern a running skill."""
        if event.kind != "stop" or self.phase in ("done", "stopped"):
            return None
        self.phase = "stopped"
        self._hold_pending = True
        return self._status(event.stamp_ns, "stopped", "stop event: holding the measured position")

    def on_state(self, state: RobotState) -> SkillTick:
        """The command for the next tick and the status to report, if any."""
        if self.finished:
            return SkillTick()
        measured = arm_joint_positions(state, self.plan.arm)
        applied = self._sent.pop(state.stamp_ns - self.plan.period_ns, None)
        if applied is not None:
            self.max_tracking_error_rad = max(self.max_tracking_error_rad, joint_error_rad(measured, applied[0], self.plan.arm))
        for stamp in [s for s in self._sent if s < state.stamp_ns - self.plan.period_ns]:
            del self._sent[stamp]
        if self.phase == "stopped":
            self._hold_pending = False
            return SkillTick(command=self._command(state.stamp_ns, measured, float(self._last_gripper_m), "hold"))
        blocked = self._blocked(state, None if applied is None else applied[1])
        if blocked:
            self.phase = "done"
            log.info("skill %s: %s", self.plan.request_id, blocked)
            hold = self._command(state.stamp_ns, measured, float(self._last_gripper_m), "hold")
            return SkillTick(command=hold, status=self._status(state.stamp_ns, "done", blocked, progress=1.0))
        self._ticks += 1
        cmds = self.plan.commands
        if self.phase == "executing":
            target = cmds.positions_rad[self._next]
            # Last guard on the speed limit (the trajectory already respects it).
            max_step = self.config.safety.joint_speed_limits_rad_s() * self.plan.period_ns * 1e-9 * 1.05
            step = np.clip(target - self._last_rad, -max_step, max_step)
            if not np.allclose(step, target - self._last_rad):
                log.warning("skill %s: command step clipped to the joint speed limit", self.plan.request_id)
            self._last_rad = self._last_rad + step
            self._last_gripper_m = float(cmds.gripper_m[self._next])
            self._sent[state.stamp_ns + self.plan.period_ns] = (self._last_rad.copy(), self._next)
            self._next += 1
            if self._next >= self.plan.n_ticks:
                self.phase = "settling"
            status = None
            if self._ticks % self.config.progress_period_ticks == 0:
                status = self._status(state.stamp_ns, "executing")
            return SkillTick(command=self._command(state.stamp_ns, self._last_rad, self._last_gripper_m, "skill"), status=status)
        # settling: hold the final sample until the arm is there (or the timeout)
        error = joint_error_rad(measured, self._last_rad, self.plan.arm)
        waited_s = self._settle_ticks * self.plan.period_ns * 1e-9
        if error <= self.config.settle_tolerance_rad or waited_s >= self.config.settle_timeout_s:
            self.phase = "done"
            tool = _position_error_m(state, self.plan)
            settled = "settled" if error <= self.config.settle_tolerance_rad else f"not settled after {waited_s:.2f} s"
            detail = (
                f"{settled}: final joint error {error:.4f} rad, tool {tool * 1e3:.1f} mm from the goal, "
                f"max tracking error {self.max_tracking_error_rad:.4f} rad"
            )
            return SkillTick(status=self._status(state.stamp_ns, "done", detail, progress=1.0))
        self._settle_ticks += 1
        self._sent[state.stamp_ns + self.plan.period_ns] = (self._last_rad.copy(), self.plan.n_ticks - 1)
        return SkillTick(command=self._command(state.stamp_ns, self._last_rad, float(self._last_gripper_m), "skill"))


#: (7,) per arm: which of its joints (ARM_JOINTS order) are continuous rolls
_ROLL_JOINTS: dict[Arm, np.ndarray] = {arm: np.isin(ARM_JOINTS[arm], CONTINUOUS_ARM_JOINTS[arm]) for arm in ARM_JOINTS}


def joint_error_rad(measured_rad: np.ndarray, commanded_rad: np.ndarray, arm: Arm) -> float:
    """Largest |measured - commanded| (rad) over an arm's 7 joints, the continuous rolls compared
    modulo 2 pi: the simulator reports them wrapped while a screwing skill commands them turns
    on (a wrist 2 turns past its start read 4 pi off and waited out the settle time-out)."""
    diff = np.asarray(measured_rad, dtype=float) - np.asarray(commanded_rad, dtype=float)
    rolls = _ROLL_JOINTS[arm]
    diff[rolls] = wrap_near(diff[rolls])
    return float(np.max(np.abs(diff)))


def _position_error_m(state: RobotState, plan: SkillPlan) -> float:
    """Distance (m) of the measured tool position from the plan's goal."""
    arm_state = state.left if plan.arm == "left" else state.right
    return float(np.linalg.norm(np.asarray(arm_state.torso_from_tool.position.as_list()) - plan.goal_pose[:3]))
