"""The 8-D skill DMP: position (3) + quaternion xyzw (4) + gripper opening (1).

The parts share one time base and one canonical system (tau = the demonstration's
duration); a plan runs until every part is within its threshold of its goal. The
orientation is either a DMP on SO(3) (`quaternion`) or, as in the authors' client, four
independent scalar DMPs on the quaternion's components renormalised afterwards
(`reference`), kept so the two can be measured side by side.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ._checks import check_samples, check_times, check_unit_quaternions, check_vector
from .config import PlanConfig, PoseDmpConfig
from .discrete import DmpModel, fit_dmp
from .errors import GoalError
from .planning import plan_until_converged
from .quaternion import QUATERNION_NORM_TOLERANCE, QuaternionDmpModel, fit_quaternion_dmp, make_continuous

logger = logging.getLogger(__name__)

#: column layout of a pose sample
POSITION = slice(0, 3)
QUATERNION = slice(3, 7)
GRIPPER = slice(7, 8)
POSE_WIDTH = 8


@dataclass(frozen=True)
class PosePlan:
    """times_s (T,) from 0; poses (T, 8) = position m, quaternion xyzw, gripper m."""

    times_s: np.ndarray
    poses: np.ndarray
    converged: bool


@dataclass(frozen=True)
class PoseDmpModel:
    """Fitted parts of a pose DMP; `orientation` is a quaternion or a 4-D scalar model."""

    position: DmpModel
    orientation: QuaternionDmpModel | DmpModel
    gripper: DmpModel
    config: PoseDmpConfig

    @property
    def tau_s(self) -> float:
        """The demonstration's duration (s)."""
        return self.position.tau_s

    @property
    def demo_start(self) -> np.ndarray:
        """Demonstrated start pose (8,)."""
        return np.concatenate([self.position.demo_start, self.orientation.demo_start,
                               self.gripper.demo_start])

    @property
    def demo_goal(self) -> np.ndarray:
        """Demonstrated goal pose (8,)."""
        return np.concatenate([self.position.demo_goal, self.orientation.demo_goal,
                               self.gripper.demo_goal])

    def _pose(self, value: np.ndarray | None, default: np.ndarray, name: str) -> np.ndarray:
        pose = check_vector(value, default=default, name=name)
        pose[QUATERNION] = check_unit_quaternions(pose[QUATERNION], name=f"{name} quaternion",
                                                  tol=QUATERNION_NORM_TOLERANCE)
        return pose

    def _reference_quaternions(self, q0: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signs for the 4-scalar variant: start in the demo start's hemisphere, goal on
        the same side of the start as in the demonstration (else the path crosses q = 0)."""
        demo = self.orientation
        if np.dot(q0, demo.demo_start) < 0.0:
            q0 = -q0
        same_side = np.dot(demo.demo_goal, demo.demo_start) >= 0.0
        if (np.dot(g, q0) >= 0.0) != same_side:
            g = -g
        return q0, g

    def simulate_plan(self, n_steps: int, *, start: np.ndarray | None = None,
                      goal: np.ndarray | None = None, plan: PlanConfig | None = None
                      ) -> tuple[PosePlan, np.ndarray]:
        """Exactly n_steps samples from rest at `start` toward `goal` (both (8,)).

        Returns the plan and a (n_steps + 1,) mask of samples with every part within its
        threshold.
        """
        cfg = self.config
        pc = plan or cfg.dmp.plan
        x0 = self._pose(start, self.demo_start, "start pose")
        g = self._pose(goal, self.demo_goal, "goal pose")
        pos = self.position.simulate_plan(n_steps, start=x0[POSITION], goal=g[POSITION], plan=pc)
        grip = self.gripper.simulate_plan(n_steps, start=x0[GRIPPER], goal=g[GRIPPER], plan=pc)
        within = (self.position.within_goal(pos.positions, g[POSITION],
                                            threshold=cfg.position_goal_threshold_m)
                  & self.gripper.within_goal(grip.positions, g[GRIPPER],
                                             threshold=cfg.gripper_goal_threshold_m))
        if isinstance(self.orientation, QuaternionDmpModel):
            rot = self.orientation.simulate_plan(n_steps, start=x0[QUATERNION],
                                                 goal=g[QUATERNION], plan=pc)
            quats = rot.quaternions
            within &= (self.orientation.angle_to_goal(quats, g[QUATERNION])
                       <= cfg.orientation_goal_threshold_rad)
        else:
            q0, qg = self._reference_quaternions(x0[QUATERNION], g[QUATERNION])
            raw = self.orientation.simulate_plan(n_steps, start=q0, goal=qg, plan=pc).positions
            within &= self.orientation.within_goal(raw, qg,
                                                   threshold=cfg.orientation_goal_threshold_rad)
            norms = np.linalg.norm(raw, axis=1, keepdims=True)
            if np.any(norms < 1e-6):
                raise GoalError("reference orientation DMP passed through a zero quaternion; "
                                "use orientation='quaternion'")
            quats = make_continuous(raw / norms)
        poses = np.concatenate([pos.positions, quats, grip.positions], axis=1)
        return PosePlan(times_s=pos.times_s, poses=poses, converged=bool(within[-1])), within

    def plan(self, *, start: np.ndarray | None = None, goal: np.ndarray | None = None,
             plan: PlanConfig | None = None) -> PosePlan:
        """Plan from rest at `start` (8,) to `goal` (8,) (defaults: the demonstrated ones)
        at plan.dt_s until every part is within its threshold (or the step cap)."""
        pc = plan or self.config.dmp.plan
        out, last, ok = plan_until_converged(
            simulate=lambda n: self.simulate_plan(n, start=start, goal=goal, plan=pc),
            tau_s=self.tau_s, plan=pc)
        return PosePlan(times_s=out.times_s[: last + 1], poses=out.poses[: last + 1],
                        converged=ok)


def fit_pose_dmp(times_s: np.ndarray, poses: np.ndarray, config: PoseDmpConfig | None = None
                 ) -> PoseDmpModel:
    """Learn a pose DMP from times (T,) s and poses (T, 8) (position m, xyzw, gripper m)."""
    cfg = config or PoseDmpConfig()
    t = check_times(times_s, min_samples=cfg.dmp.min_samples)
    x = check_samples(poses, n_samples=t.shape[0], name="poses", width=POSE_WIDTH)
    quats = make_continuous(check_unit_quaternions(x[:, QUATERNION], name="pose quaternions",
                                                   tol=QUATERNION_NORM_TOLERANCE))
    position = fit_dmp(t, x[:, POSITION], cfg.dmp)
    gripper = fit_dmp(t, x[:, GRIPPER], cfg.dmp)
    if cfg.orientation == "quaternion":
        orientation: QuaternionDmpModel | DmpModel = fit_quaternion_dmp(t, quats, cfg.dmp)
    else:
        orientation = fit_dmp(t, quats, cfg.dmp)
    return PoseDmpModel(position=position, orientation=orientation, gripper=gripper, config=cfg)
