"""Discrete DMPs of the paper (section 2.3) for skill replay: scalar, SO(3) and 8-D pose.

Pure logic (numpy/scipy), no I/O. Entry points:

- `fit_dmp(times_s, positions)` -> `DmpModel` (any number of scalar dimensions);
  `.plan(start=, goal=)` at 0.1 s until within threshold, `.rollout(times_s)` at given times.
- `fit_quaternion_dmp(times_s, quaternions)` -> `QuaternionDmpModel` (unit quaternions xyzw).
- `fit_pose_dmp(times_s, poses)` -> `PoseDmpModel` for (T, 8) position + xyzw + gripper.
- `shift_goal_pose(goal, torso_from_object_demo=, torso_from_object_now=)`: frame goals.

Every user-facing failure raises a `DmpError` subclass (see `errors`).
"""

from .config import DmpConfig, PlanConfig, PoseDmpConfig, RegressionConfig
from .discrete import DmpModel, DmpPlan, fit_dmp
from .errors import (
                     DemonstrationError,
                     DmpError,
                     DmpFileError,
                     FrameError,
                     GoalError,
                     NonFiniteInputError,
                     TimeStampError,
                     TooFewSamplesError,
)
from .frames import goal_from_object_frame, goal_in_object_frame, shift_goal_pose
from .pose import PoseDmpModel, PosePlan, fit_pose_dmp
from .quaternion import QuaternionDmpModel, QuaternionPlan, fit_quaternion_dmp

__all__ = [
    "DemonstrationError", "DmpConfig", "DmpError", "DmpFileError", "DmpModel", "DmpPlan",
    "FrameError", "GoalError", "NonFiniteInputError", "PlanConfig", "PoseDmpConfig",
    "PoseDmpModel", "PosePlan", "QuaternionDmpModel", "QuaternionPlan", "RegressionConfig",
    "TimeStampError", "TooFewSamplesError", "fit_dmp", "fit_pose_dmp", "fit_quaternion_dmp",
    "goal_from_object_frame", "goal_in_object_frame", "shift_goal_pose",
]
