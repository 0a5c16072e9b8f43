"""Goal generalisation through a segment's coordinate frame (paper 3.2.4, full 6-DOF).

The demonstrated goal pose is expressed in the frame object's pose at the start of the
demonstration, object_from_goal = inv(torso_from_object_demo) @ torso_from_goal_demo, and
mapped through the object's current pose, torso_from_goal_new = torso_from_object_now @
object_from_goal. The torso frame leaves the goal unchanged. Transforms are 4x4 homogeneous
matrices named `<to>_from_<from>` (:mod:`robot.transforms`); a pose vector is position (3) +
quaternion xyzw (4), optionally followed by the gripper opening, which no frame changes.
Malformed transforms raise :class:`~services.executor.dmp.errors.FrameError`.
"""

from __future__ import annotations

import numpy as np

from robot.errors import TransformError
from robot.transforms import check_transform, invert_transform, matrix_to_xyz_quat, xyz_quat_to_matrix

from .errors import FrameError


def _checked(transform: np.ndarray, name: str) -> np.ndarray:
    try:
        return check_transform(transform, name=name)
    except TransformError as exc:
        raise FrameError(str(exc)) from None


def goal_in_object_frame(*, torso_from_goal: np.ndarray, torso_from_object_demo: np.ndarray) -> np.ndarray:
    """object_from_goal (4x4): the demonstrated goal relative to the object's demo pose."""
    object_from_torso = invert_transform(_checked(torso_from_object_demo, "torso_from_object_demo"))
    return object_from_torso @ _checked(torso_from_goal, "torso_from_goal")


def goal_from_object_frame(*, object_from_goal: np.ndarray, torso_from_object_now: np.ndarray) -> np.ndarray:
    """torso_from_goal (4x4) for the object's current pose."""
    return _checked(torso_from_object_now, "torso_from_object_now") @ _checked(object_from_goal, "object_from_goal")


def shift_goal_pose(goal_pose: np.ndarray, *, torso_from_object_demo: np.ndarray | None,
                    torso_from_object_now: np.ndarray | None) -> np.ndarray:
    """Move a demonstrated goal pose (7,) or (8,) with its frame object; None = torso frame.

    The torso frame (both transforms None) returns the goal unchanged. The quaternion of the
    result is put in the hemisphere of the demonstrated goal's quaternion, so a small object
    motion gives a small change of the quaternion's components too.
    """
    pose = np.asarray(goal_pose, dtype=float).reshape(-1)
    if pose.size not in (7, 8):
        raise FrameError(f"a goal pose has 7 or 8 values (position, xyzw, [gripper]), got {pose.size}")
    if (torso_from_object_demo is None) != (torso_from_object_now is None):
        raise FrameError("give both object poses (demonstration start and now) or neither (torso frame)")
    if torso_from_object_demo is None:
        return pose.copy()
    try:
        torso_from_goal = xyz_quat_to_matrix(pose[:7])
    except TransformError as exc:
        raise FrameError(str(exc)) from None
    object_from_goal = goal_in_object_frame(torso_from_goal=torso_from_goal, torso_from_object_demo=torso_from_object_demo)
    moved = matrix_to_xyz_quat(goal_from_object_frame(object_from_goal=object_from_goal, torso_from_object_now=torso_from_object_now))
    quat = moved[3:7]
    if np.dot(quat, pose[3:7]) < 0.0:
        quat = -quat
    out = pose.copy()
    out[:3], out[3:7] = moved[:3], quat
    return out
