import xml.etree.ElementTree as ET

import numpy as np
import pytest

from robot.errors import RobotModelError
from robot.model import (
    ARM_JOINTS,
    ARMS,
    GRIPPER_JOINTS,
    finger_angle_from_opening,
    load_pinocchio_model,
    opening_from_finger_angle,
    prepare_urdf_text,
    prepared_urdf_path,
    source_urdf_path,
)
from tests.sim.joint_map import build_joint_map


def test_source_urdf_is_found_in_the_installed_wheel():
    path = source_urdf_path()
    assert path.is_file()
    assert "example-robot-data" in str(path) and path.name == "pr2.urdf"


def test_prepared_urdf_is_clean_and_cached():
    path = prepared_urdf_path()
    root = ET.parse(path).getroot()
    assert not root.findall("transmission")
    assert not [m for j in root.iter("joint") for m in j.findall("mimic")]
    meshes = [m.get("filename") for m in root.iter("mesh")]
    assert meshes and all(not f.startswith("package://") for f in meshes)
    assert all(__import__("os").path.isfile(f) for f in meshes)
    assert prepared_urdf_path() == path  # idempotent


def test_prepare_rejects_broken_xml_and_missing_mesh(tmp_path):
    with pytest.raises(RobotModelError):
        prepare_urdf_text("<robot", share_dir=tmp_path)
    text = '<robot name="r"><link name="a"><visual><geometry><mesh filename="package://nope/x.stl"/></geometry></visual></link></robot>'
    with pytest.raises(RobotModelError, match="cannot resolve"):
        prepare_urdf_text(text, share_dir=tmp_path)


def test_pinocchio_and_sapien_load_the_same_joints(physics_world):
    model = load_pinocchio_model()
    assert (model.nq, model.nv) == (34, 30)
    names = physics_world.joint_names
    assert len(names) == 30
    for arm in ARMS:
        assert set(ARM_JOINTS[arm]) <= set(names)
        assert set(GRIPPER_JOINTS[arm].names()) <= set(names)
    jmap = build_joint_map(names, model)
    assert int(jmap.pin_is_continuous.sum()) == 4
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, size=30)
    assert np.allclose(jmap.sapien_from_pin_q(jmap.pin_q_from_sapien(q)), q)
    with pytest.raises(RobotModelError):
        jmap.pin_q_from_sapien(np.zeros(3))


def test_gripper_opening_model_round_trips():
    for opening in (0.0, 0.02, 0.045, 0.08):
        assert opening_from_finger_angle(finger_angle_from_opening(opening)) == pytest.approx(opening, abs=1e-9)
    assert finger_angle_from_opening(0.045) == pytest.approx(0.2653, abs=2e-3)
    assert finger_angle_from_opening(10.0) == pytest.approx(0.548)
