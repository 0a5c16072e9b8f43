"""Rigid-transform helpers for perception: 4x4 homogeneous matrices ``parent_from_child``.

Quaternions are ``(x, y, z, w)`` (Hamilton, as in :mod:`schemas.geometry` and scipy).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from schemas.geometry import Pose


def matrix_from_pose(pose: Pose) -> np.ndarray:
    """``(4, 4)`` transform from a :class:`Pose` (the quaternion is normalised)."""
    q = np.asarray(pose.orientation.as_list(), dtype=float)
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    out[:3, 3] = pose.position.as_list()
    return out


def pose_from_matrix(transform: np.ndarray) -> Pose:
    """A :class:`Pose` from a ``(4, 4)`` transform; the quaternion has ``w >= 0``."""
    q = Rotation.from_matrix(transform[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    return Pose.from_list([*map(float, transform[:3, 3]), *map(float, q)])


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """``(4, 4)`` from a ``(3, 3)`` rotation and a ``(3,)`` translation."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def invert(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid ``(4, 4)`` transform."""
    rot = transform[:3, :3]
    out = np.eye(4)
    out[:3, :3] = rot.T
    out[:3, 3] = -rot.T @ transform[:3, 3]
    return out


def rotation_angle_rad(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation between two ``(3, 3)`` rotations (or ``(4, 4)`` transforms), radians."""
    rel = a[:3, :3].T @ b[:3, :3]
    cos = (np.trace(rel) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def orthonormalize(rotation: np.ndarray) -> np.ndarray:
    """The nearest rotation to a ``(3, 3)`` matrix (SVD projection, determinant +1)."""
    u, _, vt = np.linalg.svd(rotation)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def average_transforms(transforms: list[np.ndarray], weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted mean of ``N`` rigid transforms: mean translation and Markley's quaternion mean
    (the principal eigenvector of the weighted outer-product sum, sign-invariant)."""
    if not transforms:
        raise ValueError("average of no transforms")
    w = np.ones(len(transforms)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    stack = np.stack(transforms)
    translation = (w[:, None] * stack[:, :3, 3]).sum(axis=0)
    quats = Rotation.from_matrix(stack[:, :3, :3]).as_quat()
    m = (w[:, None, None] * quats[:, :, None] * quats[:, None, :]).sum(axis=0)
    _, vecs = np.linalg.eigh(m)
    mean_q = vecs[:, -1]
    return make_transform(Rotation.from_quat(mean_q).as_matrix(), translation)
