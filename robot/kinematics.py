"""PR2 arm kinematics in the torso frame (pinocchio), shared by the simulator and the executor.

Every pose here is ``torso_from_<frame>``: a (4, 4) homogeneous transform from the frame to
``torso_lift_link``, metres. Arm configurations are (7,) joint angles in radians, in the
kinematic order of :data:`robot.model.ARM_JOINTS` (shoulder pan ... wrist roll); the two
continuous rolls (forearm, wrist) are plain angles here, not pinocchio's cos/sin pairs.

IK is damped least squares on the 7 joints of one arm, with joint limits enforced by
clamping every iteration, continuous joints kept within pi of the seed (so successive
solutions of a moving target do not jump by 2 pi) and a clear :class:`IkResult` instead of
an exception when a target is out of reach.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from robot.errors import KinematicsError
from robot.model import ARM_JOINTS, ARMS, TOOL_FRAMES, TORSO_LINK, Arm, load_pinocchio_model
from robot.transforms import wrap_near

logger = logging.getLogger(__name__)

ARM_DOF = 7

#: A seed from which DLS converges to top-down tool poses (approach axis x pointing down)
#: over the table. From a zero seed DLS gets stuck: elbow and wrist flex are limited to
#: <= 0, so a top-down pose needs the forearm roll near pi. The right arm's seed mirrors the
#: left one (roll -pi, not +pi: same angle, but DLS leaves it on the mirrored branch).
TOP_DOWN_SEED: dict[Arm, np.ndarray] = {
    "left": np.array([0.0, 0.4, 0.0, -1.6, np.pi, -1.2, 0.0]),
    "right": np.array([0.0, 0.4, 0.0, -1.6, -np.pi, -1.2, 0.0]),
}


@dataclass(frozen=True)
class IkOptions:
    """Tuning of :meth:`ArmKinematics.solve_ik`.

    position_tolerance_m / orientation_tolerance_rad: the solve stops (success) once both
    errors are below them. damping: DLS damping lambda (metres/radians scale).
    max_step_rad: largest joint step per iteration (norm), keeps the linearisation valid.
    """

    position_tolerance_m: float = 2e-4
    orientation_tolerance_rad: float = 2e-3
    max_iterations: int = 200
    damping: float = 1e-2
    max_step_rad: float = 0.25
    orientation_weight: float = 1.0


@dataclass(frozen=True)
class IkResult:
    """Outcome of one IK solve. ``joint_positions_rad`` (7,) is the best configuration found
    (within limits) even when ``success`` is False."""

    success: bool
    joint_positions_rad: np.ndarray
    position_error_m: float
    orientation_error_rad: float
    iterations: int
    message: str = ""


def _log3(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of a rotation matrix (3, 3)."""
    import pinocchio as pin

    return np.asarray(pin.log3(rotation))


@dataclass
class ArmKinematics:
    """FK, Jacobian and IK of one arm's tool frame in the torso frame (a reduced pinocchio
    model with only that arm's 7 joints free)."""

    arm: Arm
    _model: object = field(repr=False)
    _data: object = field(repr=False)
    _tool_id: int = field(repr=False)
    _torso_id: int = field(repr=False)
    _q_index: np.ndarray = field(repr=False)
    _continuous: np.ndarray = field(repr=False)
    lower_rad: np.ndarray = field(repr=False)
    upper_rad: np.ndarray = field(repr=False)

    @classmethod
    def build(cls, arm: Arm, full_model: object | None = None) -> "ArmKinematics":
        import pinocchio as pin

        if arm not in ARMS:
            raise KinematicsError(f"unknown arm '{arm}' (expected one of {ARMS})")
        full = full_model if full_model is not None else load_pinocchio_model()
        keep = set(ARM_JOINTS[arm])
        lock = [jid for jid in range(1, full.njoints) if full.names[jid] not in keep]
        model = pin.buildReducedModel(full, lock, pin.neutral(full))
        q_index, continuous, lower, upper = [], [], [], []
        for name in ARM_JOINTS[arm]:
            joint = model.joints[model.getJointId(name)]
            q_index.append(joint.idx_q)
            is_cont = joint.nq == 2
            continuous.append(is_cont)
            lower.append(-np.inf if is_cont else model.lowerPositionLimit[joint.idx_q])
            upper.append(np.inf if is_cont else model.upperPositionLimit[joint.idx_q])
        return cls(
            arm=arm,
            _model=model,
            _data=model.createData(),
            _tool_id=model.getFrameId(TOOL_FRAMES[arm]),
            _torso_id=model.getFrameId(TORSO_LINK),
            _q_index=np.asarray(q_index, dtype=int),
            _continuous=np.asarray(continuous, dtype=bool),
            lower_rad=np.asarray(lower, dtype=float),
            upper_rad=np.asarray(upper, dtype=float),
        )

    # ------------------------------------------------------------------ basics

    @property
    def continuous_mask(self) -> np.ndarray:
        """(7,) True for the continuous (unlimited) joints."""
        return self._continuous.copy()

    def _check_q(self, joint_positions_rad: np.ndarray) -> np.ndarray:
        q = np.asarray(joint_positions_rad, dtype=float)
        if q.shape != (ARM_DOF,):
            raise KinematicsError(f"expected ({ARM_DOF},) arm joint angles, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise KinematicsError("arm joint angles contain NaN or inf")
        return q

    def _pin_q(self, angles: np.ndarray) -> np.ndarray:
        q = np.zeros(self._model.nq)
        cont = self._continuous
        q[self._q_index[~cont]] = angles[~cont]
        q[self._q_index[cont]] = np.cos(angles[cont])
        q[self._q_index[cont] + 1] = np.sin(angles[cont])
        return q

    def _forward(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool position (3,) and rotation (3, 3) in the torso frame; updates frame placements."""
        import pinocchio as pin

        pin.framesForwardKinematics(self._model, self._data, self._pin_q(angles))
        torso = self._data.oMf[self._torso_id]
        tool = self._data.oMf[self._tool_id]
        rotation = torso.rotation.T @ tool.rotation
        position = torso.rotation.T @ (tool.translation - torso.translation)
        return position, rotation

    def torso_from_tool(self, joint_positions_rad: np.ndarray) -> np.ndarray:
        """(4, 4) tool pose in the torso frame at arm configuration (7,)."""
        position, rotation = self._forward(self._check_q(joint_positions_rad))
        out = np.eye(4)
        out[:3, :3] = rotation
        out[:3, 3] = position
        return out

    def jacobian(self, joint_positions_rad: np.ndarray) -> np.ndarray:
        """(6, 7) tool Jacobian [linear; angular] expressed in the torso frame."""
        angles = self._check_q(joint_positions_rad)
        self._forward(angles)
        return self._jacobian_at_current()

    def _jacobian_at_current(self) -> np.ndarray:
        import pinocchio as pin

        pin.computeJointJacobians(self._model, self._data)
        jac = pin.getFrameJacobian(
            self._model, self._data, self._tool_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        r_torso = self._data.oMf[self._torso_id].rotation
        out = np.empty((6, ARM_DOF))
        out[:3] = r_torso.T @ jac[:3]
        out[3:] = r_torso.T @ jac[3:]
        return out

    def clamp(self, joint_positions_rad: np.ndarray) -> np.ndarray:
        """(7,) angles clipped to the joint limits (continuous joints untouched)."""
        return np.clip(np.asarray(joint_positions_rad, dtype=float), self.lower_rad, self.upper_rad)

    def unwrap_near(self, joint_positions_rad: np.ndarray, reference_rad: np.ndarray) -> np.ndarray:
        """Shift each continuous joint by multiples of 2 pi to lie within pi of ``reference_rad``."""
        q = np.asarray(joint_positions_rad, dtype=float).copy()
        ref = np.asarray(reference_rad, dtype=float)
        c = self._continuous
        q[c] = wrap_near(q[c], ref[c])
        return q

    # ------------------------------------------------------------------ IK

    def solve_ik(
        self,
        torso_from_target: np.ndarray,
        *,
        seed_rad: np.ndarray,
        options: IkOptions = IkOptions(),
    ) -> IkResult:
        """Joint angles (7,) that put the tool frame at ``torso_from_target`` (4, 4).

        Starts at ``seed_rad`` (7,) (pass the previous solution when tracking a moving target;
        :data:`TOP_DOWN_SEED` for a first top-down pose). Never raises for an unreachable
        target: ``success`` is False and the closest configuration found is returned.
        """
        target = np.asarray(torso_from_target, dtype=float)
        if target.shape != (4, 4) or not np.all(np.isfinite(target)):
            raise KinematicsError(f"target must be a finite (4, 4) transform, got shape {target.shape}")
        seed = self._check_q(seed_rad)
        target_p = target[:3, 3]
        target_r = target[:3, :3]
        q = self.clamp(seed)
        weight = np.array([1.0, 1.0, 1.0] + [options.orientation_weight] * 3)
        lam2 = options.damping**2
        best_q, best_cost, best = q.copy(), np.inf, (np.inf, np.inf)
        iterations = 0
        for iterations in range(1, options.max_iterations + 1):
            position, rotation = self._forward(q)
            err_p = target_p - position
            err_r = _log3(target_r @ rotation.T)  # torso-frame rotation error
            pos_err, rot_err = float(np.linalg.norm(err_p)), float(np.linalg.norm(err_r))
            cost = pos_err + 0.1 * rot_err
            if cost < best_cost:
                best_q, best_cost, best = q.copy(), cost, (pos_err, rot_err)
            if pos_err <= options.position_tolerance_m and rot_err <= options.orientation_tolerance_rad:
                break
            jac = self._jacobian_at_current() * weight[:, None]
            err = np.concatenate([err_p, err_r]) * weight
            step = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), err)
            norm = float(np.linalg.norm(step))
            if norm > options.max_step_rad:
                step *= options.max_step_rad / norm
            q = self.clamp(q + step)
        else:
            iterations = options.max_iterations
        q_out = self.unwrap_near(best_q, seed)
        pos_err, rot_err = best
        success = pos_err <= options.position_tolerance_m and rot_err <= options.orientation_tolerance_rad
        message = "" if success else (
            f"target not reached: position error {pos_err * 1e3:.1f} mm, "
            f"orientation error {np.degrees(rot_err):.1f} deg after {iterations} iterations"
        )
        return IkResult(
            success=success,
            joint_positions_rad=q_out,
            position_error_m=pos_err,
            orientation_error_rad=rot_err,
            iterations=iterations,
            message=message,
        )


class Pr2Kinematics:
    """Both arms' kinematics, built from one pinocchio model of the prepared PR2 URDF."""

    def __init__(self) -> None:
        full = load_pinocchio_model()
        self.arms: dict[Arm, ArmKinematics] = {arm: ArmKinematics.build(arm, full) for arm in ARMS}

    def __getitem__(self, arm: Arm) -> ArmKinematics:
        try:
            return self.arms[arm]
        except KeyError:
            raise KinematicsError(f"unknown arm '{arm}' (expected one of {ARMS})") from None

    def torso_from_tool(self, arm: Arm, joint_positions_rad: np.ndarray) -> np.ndarray:
        """(4, 4) tool pose of ``arm`` in the torso frame."""
        return self[arm].torso_from_tool(joint_positions_rad)

    def solve_ik(
        self,
        arm: Arm,
        torso_from_target: np.ndarray,
        *,
        seed_rad: np.ndarray,
        options: IkOptions = IkOptions(),
    ) -> IkResult:
        """See :meth:`ArmKinematics.solve_ik`."""
        return self[arm].solve_ik(torso_from_target, seed_rad=seed_rad, options=options)
