"""Small rigid-transform helpers: (4, 4) matrices <-> [x y z qx qy qz qw], interpolation.

Quaternions are (x, y, z, w) as in scipy and ROS (scipy's Rotation, not transforms3d, which
fails under NumPy 2).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from sim.errors import SimError


def matrix_to_xyz_quat(pose: np.ndarray) -> np.ndarray:
    """(4, 4) -> (7,) [x, y, z, qx, qy, qz, qw] with qw >= 0."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4):
        raise SimError(f"expected a (4, 4) transform, got {pose.shape}")
    quat = Rotation.from_matrix(pose[:3, :3]).as_quat()
    if quat[3] < 0:
        quat = -quat
    return np.concatenate([pose[:3, 3], quat])


def xyz_quat_to_matrix(values: np.ndarray) -> np.ndarray:
    """(7,) [x, y, z, qx, qy, qz, qw] -> (4, 4); the quaternion is normalised."""
    values = np.asarray(values, dtype=float)
    if values.shape != (7,) or not np.all(np.isfinite(values)):
        raise SimError(f"expected 7 finite numbers (x y z qx qy qz qw), got {values}")
    norm = float(np.linalg.norm(values[3:]))
    if norm < 1e-9:
        raise SimError("quaternion has zero norm")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(values[3:] / norm).as_matrix()
    out[:3, 3] = values[:3]
    return out


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling on [0, 1] (zero velocity and acceleration at both ends)."""
    s = min(max(float(s), 0.0), 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def interpolate_pose(start: np.ndarray, end: np.ndarray, fraction: float) -> np.ndarray:
    """(4, 4) pose a ``fraction`` of the way from ``start`` to ``end`` (linear position, slerp)."""
    f = min(max(float(fraction), 0.0), 1.0)
    out = np.eye(4)
    out[:3, 3] = (1.0 - f) * start[:3, 3] + f * end[:3, 3]
    rotations = Rotation.from_matrix(np.stack([start[:3, :3], end[:3, :3]]))
    out[:3, :3] = Slerp([0.0, 1.0], rotations)([f]).as_matrix()[0]
    return out


def rot_z(angle_rad: float) -> np.ndarray:
    """(3, 3) rotation about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(pose: np.ndarray) -> float:
    """Rotation of the pose's x axis about z (rad), for objects standing upright."""
    return float(np.arctan2(pose[1, 0], pose[0, 0]))


def wrap_near(angle_rad, reference_rad=0.0):
    """``angle_rad`` shifted by whole turns to lie within pi of ``reference_rad`` (scalars or
    arrays, broadcast): the same rotation, on the reference's branch."""
    return reference_rad + (angle_rad - reference_rad + np.pi) % (2.0 * np.pi) - np.pi


def quaternion_angles_rad(quat_a, quat_b):
    """Angle (rad, in [0, pi]) of the rotation between quaternions ``quat_a`` and ``quat_b``
    (..., 4), broadcast over leading axes; either sign, any norm; a zero quaternion (no
    orientation data) counts as no rotation."""
    a = np.asarray(quat_a, dtype=float)
    b = np.asarray(quat_b, dtype=float)
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    a = np.where(na > 1e-12, a / np.maximum(na, 1e-12), [0.0, 0.0, 0.0, 1.0])
    b = np.where(nb > 1e-12, b / np.maximum(nb, 1e-12), a)
    return 2.0 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0))
