"""robot.transforms: the batched quaternion -> matrix conversion the FSA's features use."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.errors import TransformError
from robot.transforms import quaternions_to_matrices


def test_batched_rotations_match_one_at_a_time_for_any_norm_and_sign() -> None:
    quats = Rotation.random(12, random_state=3).as_quat().reshape(3, 4, 4)
    scaled = quats * np.array([0.5, -2.0, 3.0, -1.0])[None, :, None]  # scale and sign do not matter
    got = quaternions_to_matrices(scaled)
    assert got.shape == (3, 4, 3, 3)
    for i in range(3):
        for j in range(4):
            np.testing.assert_allclose(got[i, j], Rotation.from_quat(quats[i, j]).as_matrix(), atol=1e-12)
    assert quaternions_to_matrices(np.zeros((0, 4))).shape == (0, 3, 3)


@pytest.mark.parametrize("bad", [np.zeros(4), np.array([np.nan, 0, 0, 1.0]), np.array([0, 0, np.inf, 1.0]), np.ones(3)])
def test_non_rotations_are_refused(bad: np.ndarray) -> None:
    with pytest.raises(TransformError):
        quaternions_to_matrices(bad)
