"""Between wire poses (:class:`schemas.geometry.Pose`) and (4, 4) homogeneous transforms.

Thin adapters over :mod:`robot.transforms`, the one implementation of pose <-> matrix: a
matrix's quaternion gets ``w >= 0``, a pose's quaternion is normalised.
"""

from __future__ import annotations

import numpy as np

from robot.transforms import matrix_to_xyz_quat, xyz_quat_to_matrix
from schemas.geometry import Pose


def pose_from_matrix(parent_from_child: np.ndarray) -> Pose:
    """A :class:`Pose` from a (4, 4) transform."""
    return Pose.from_list([float(v) for v in matrix_to_xyz_quat(parent_from_child)])


def matrix_from_pose(pose: Pose) -> np.ndarray:
    """(4, 4) from a :class:`Pose`."""
    return xyz_quat_to_matrix(pose.as_list())
