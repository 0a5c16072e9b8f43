import numpy as np
import pytest
import sapien

from robot.errors import KinematicsError
from robot.kinematics import TOP_DOWN_SEED, IkOptions
from robot.model import ARM_JOINTS, ARMS, TOOL_FRAMES, TORSO_LINK, prepared_urdf_path
from sim.robot_sim import matrix_from_sapien_pose


@pytest.fixture(scope="module")
def bare_robot():
    """A PR2 in an empty scene, root at identity, for FK comparisons."""
    scene = sapien.Scene()
    robot = scene.create_urdf_loader().load(str(prepared_urdf_path()))
    robot.set_root_pose(sapien.Pose())
    return scene, robot


def test_fk_matches_sapien_at_20_random_configurations(kinematics, bare_robot):
    _scene, robot = bare_robot
    joints = robot.get_active_joints()
    names = [j.name for j in joints]
    limits = np.array([j.get_limits()[0] for j in joints])
    lower = np.where(np.isfinite(limits[:, 0]), limits[:, 0], -np.pi)
    upper = np.where(np.isfinite(limits[:, 1]), limits[:, 1], np.pi)
    links = {link.name: link for link in robot.get_links()}
    rng = np.random.default_rng(20)
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(lower, upper)
        robot.set_qpos(q)
        torso_from_world = np.linalg.inv(matrix_from_sapien_pose(links[TORSO_LINK].entity_pose))
        for arm in ARMS:
            arm_q = np.array([q[names.index(n)] for n in ARM_JOINTS[arm]])
            expected = torso_from_world @ matrix_from_sapien_pose(links[TOOL_FRAMES[arm]].entity_pose)
            got = kinematics.torso_from_tool(arm, arm_q)
            worst = max(worst, float(np.linalg.norm(got[:3, 3] - expected[:3, 3])))
            assert np.allclose(got[:3, :3], expected[:3, :3], atol=1e-4)
    assert worst < 1e-3


@pytest.mark.parametrize("arm", ARMS)
def test_ik_reaches_reachable_targets(kinematics, arm):
    ak = kinematics[arm]
    rng = np.random.default_rng(1 if arm == "left" else 2)
    seed = TOP_DOWN_SEED[arm]
    for _ in range(15):
        q_true = ak.clamp(seed + rng.uniform(-0.5, 0.5, size=7))
        target = ak.torso_from_tool(q_true)
        result = ak.solve_ik(target, seed_rad=seed)
        assert result.success, result.message
        reached = ak.torso_from_tool(result.joint_positions_rad)
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 2e-3
        assert np.all(result.joint_positions_rad[~ak.continuous_mask] >= ak.lower_rad[~ak.continuous_mask] - 1e-9)
        assert np.all(result.joint_positions_rad[~ak.continuous_mask] <= ak.upper_rad[~ak.continuous_mask] + 1e-9)


def test_ik_tracks_a_path_with_continuous_joints_unwrapped(kinematics):
    ak = kinematics["left"]
    seed = TOP_DOWN_SEED["left"].copy()
    seed[6] += 4 * np.pi  # a wrist that has turned twice: the solution must stay near it
    start = ak.torso_from_tool(seed)
    q = seed
    for k in range(10):
        target = start.copy()
        target[2, 3] -= 0.01 * (k + 1)  # 1 cm waypoints down
        result = ak.solve_ik(target, seed_rad=q)
        assert result.success
        assert np.all(np.abs(result.joint_positions_rad - q) < 0.5)
        q = result.joint_positions_rad
    assert abs(q[6] - seed[6]) < np.pi


def test_ik_reports_unreachable_targets_without_raising(kinematics):
    target = np.eye(4)
    target[:3, 3] = [2.0, 0.0, 0.0]
    result = kinematics.solve_ik("left", target, seed_rad=TOP_DOWN_SEED["left"], options=IkOptions(max_iterations=50))
    assert not result.success
    assert result.position_error_m > 0.5
    assert "not reached" in result.message
    assert np.all(np.isfinite(result.joint_positions_rad))


def test_kinematics_rejects_bad_input(kinematics):
    with pytest.raises(KinematicsError):
        kinematics.torso_from_tool("left", np.zeros(6))
    with pytest.raises(KinematicsError):
        kinematics.torso_from_tool("middle", np.zeros(7))  # type: ignore[arg-type]
    with pytest.raises(KinematicsError):
        kinematics.solve_ik("left", np.full((4, 4), np.nan), seed_rad=np.zeros(7))
