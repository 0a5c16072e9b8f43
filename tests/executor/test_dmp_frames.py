"""Goal generalisation through an object's frame (full 6-DOF), torso frame unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.errors import TransformError
from robot.transforms import invert_transform, matrix_to_xyz_quat, xyz_quat_to_matrix
from services.executor.dmp import FrameError, fit_pose_dmp, shift_goal_pose


def pose_to_matrix(position: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    return xyz_quat_to_matrix(np.concatenate([position, quaternion_xyzw]))


def matrix_to_pose(transform: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = matrix_to_xyz_quat(transform)
    return v[:3], v[3:]


def _tf(position, rotvec) -> np.ndarray:
    return pose_to_matrix(np.asarray(position, float), Rotation.from_rotvec(rotvec).as_quat())


def test_goal_follows_object_translation_and_rotation() -> None:
    torso_from_object_demo = _tf([0.6, 0.1, 0.7], [0.0, 0.0, 0.3])
    torso_from_object_now = _tf([0.5, -0.2, 0.75], [0.1, -0.2, 1.2])
    # the demonstrated goal: 5 cm above the object, gripper pointing down, opening 4 cm
    object_from_goal = _tf([0.0, 0.0, 0.05], [np.pi, 0.0, 0.0])
    goal_demo_tf = torso_from_object_demo @ object_from_goal
    p, q = matrix_to_pose(goal_demo_tf)
    goal_demo = np.concatenate([p, q, [0.04]])
    moved = shift_goal_pose(goal_demo, torso_from_object_demo=torso_from_object_demo,
                            torso_from_object_now=torso_from_object_now)
    expected = torso_from_object_now @ object_from_goal
    assert np.allclose(pose_to_matrix(moved[:3], moved[3:7]), expected, atol=1e-12)
    assert moved[7] == 0.04                                    # gripper untouched
    # relative pose to the object is preserved
    rel = invert_transform(torso_from_object_now) @ pose_to_matrix(moved[:3], moved[3:7])
    assert np.allclose(rel, object_from_goal, atol=1e-12)


def test_torso_frame_leaves_goal_unchanged() -> None:
    goal = np.array([0.5, 0.0, 0.8, 0.0, 0.0, 0.0, 1.0, 0.02])
    assert np.array_equal(shift_goal_pose(goal, torso_from_object_demo=None,
                                          torso_from_object_now=None), goal)


def test_unmoved_object_gives_same_goal() -> None:
    tf = _tf([0.3, 0.2, 0.1], [0.2, 0.3, -0.4])
    goal = np.concatenate([[0.4, 0.1, 0.9], Rotation.from_rotvec([0.5, 0, 0]).as_quat()])
    assert np.allclose(shift_goal_pose(goal, torso_from_object_demo=tf, torso_from_object_now=tf), goal)


def test_shifted_goal_drives_a_pose_plan() -> None:
    t = np.linspace(0.0, 2.0, 21)
    u = t / t[-1]
    blend = 10 * u**3 - 15 * u**4 + 6 * u**5
    start_tf = _tf([0.3, 0.3, 0.9], [0.0, 0.0, 0.0])
    obj_demo = _tf([0.6, 0.0, 0.7], [0.0, 0.0, 0.2])
    goal_tf = obj_demo @ _tf([0.0, 0.0, 0.1], [np.pi, 0.0, 0.0])
    p0, q0 = matrix_to_pose(start_tf)
    p1, q1 = matrix_to_pose(goal_tf)
    pos = p0 + np.outer(blend, p1 - p0)
    rots = Rotation.from_quat([q0, q1])
    from scipy.spatial.transform import Slerp
    quats = Slerp([0.0, 1.0], rots)(blend).as_quat()
    poses = np.concatenate([pos, quats, np.full((t.size, 1), 0.08)], axis=1)
    model = fit_pose_dmp(t, poses)
    obj_now = _tf([0.55, -0.15, 0.72], [0.0, 0.0, -0.5])
    goal = shift_goal_pose(model.demo_goal, torso_from_object_demo=obj_demo,
                           torso_from_object_now=obj_now)
    plan = model.plan(goal=goal)
    assert plan.converged
    reached = pose_to_matrix(plan.poses[-1, :3], plan.poses[-1, 3:7])
    rel = invert_transform(obj_now) @ reached
    assert np.allclose(rel[:3, 3], [0.0, 0.0, 0.1], atol=2e-3)


@pytest.mark.parametrize("bad", [np.eye(3), np.full((4, 4), np.nan),
                                 np.diag([1.0, 1.0, -1.0, 1.0]), 2.0 * np.eye(4)])
def test_bad_transforms_are_refused(bad: np.ndarray) -> None:
    goal = np.array([0.5, 0.0, 0.8, 0.0, 0.0, 0.0, 1.0])
    with pytest.raises(FrameError):
        shift_goal_pose(goal, torso_from_object_demo=bad, torso_from_object_now=np.eye(4))


def test_half_given_frame_is_refused() -> None:
    with pytest.raises(FrameError):
        shift_goal_pose(np.zeros(7) + [0, 0, 0, 0, 0, 0, 1], torso_from_object_demo=np.eye(4),
                        torso_from_object_now=None)
    with pytest.raises(TransformError):
        pose_to_matrix(np.zeros(3), np.zeros(4))
