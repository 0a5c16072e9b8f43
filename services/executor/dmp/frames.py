"""Goal generalisation through a segment's coordinate frame (paper 3.2.4, full 6-DOF).

The demonstrated goal pose is expressed in the frame object's pose at the start of the
demonstration, object_from_goal = inv(torso_from_object_demo) @ torso_from_goal_demo, and
mapped through the object's current pose, torso_from_goal_new = torso_from_object_now @
object_from_goal. The torso frame leaves the goal unchanged. Transforms are 4x4 homogeneous
matrices named `<to>_from_<from>`; a pose vector is position (3) + quaternion xyzw (4),
optionally followed by the gripper opening, which no frame changes.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import FrameError

#: how far a rotation block may be from orthonormal before it is refused
ORTHONORMAL_TOLERANCE = 1e-6


def pose_to_matrix(position: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a position (3,) and an xyzw quaternion (4,)."""
    p = np.asarray(position, dtype=float).reshape(-1)
    q = np.asarray(quaternion_xyzw, dtype=float).reshape(-1)
    if p.shape != (3,) or q.shape != (4,):
        raise FrameError(f"a pose needs a 3-D position and a 4-D quaternion, got {p.size} and {q.size}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise FrameError("pose contains NaN or infinity")
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise FrameError("pose quaternion has zero norm")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
    out[:3, 3] = p
    return out


def matrix_to_pose(transform: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), quaternion xyzw (4,), w >= 0) of a 4x4 rigid transform."""
    t = check_transform(transform)
    q = Rotation.from_matrix(t[:3, :3]).as_quat()
    if q[3] < 0.0:
        q = -q
    return t[:3, 3].copy(), q


def check_transform(transform: np.ndarray, *, name: str = "transform") -> np.ndarray:
    """Validate a 4x4 rigid transform (finite, orthonormal rotation, det +1, last row 0001)."""
    t = np.asarray(transform, dtype=float)
    if t.shape != (4, 4):
        raise FrameError(f"{name} must be a 4x4 matrix, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise FrameError(f"{name} contains NaN or infinity")
    rot = t[:3, :3]
    if (np.max(np.abs(rot.T @ rot - np.eye(3))) > ORTHONORMAL_TOLERANCE
            or np.linalg.det(rot) <= 0.0
            or np.max(np.abs(t[3] - np.array([0.0, 0.0, 0.0, 1.0]))) > ORTHONORMAL_TOLERANCE):
        raise FrameError(f"{name} is not a rigid transform")
    return t


def invert_transform(transform: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    t = check_transform(transform)
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def goal_in_object_frame(*, torso_from_goal: np.ndarray, torso_from_object_demo: np.ndarray
                         ) -> np.ndarray:
    """object_from_goal (4x4): the demonstrated goal relative to the object's demo pose."""
    return invert_transform(torso_from_object_demo) @ check_transform(torso_from_goal,
                                                                      name="torso_from_goal")


def goal_from_object_frame(*, object_from_goal: np.ndarray, torso_from_object_now: np.ndarray
                           ) -> np.ndarray:
    """torso_from_goal (4x4) for the object's current pose."""
    return (check_transform(torso_from_object_now, name="torso_from_object_now")
            @ check_transform(object_from_goal, name="object_from_goal"))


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
    torso_from_goal = pose_to_matrix(pose[:3], pose[3:7])
    object_from_goal = goal_in_object_frame(torso_from_goal=torso_from_goal,
                                            torso_from_object_demo=torso_from_object_demo)
    moved = goal_from_object_frame(object_from_goal=object_from_goal,
                                   torso_from_object_now=torso_from_object_now)
    position, quat = matrix_to_pose(moved)
    if np.dot(quat, pose[3:7]) < 0.0:
        quat = -quat
    out = pose.copy()
    out[:3], out[3:7] = position, quat
    return out
