"""Rigid transforms and quaternions: the one pose/matrix module of the whole tree.

Transforms are (4, 4) homogeneous matrices named ``<to>_from_<from>`` (metres); a pose vector
is ``[x, y, z, qx, qy, qz, qw]`` (7,); quaternions are (x, y, z, w), Hamilton convention, as
in scipy and ROS (scipy's Rotation, not transforms3d, which fails under NumPy 2). Matrices
made from a quaternion are normalised; quaternions made from a matrix have ``w >= 0``.
Bad input raises :class:`robot.errors.TransformError` (a ``ValueError``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from robot.errors import TransformError

#: how far a rotation block may be from orthonormal before :func:`check_transform` refuses it
ORTHONORMAL_TOLERANCE = 1e-6


# --------------------------------------------------------------------------- pose <-> matrix


def matrix_to_xyz_quat(parent_from_child: np.ndarray) -> np.ndarray:
    """(4, 4) -> (7,) [x, y, z, qx, qy, qz, qw] with qw >= 0."""
    pose = np.asarray(parent_from_child, dtype=float)
    if pose.shape != (4, 4):
        raise TransformError(f"expected a (4, 4) transform, got shape {pose.shape}")
    quat = Rotation.from_matrix(pose[:3, :3]).as_quat()
    if quat[3] < 0:
        quat = -quat
    return np.concatenate([pose[:3, 3], quat])


def xyz_quat_to_matrix(values) -> np.ndarray:
    """(7,) [x, y, z, qx, qy, qz, qw] -> (4, 4); the quaternion is normalised."""
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.shape != (7,):
        raise TransformError(f"a pose needs 7 numbers (x y z qx qy qz qw), got {v.size}")
    if not np.all(np.isfinite(v)):
        raise TransformError("pose contains NaN or infinity")
    if float(np.linalg.norm(v[3:])) < 1e-9:
        raise TransformError("pose quaternion has zero norm")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(v[3:]).as_matrix()  # scipy normalises
    out[:3, 3] = v[:3]
    return out


def quaternions_to_matrices(quat_xyzw) -> np.ndarray:
    """(..., 4) quaternions ``[x, y, z, w]`` (any norm, either sign) -> (..., 3, 3) rotations,
    in one batched call; :class:`TransformError` for a zero or non-finite quaternion."""
    q = np.asarray(quat_xyzw, dtype=float)
    if q.shape[-1:] != (4,):
        raise TransformError(f"expected quaternions of shape (..., 4), got {q.shape}")
    flat = q.reshape(-1, 4)
    if not np.all(np.isfinite(flat)) or np.any(np.linalg.norm(flat, axis=1) < 1e-9):
        raise TransformError("not a rotation: a zero or non-finite quaternion")
    if flat.shape[0] == 0:
        return np.zeros((*q.shape[:-1], 3, 3))
    return Rotation.from_quat(flat).as_matrix().reshape(*q.shape[:-1], 3, 3)


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(4, 4) from a (3, 3) rotation and a (3,) translation."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def check_transform(transform: np.ndarray, *, name: str = "transform") -> np.ndarray:
    """``transform`` as a float (4, 4) array, validated: finite, orthonormal rotation with
    determinant +1, last row 0 0 0 1."""
    t = np.asarray(transform, dtype=float)
    if t.shape != (4, 4):
        raise TransformError(f"{name} must be a 4x4 matrix, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise TransformError(f"{name} contains NaN or infinity")
    rot = t[:3, :3]
    if (
        np.max(np.abs(rot.T @ rot - np.eye(3))) > ORTHONORMAL_TOLERANCE
        or np.linalg.det(rot) <= 0.0
        or np.max(np.abs(t[3] - np.array([0.0, 0.0, 0.0, 1.0]))) > ORTHONORMAL_TOLERANCE
    ):
        raise TransformError(f"{name} is not a rigid transform")
    return t


def invert_transform(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) transform (``b_from_a`` for ``a_from_b``)."""
    t = np.asarray(transform, dtype=float)
    if t.shape != (4, 4):
        raise TransformError(f"expected a (4, 4) transform, got shape {t.shape}")
    rot = t[:3, :3]
    out = np.eye(4)
    out[:3, :3] = rot.T
    out[:3, 3] = -rot.T @ t[:3, 3]
    return out


# --------------------------------------------------------------------------- rotations


def rot_z(angle_rad: float) -> np.ndarray:
    """(3, 3) rotation about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(pose: np.ndarray) -> float:
    """Rotation of the pose's x axis about z (rad), for objects standing upright."""
    return float(np.arctan2(pose[1, 0], pose[0, 0]))


def rotation_angle_rad(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad) of the rotation between two (3, 3) rotations or (4, 4) transforms."""
    rel = np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3]
    cos = (np.trace(rel) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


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


def orthonormalize(rotation: np.ndarray) -> np.ndarray:
    """The nearest rotation to a (3, 3) matrix (SVD projection, determinant +1)."""
    u, _, vt = np.linalg.svd(rotation)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def average_transforms(transforms: list[np.ndarray], weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted mean of N rigid (4, 4) transforms: mean translation and Markley's quaternion mean
    (the principal eigenvector of the weighted outer-product sum, sign-invariant)."""
    if not transforms:
        raise TransformError("average of no transforms")
    w = np.ones(len(transforms)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    stack = np.stack(transforms)
    translation = (w[:, None] * stack[:, :3, 3]).sum(axis=0)
    quats = Rotation.from_matrix(stack[:, :3, :3]).as_quat()
    m = (w[:, None, None] * quats[:, :, None] * quats[:, None, :]).sum(axis=0)
    _, vecs = np.linalg.eigh(m)
    return make_transform(Rotation.from_quat(vecs[:, -1]).as_matrix(), translation)


def wrap_near(angle_rad, reference_rad=0.0):
    """``angle_rad`` shifted by whole turns to lie within pi of ``reference_rad`` (scalars or
    arrays, broadcast): the same rotation, on the reference's branch."""
    return reference_rad + (angle_rad - reference_rad + np.pi) % (2.0 * np.pi) - np.pi


# --------------------------------------------------------------------------- motion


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
