"""8-D pose DMP: both orientation variants reach moved goal poses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from services.executor.dmp import PoseDmpConfig, fit_pose_dmp


def _demo() -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 2.5, 26)
    u = t / t[-1]
    blend = 10 * u**3 - 15 * u**4 + 6 * u**5
    pos = np.stack([0.5 + 0.2 * blend, 0.1 * np.sin(np.pi * u), 0.8 - 0.1 * blend], 1)
    quat = Rotation.from_rotvec(np.stack([0.3 * blend, 0.1 * np.ones_like(u), -0.5 * blend], 1)).as_quat()
    grip = (0.08 - 0.05 * blend)[:, None]
    return t, np.concatenate([pos, quat, grip], axis=1)


@pytest.mark.parametrize("orientation", ["quaternion", "reference"])
def test_pose_plan_reaches_moved_goal(orientation: str) -> None:
    t, poses = _demo()
    model = fit_pose_dmp(t, poses, PoseDmpConfig(orientation=orientation))
    goal = poses[-1].copy()
    goal[:3] += [0.1, -0.05, 0.03]
    goal[3:7] = (Rotation.from_rotvec([0.0, 0.0, 0.6]) * Rotation.from_quat(goal[3:7])).as_quat()
    goal[7] = 0.0
    plan = model.plan(goal=goal)
    assert plan.converged
    assert plan.poses.shape[1] == 8
    assert np.allclose(plan.poses[0], poses[0])
    assert np.all(np.abs(plan.poses[-1, :3] - goal[:3]) <= 0.001)
    assert abs(plan.poses[-1, 7] - goal[7]) <= 0.001
    angle = (Rotation.from_quat(plan.poses[-1, 3:7]) * Rotation.from_quat(goal[3:7]).inv()).magnitude()
    assert angle < (0.001 if orientation == "quaternion" else 0.005)
    assert np.allclose(np.linalg.norm(plan.poses[:, 3:7], axis=1), 1.0)


def test_pose_reproduction_matches_demo() -> None:
    t, poses = _demo()
    plan = fit_pose_dmp(t, poses).plan()
    n = min(plan.times_s.size, t.size)
    assert np.max(np.abs(plan.poses[:n, :3] - poses[:n, :3])) < 0.005
