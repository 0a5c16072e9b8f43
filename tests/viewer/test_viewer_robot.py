"""The PR2 in the Rerun recording: Rerun's URDF importer gives the links, the viewer's joint
transforms pose them. Read back from the written .rrd, the tool frames the transforms put the
grippers at are where pinocchio's forward kinematics (an independent implementation over the
same URDF) puts them, in the torso frame the rest of the scene is drawn in."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr

from robot.kinematics import Pr2Kinematics
from robot.model import ARM_JOINTS, TOOL_FRAMES
from schemas import messages as m
from schemas.conversions import pose_from_matrix
from services.viewer.draw import Drawer
from services.viewer.robot import JOINT_TRANSFORMS, WORLD_FRAME, RobotModel
from services.viewer.session import SessionView
from tests.viewer.rrd_readback import Rrd


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def kinematics() -> Pr2Kinematics:
    return Pr2Kinematics()


def _state(stamp_ns: int, model: RobotModel, kinematics: Pr2Kinematics, arms: dict[str, np.ndarray], torso_m: float) -> m.RobotState:
    names = [j.name for j in model.joints.values() if j.joint_type != "fixed"]
    positions = dict.fromkeys(names, 0.0)
    positions["torso_lift_joint"] = torso_m
    for arm, q in arms.items():
        positions.update(zip(ARM_JOINTS[arm], q, strict=True))
    tools = {arm: m.ArmState(torso_from_tool=pose_from_matrix(kinematics.torso_from_tool(arm, q)), gripper_opening_m=0.04) for arm, q in arms.items()}
    return m.RobotState(
        stamp_ns=stamp_ns, joint_names=names, joint_positions_rad=[positions[n] for n in names],
        joint_velocities_rad_s=[0.0] * len(names), left=tools["left"], right=tools["right"],
    )


def test_the_joint_transforms_put_the_tools_where_pinocchio_does(tmp_path, model, kinematics):
    rng = np.random.default_rng(4)
    configs = []
    for k in range(3):
        arms = {}
        for arm in ("left", "right"):
            lo = np.array([max(j.limit_lower, -2.0) if j.joint_type == "revolute" else -3.0 for j in map(model.joints.get, ARM_JOINTS[arm])])
            hi = np.array([min(j.limit_upper, 2.0) if j.joint_type == "revolute" else 3.0 for j in map(model.joints.get, ARM_JOINTS[arm])])
            arms[arm] = rng.uniform(lo, hi)
        configs.append(((k + 1) * 1_000_000_000, arms, float(rng.uniform(0.0, 0.3))))
    path = tmp_path / "robot.rrd"
    rec = rr.RecordingStream("lfd", recording_id="robot-test")
    rec.save(path)
    view = SessionView(rec, Drawer(robot=model, robot_rate_hz=1000.0))
    for stamp, arms, torso in configs:
        view.feed(_state(stamp, model, kinematics, arms, torso))
    view.close()

    rrd = Rrd.read(path)
    assert rrd.recording_id == "robot-test"
    # Rerun's importer: every link that has a visual in the URDF has its geometry entity
    for link in model.link_names():
        for geometry in model.tree.get_visual_geometry_paths(link):
            assert geometry in rrd.entities(), geometry
    assert len(rrd.rows["/tf_static"]) == len(model.joints), "the URDF's joint origins, one static row per joint"
    for stamp, arms, torso in configs:
        root_from_world = rrd.root_from(WORLD_FRAME, stamp)
        for arm, q in arms.items():
            world_from_tool = np.linalg.inv(root_from_world) @ rrd.root_from(TOOL_FRAMES[arm], stamp)
            expected = kinematics.torso_from_tool(arm, q)
            np.testing.assert_allclose(world_from_tool[:3, 3], expected[:3, 3], atol=1e-4, err_msg=f"{arm} at {stamp}")
            np.testing.assert_allclose(world_from_tool[:3, :3], expected[:3, :3], atol=1e-4)
            # and the drawn tool frame (from the state's own pose) is the same place
            drawn = rrd.root_from(f"tf#/world/{arm}_tool", stamp)
            np.testing.assert_allclose((np.linalg.inv(root_from_world) @ drawn)[:3, 3], expected[:3, 3], atol=1e-6)
        # the URDF's torso link coincides with the torso frame of the bus, whatever the torso height
        np.testing.assert_allclose(np.linalg.inv(root_from_world) @ rrd.root_from("torso_lift_link", stamp), np.eye(4), atol=1e-6)


def test_only_joints_that_moved_are_logged_again(tmp_path, model, kinematics):
    arms = {"left": np.zeros(7), "right": np.zeros(7)}
    path = tmp_path / "r.rrd"
    rec = rr.RecordingStream("lfd", recording_id="moved")
    rec.save(path)
    view = SessionView(rec, Drawer(robot=model, robot_rate_hz=1000.0))
    view.feed(_state(0, model, kinematics, arms, 0.1))
    moved = {"left": np.array([0.3, 0, 0, -0.2, 0, 0, 0.0]), "right": np.zeros(7)}
    view.feed(_state(10_000_000, model, kinematics, moved, 0.1))
    view.close()
    rows = Rrd.read(path).rows[f"/{JOINT_TRANSFORMS}"]
    movable = [j for j in model.joints.values() if j.joint_type != "fixed"]
    at_first = [r for r in rows if r.time_ns == 0]
    at_second = [r for r in rows if r.time_ns == 10_000_000]
    assert sum(len(r.values["Transform3D:child_frame"]) for r in at_first) == len(movable) + 1  # + the world -> base link
    assert sorted(c for r in at_second for c in r.values["Transform3D:child_frame"]) == ["l_elbow_flex_link", "l_shoulder_pan_link"]
