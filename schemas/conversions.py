"""Between wire poses and (4, 4) homogeneous transforms (numpy, scipy)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from schemas.geometry import Pose


def pose_from_matrix(parent_from_child: np.ndarray) -> Pose:
    """A :class:`Pose` from a (4, 4) transform."""
    t = np.asarray(parent_from_child, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) transform, got shape {t.shape}")
    q = Rotation.from_matrix(t[:3, :3]).as_quat()
    return Pose.from_list([float(v) for v in (*t[:3, 3], *q)])


def matrix_from_pose_list(values: list[float] | np.ndarray) -> np.ndarray:
    """(4, 4) from ``[x, y, z, qx, qy, qz, qw]``."""
    v = np.asarray(values, dtype=float)
    if v.shape != (7,):
        raise ValueError(f"a pose needs 7 numbers (x y z qx qy qz qw), got shape {v.shape}")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(v[3:7]).as_matrix()
    out[:3, 3] = v[:3]
    return out


def matrix_from_pose(pose: Pose) -> np.ndarray:
    """(4, 4) from a :class:`Pose`."""
    return matrix_from_pose_list(pose.as_list())
